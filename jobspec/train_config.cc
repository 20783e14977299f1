#include "jobspec/train_config.h"

#include <algorithm>
#include <set>
#include <utility>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_join.h"
#include "common/file_util.h"
#include "common/status_macros.h"
#include "jobspec/key_error.h"
#include "jobspec/yaml_json.h"

namespace mtmarl::train {

namespace {

using jobspec::KeyError;
using json = nlohmann::json;

bool Contains(const std::vector<std::string>& keys, const std::string& key) {
  return std::find(keys.begin(), keys.end(), key) != keys.end();
}

// Keys of a sweep cell that belong to other jobs (collect, eval) or to the
// payload's bookkeeping; a train job reads none of them.
const std::vector<std::string>& OtherJobKeys() {
  static const std::vector<std::string> keys = {
      "test_tasks", "collect",  "extra", "schema",    "kind",   "cell_id",
      "job_id",     "datasets", "eval",  "resources", "retries"};
  return keys;
}

}  // namespace

const std::vector<std::string>& TrainConfigKeys() {
  static const std::vector<std::string> keys = {"updates",
                                                "lr",
                                                "adam_beta1",
                                                "adam_beta2",
                                                "adam_eps",
                                                "max_grad_norm",
                                                "batch_size",
                                                "seq_len",
                                                "eval_every",
                                                "eval_episodes",
                                                "checkpoint_every",
                                                "log_every",
                                                "seed",
                                                "device",
                                                "torch_threads",
                                                "execution"};
  return keys;
}

bool UsesPackedExecution(const TrainConfig& train, bool zero_token_after_pad) {
  if (train.execution == "padded") return false;
  return !zero_token_after_pad;
}

nlohmann::json TrainConfigToJson(const TrainConfig& c) {
  json j{{"updates", c.updates},
         {"lr", c.lr},
         {"adam_beta1", c.adam_beta1},
         {"adam_beta2", c.adam_beta2},
         {"adam_eps", c.adam_eps},
         {"max_grad_norm", c.max_grad_norm},
         {"batch_size", c.batch_size},
         {"seq_len", c.seq_len},
         {"eval_every", c.eval_every},
         {"eval_episodes", c.eval_episodes},
         {"checkpoint_every", c.checkpoint_every},
         {"log_every", c.log_every},
         {"seed", c.seed},
         {"device", c.device},
         {"torch_threads", c.torch_threads}};
  // Only when set: the default adds nothing to payloads and checkpoints.
  if (c.execution != "auto") j["execution"] = c.execution;
  return j;
}

absl::StatusOr<TrainConfig> TrainConfigFromJson(const nlohmann::json& j) {
  RETURN_IF_ERROR(jobspec::CheckKnownKeys(j, "train", TrainConfigKeys()));
  TrainConfig c;
  std::string at = "train";
  try {
    auto read = [&](const char* key, auto* field) {
      at = absl::StrCat("train.", key);
      *field = j.value(key, *field);
    };
    read("updates", &c.updates);
    read("lr", &c.lr);
    read("adam_beta1", &c.adam_beta1);
    read("adam_beta2", &c.adam_beta2);
    read("adam_eps", &c.adam_eps);
    read("max_grad_norm", &c.max_grad_norm);
    read("batch_size", &c.batch_size);
    read("seq_len", &c.seq_len);
    read("eval_every", &c.eval_every);
    read("eval_episodes", &c.eval_episodes);
    read("checkpoint_every", &c.checkpoint_every);
    read("log_every", &c.log_every);
    read("seed", &c.seed);
    read("device", &c.device);
    read("torch_threads", &c.torch_threads);
    read("execution", &c.execution);
  } catch (const json::exception& e) {
    return KeyError(at, absl::StrCat("wrong value type: ", e.what()));
  }
  if (c.updates < 0) return KeyError("train.updates", "must be >= 0");
  if (!(c.lr > 0)) return KeyError("train.lr", "must be > 0");
  if (!(c.max_grad_norm > 0)) {
    return KeyError("train.max_grad_norm", "must be > 0");
  }
  if (c.batch_size <= 0) return KeyError("train.batch_size", "must be > 0");
  if (c.seq_len < 2) {
    return KeyError("train.seq_len",
                    "must be >= 2 (TD targets need a next step)");
  }
  if (c.eval_every < 0) return KeyError("train.eval_every", "must be >= 0");
  if (c.checkpoint_every < 0) {
    return KeyError("train.checkpoint_every", "must be >= 0");
  }
  if (c.log_every <= 0) return KeyError("train.log_every", "must be > 0");
  if (c.eval_episodes <= 0) {
    return KeyError("train.eval_episodes", "must be > 0");
  }
  if (c.torch_threads < 0) {
    return KeyError("train.torch_threads", "must be >= 0 (0 = default)");
  }
  if (c.execution != "auto" && c.execution != "packed" &&
      c.execution != "padded") {
    return KeyError(
        "train.execution",
        absl::StrCat("'", c.execution, "' must be auto, packed or padded"));
  }
  if (c.device != "auto" && c.device != "cpu" &&
      c.device.rfind("cuda", 0) != 0) {
    return KeyError("train.device", absl::StrCat("'", c.device,
                                                 "' must be auto, cpu or "
                                                 "cuda[:K]"));
  }
  return c;
}

absl::Status ApplyAblations(const nlohmann::json& j, TrainJobConfig& c) {
  static const std::vector<std::string> kKeys = {
      "hl_gauss", "shuffle_agents",      "balanced_batching",   "task_sampling",
      "agent_id", "obs_standardisation", "zero_token_after_pad"};
  RETURN_IF_ERROR(jobspec::CheckKnownKeys(j, "ablations", kKeys));
  Ablations a;
  std::string at = "ablations";
  try {
    auto read = [&](const char* key, auto* field) {
      at = absl::StrCat("ablations.", key);
      *field = j.value(key, *field);
    };
    read("hl_gauss", &a.hl_gauss);
    read("shuffle_agents", &a.shuffle_agents);
    read("balanced_batching", &a.balanced_batching);
    read("task_sampling", &a.task_sampling);
    read("agent_id", &a.agent_id);
    read("obs_standardisation", &a.obs_standardisation);
    read("zero_token_after_pad", &a.zero_token_after_pad);
  } catch (const json::exception& e) {
    return KeyError(at, absl::StrCat("wrong value type: ", e.what()));
  }
  if (j.contains("hl_gauss")) {
    // A Q head of the other kind set explicitly (model.q_head) contradicts.
    if (c.model.q_head == model::QHeadKind::kNone) {
      return KeyError("ablations.hl_gauss",
                      "contradicts model.q_head none; give one of them");
    }
    c.model.q_head =
        a.hl_gauss ? model::QHeadKind::kHlGauss : model::QHeadKind::kScalar;
  }
  if (!a.shuffle_agents) {
    if (c.algorithm.permutation == algos::PermutationMode::kPadsLast) {
      return KeyError(
          "ablations.shuffle_agents",
          "false contradicts train.permutation pads_last; give one of them");
    }
    c.algorithm.permutation = algos::PermutationMode::kNone;
    c.mask_padding = false;
  }
  // task_sampling names any of the three mixes and wins when given;
  // balanced_batching false is the paper's ablation (one task per update).
  c.task_sampling = !a.task_sampling.empty() ? a.task_sampling
                    : a.balanced_batching    ? "balanced"
                                             : "one_task";
  if (c.task_sampling != "balanced" && c.task_sampling != "one_task" &&
      c.task_sampling != "proportional") {
    return KeyError("ablations.task_sampling",
                    absl::StrCat("'", c.task_sampling,
                                 "' is not one of balanced, one_task, "
                                 "proportional"));
  }
  c.with_agent_id = a.agent_id;
  c.standardise_obs = a.obs_standardisation;
  c.model.zero_token_after_pad = a.zero_token_after_pad;
  return absl::OkStatus();
}

absl::StatusOr<TrainJobConfig> TrainJobConfigFromJson(const nlohmann::json& j,
                                                      bool for_submit) {
  static const std::vector<std::string> kKeys = {
      "env",          "train_tasks", "algorithm",        "seed",
      "model",        "train",       "ablations",        "dataset",
      "dataset_dirs", "out_dir",     "reference_returns"};
  RETURN_IF_ERROR(jobspec::CheckKnownKeys(j, "", kKeys, OtherJobKeys()));
  TrainJobConfig c;
  std::string at = "env";
  json algo = json::object();
  json train = json::object();
  try {
    if (!j.contains("env")) {
      return KeyError("env", "missing (lbf, rware, connector or smax)");
    }
    c.env = j.at("env").get<std::string>();
    at = "train_tasks";
    if (j.contains("train_tasks")) {
      c.train_tasks = j.at("train_tasks").get<std::vector<std::string>>();
    }
    at = "dataset_dirs";
    if (j.contains("dataset_dirs")) {
      c.dataset_dirs = j.at("dataset_dirs").get<std::vector<std::string>>();
    }
    at = "out_dir";
    c.out_dir = j.value("out_dir", c.out_dir);
    at = "reference_returns";
    if (j.contains("reference_returns")) {
      c.reference_returns =
          j.at("reference_returns").get<std::map<std::string, double>>();
    }
    at = "dataset";
    if (j.contains("dataset")) {
      const json& d = j.at("dataset");
      // rollouts sizes the collect jobs and import names the imported
      // datasets (their digests: part of the cell's identity); the train
      // job reads the rest.
      RETURN_IF_ERROR(jobspec::CheckKnownKeys(
          d, "dataset", {"rollouts", "quality", "max_rollouts", "import"}));
      at = "dataset.quality";
      c.quality = d.value("quality", c.quality);
      at = "dataset.max_rollouts";
      c.max_rollouts = d.value("max_rollouts", c.max_rollouts);
    }
    // The sweep file's `train` section holds the optimiser's keys and the
    // algorithm's hyperparameters; split it between the two structs.
    at = "algorithm";
    if (j.contains("algorithm")) algo["algorithm"] = j.at("algorithm");
    if (j.contains("train")) {
      RETURN_IF_ERROR(jobspec::CheckKnownKeys(
          j.at("train"), "train", TrainConfigKeys(), algos::AlgoConfigKeys()));
      for (const auto& [key, value] : j.at("train").items()) {
        (Contains(algos::AlgoConfigKeys(), key) ? algo : train)[key] = value;
      }
    }
    at = "seed";
    if (j.contains("seed")) train["seed"] = j.at("seed");
  } catch (const json::exception& e) {
    return KeyError(at, absl::StrCat("wrong value type: ", e.what()));
  }
  if (c.quality != "all" && c.quality != "low" && c.quality != "high") {
    return KeyError(
        "dataset.quality",
        absl::StrCat("must be all, low or high, got '", c.quality, "'"));
  }
  if (c.max_rollouts < 0) {
    return KeyError("dataset.max_rollouts", "must be >= 0");
  }
  ASSIGN_OR_RETURN(c.algorithm, algos::AlgoConfigFromJson(algo));
  ASSIGN_OR_RETURN(c.train, TrainConfigFromJson(train));
  if (j.contains("model")) {
    ASSIGN_OR_RETURN(c.model, model::ModelConfigFromJson(j.at("model")));
  }
  RETURN_IF_ERROR(model::ValidateModelSettings(c.model));
  RETURN_IF_ERROR(ApplyAblations(j.value("ablations", json::object()), c));
  if (c.train.execution == "packed" && c.model.zero_token_after_pad) {
    // Packing drops the pads that this ablation makes visible.
    return KeyError("train.execution",
                    "packed contradicts ablations.zero_token_after_pad (pads "
                    "change the loss there); use padded or auto");
  }
  if (c.out_dir.empty() && !for_submit) {
    return KeyError("out_dir", "missing (where checkpoints go)");
  }
  return c;
}

absl::StatusOr<TrainJobConfig> LoadTrainJobConfig(const std::string& path) {
  ASSIGN_OR_RETURN(std::string text, ReadFile(path));
  auto json = jobspec::YamlTextToJson(text);
  if (!json.ok()) {
    return absl::InvalidArgumentError(
        absl::StrCat(path, ": ", json.status().message()));
  }
  auto config = TrainJobConfigFromJson(*json);
  if (!config.ok()) {
    return absl::InvalidArgumentError(
        absl::StrCat(path, ": ", config.status().message()));
  }
  return config;
}

nlohmann::json TrainJobConfigToJson(const TrainJobConfig& c) {
  json train = TrainConfigToJson(c.train);
  train.erase("seed");  // top-level, as in a sweep cell
  json algo = algos::AlgoConfigToJson(c.algorithm);
  for (const auto& key : algos::AlgoConfigKeys()) train[key] = algo[key];
  json model = model::ModelConfigToJson(c.model);
  // Written back as its ablation switch.
  model.erase("zero_token_after_pad");
  json ablations = {{"task_sampling", c.task_sampling},
                    {"agent_id", c.with_agent_id},
                    {"obs_standardisation", c.standardise_obs},
                    {"zero_token_after_pad", c.model.zero_token_after_pad}};
  if (!c.mask_padding) {
    // The only way to turn masking off is the paper's coupled ablation.
    ablations["shuffle_agents"] = false;
    train.erase("permutation");
  }
  return json{
      {"env", c.env},
      {"train_tasks", c.train_tasks},
      {"algorithm", algo["algorithm"]},
      {"seed", c.train.seed},
      {"model", model},
      {"train", train},
      {"ablations", ablations},
      {"dataset", {{"quality", c.quality}, {"max_rollouts", c.max_rollouts}}},
      {"dataset_dirs", c.dataset_dirs},
      {"out_dir", c.out_dir},
      {"reference_returns", c.reference_returns}};
}

}  // namespace mtmarl::train

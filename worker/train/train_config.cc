#include "worker/train/train_config.h"

#include <yaml-cpp/yaml.h>

#include <set>

#include "absl/strings/str_cat.h"
#include "common/file_util.h"

namespace mtmarl::train {

namespace {

absl::Status CheckKeys(const nlohmann::json& j,
                       const std::set<std::string>& keys, const char* where) {
  if (!j.is_object()) {
    return absl::InvalidArgumentError(
        absl::StrCat(where, " must be a mapping"));
  }
  for (const auto& [key, value] : j.items()) {
    if (!keys.count(key)) {
      std::string known;
      for (const auto& k : keys)
        absl::StrAppend(&known, known.empty() ? "" : ", ", k);
      return absl::InvalidArgumentError(absl::StrCat(
          where, ": unknown key '", key, "' (known: ", known, ")"));
    }
  }
  return absl::OkStatus();
}

nlohmann::json YamlNodeToJson(const YAML::Node& node) {
  switch (node.Type()) {
    case YAML::NodeType::Sequence: {
      nlohmann::json arr = nlohmann::json::array();
      for (const auto& item : node) arr.push_back(YamlNodeToJson(item));
      return arr;
    }
    case YAML::NodeType::Map: {
      nlohmann::json obj = nlohmann::json::object();
      for (const auto& kv : node) {
        obj[kv.first.as<std::string>()] = YamlNodeToJson(kv.second);
      }
      return obj;
    }
    case YAML::NodeType::Scalar: {
      const std::string s = node.Scalar();
      if (node.Tag() == "!") return s;  // quoted string
      if (s == "true" || s == "True") return true;
      if (s == "false" || s == "False") return false;
      if (s == "null" || s == "~") return nullptr;
      try {
        size_t pos = 0;
        long long i = std::stoll(s, &pos);
        if (pos == s.size()) return i;
      } catch (...) {
      }
      try {
        size_t pos = 0;
        double d = std::stod(s, &pos);
        if (pos == s.size()) return d;
      } catch (...) {
      }
      return s;
    }
    default:
      return nullptr;
  }
}

}  // namespace

absl::StatusOr<nlohmann::json> YamlToJson(const std::string& text) {
  try {
    return YamlNodeToJson(YAML::Load(text));
  } catch (const YAML::Exception& e) {
    return absl::InvalidArgumentError(
        absl::StrCat("YAML parse error: ", e.what()));
  }
}

nlohmann::json TrainConfigToJson(const TrainConfig& c) {
  return nlohmann::json{{"num_updates", c.num_updates},
                        {"learning_rate", c.learning_rate},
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
}

absl::StatusOr<TrainConfig> TrainConfigFromJson(const nlohmann::json& j) {
  static const std::set<std::string> kKeys = {
      "num_updates", "learning_rate", "adam_beta1",       "adam_beta2",
      "adam_eps",    "max_grad_norm", "batch_size",       "seq_len",
      "eval_every",  "eval_episodes", "checkpoint_every", "log_every",
      "seed",        "device",        "torch_threads"};
  if (auto s = CheckKeys(j, kKeys, "train"); !s.ok()) return s;
  TrainConfig c;
  try {
    c.num_updates = j.value("num_updates", c.num_updates);
    c.learning_rate = j.value("learning_rate", c.learning_rate);
    c.adam_beta1 = j.value("adam_beta1", c.adam_beta1);
    c.adam_beta2 = j.value("adam_beta2", c.adam_beta2);
    c.adam_eps = j.value("adam_eps", c.adam_eps);
    c.max_grad_norm = j.value("max_grad_norm", c.max_grad_norm);
    c.batch_size = j.value("batch_size", c.batch_size);
    c.seq_len = j.value("seq_len", c.seq_len);
    c.eval_every = j.value("eval_every", c.eval_every);
    c.eval_episodes = j.value("eval_episodes", c.eval_episodes);
    c.checkpoint_every = j.value("checkpoint_every", c.checkpoint_every);
    c.log_every = j.value("log_every", c.log_every);
    c.seed = j.value("seed", c.seed);
    c.device = j.value("device", c.device);
    c.torch_threads = j.value("torch_threads", c.torch_threads);
  } catch (const nlohmann::json::exception& e) {
    return absl::InvalidArgumentError(
        absl::StrCat("train: wrong value type: ", e.what()));
  }
  auto bad = [](const std::string& m) {
    return absl::InvalidArgumentError(absl::StrCat("train: ", m));
  };
  if (c.num_updates < 0) return bad("num_updates must be >= 0");
  if (!(c.learning_rate > 0)) return bad("learning_rate must be > 0");
  if (!(c.max_grad_norm > 0)) return bad("max_grad_norm must be > 0");
  if (c.batch_size <= 0) return bad("batch_size must be > 0");
  if (c.seq_len < 2)
    return bad("seq_len must be >= 2 (TD targets need a next step)");
  if (c.eval_every < 0 || c.checkpoint_every < 0 || c.log_every <= 0) {
    return bad("eval_every, checkpoint_every must be >= 0 and log_every > 0");
  }
  if (c.eval_episodes <= 0) return bad("eval_episodes must be > 0");
  if (c.device != "auto" && c.device != "cpu" &&
      c.device.rfind("cuda", 0) != 0) {
    return bad(
        absl::StrCat("device '", c.device, "' must be auto, cpu or cuda[:K]"));
  }
  return c;
}

absl::StatusOr<TrainJobConfig> TrainJobConfigFromJson(const nlohmann::json& j) {
  static const std::set<std::string> kKeys = {
      "env",          "train_tasks",   "dataset_dirs",
      "algorithm",    "model",         "train",
      "out_dir",      "with_agent_id", "reference_returns",
      "quality",      "max_rollouts",  "balance_tasks",
      "mask_padding", "task_sampling", "standardise_obs"};
  if (auto s = CheckKeys(j, kKeys, "job config"); !s.ok()) return s;
  TrainJobConfig c;
  try {
    if (!j.contains("env")) {
      return absl::InvalidArgumentError(
          "job config: missing 'env' (lbf, rware, connector or smax)");
    }
    c.env = j.at("env").get<std::string>();
    if (j.contains("train_tasks")) {
      c.train_tasks = j.at("train_tasks").get<std::vector<std::string>>();
    }
    if (j.contains("dataset_dirs")) {
      c.dataset_dirs = j.at("dataset_dirs").get<std::vector<std::string>>();
    }
    c.out_dir = j.value("out_dir", c.out_dir);
    c.with_agent_id = j.value("with_agent_id", c.with_agent_id);
    c.quality = j.value("quality", c.quality);
    if (c.quality != "all" && c.quality != "low" && c.quality != "high") {
      return absl::InvalidArgumentError(
          "job config: 'quality' must be all, low or high, got '" + c.quality +
          "'");
    }
    c.max_rollouts = j.value("max_rollouts", c.max_rollouts);
    if (c.max_rollouts < 0) {
      return absl::InvalidArgumentError(
          "job config: 'max_rollouts' must be >= 0");
    }
    if (j.contains("balance_tasks")) {
      c.task_sampling =
          j.at("balance_tasks").get<bool>() ? "balanced" : "one_task";
    }
    if (j.contains("task_sampling")) {
      const std::string ts = j.at("task_sampling").get<std::string>();
      if (j.contains("balance_tasks") && ts != c.task_sampling) {
        return absl::InvalidArgumentError(absl::StrCat(
            "job config: 'balance_tasks' (", c.task_sampling,
            ") and 'task_sampling' (", ts, ") disagree; give one of them"));
      }
      c.task_sampling = ts;
    }
    if (c.task_sampling != "balanced" && c.task_sampling != "one_task" &&
        c.task_sampling != "proportional") {
      return absl::InvalidArgumentError(
          "job config: 'task_sampling' must be balanced, one_task or "
          "proportional, got '" +
          c.task_sampling + "'");
    }
    c.mask_padding = j.value("mask_padding", c.mask_padding);
    c.standardise_obs = j.value("standardise_obs", c.standardise_obs);
    if (j.contains("reference_returns")) {
      c.reference_returns =
          j.at("reference_returns").get<std::map<std::string, double>>();
    }
  } catch (const nlohmann::json::exception& e) {
    return absl::InvalidArgumentError(
        absl::StrCat("job config: wrong value type: ", e.what()));
  }
  if (j.contains("algorithm")) {
    nlohmann::json a = j.at("algorithm");
    if (a.is_string()) a = nlohmann::json{{"algorithm", a}};
    auto algo = algos::AlgoConfigFromJson(a);
    if (!algo.ok()) return algo.status();
    c.algorithm = *algo;
  }
  if (j.contains("model")) {
    auto m = model::ModelConfigFromJson(j.at("model"));
    if (!m.ok()) return m.status();
    c.model = *m;
  }
  if (j.contains("train")) {
    auto t = TrainConfigFromJson(j.at("train"));
    if (!t.ok()) return t.status();
    c.train = *t;
  }
  if (c.out_dir.empty()) {
    return absl::InvalidArgumentError(
        "job config: missing 'out_dir' (where checkpoints go)");
  }
  return c;
}

absl::StatusOr<TrainJobConfig> LoadTrainJobConfig(const std::string& path) {
  auto text = ReadFile(path);
  if (!text.ok()) return text.status();
  auto json = YamlToJson(*text);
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
  return nlohmann::json{{"env", c.env},
                        {"train_tasks", c.train_tasks},
                        {"dataset_dirs", c.dataset_dirs},
                        {"algorithm", algos::AlgoConfigToJson(c.algorithm)},
                        {"model", model::ModelConfigToJson(c.model)},
                        {"train", TrainConfigToJson(c.train)},
                        {"out_dir", c.out_dir},
                        {"with_agent_id", c.with_agent_id},
                        {"quality", c.quality},
                        {"max_rollouts", c.max_rollouts},
                        {"task_sampling", c.task_sampling},
                        {"mask_padding", c.mask_padding},
                        {"standardise_obs", c.standardise_obs},
                        {"reference_returns", c.reference_returns}};
}

}  // namespace mtmarl::train

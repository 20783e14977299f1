#include "worker/eval/evaluator.h"

#include <torch/torch.h>

#include <algorithm>
#include <chrono>
#include <cstring>

#include "absl/strings/str_cat.h"
#include "common/rng.h"
#include "common/status_macros.h"
#include "envs/core/vec_env.h"
#include "envs/registry/registry.h"
#include "worker/algos/algorithm.h"
#include "worker/checkpoint/checkpoint.h"
#include "worker/model/sable.h"
#include "worker/model/sable_exec.h"

namespace mtmarl::eval {

absl::StatusOr<ActionSelection> ParseActionSelection(const std::string& name) {
  if (name == "auto") return ActionSelection::kAuto;
  if (name == "sample") return ActionSelection::kSample;
  if (name == "greedy") return ActionSelection::kGreedy;
  return absl::InvalidArgumentError(
      absl::StrCat("unknown action selection '", name,
                   "'; expected auto, sample or greedy"));
}

const char* ActionSelectionName(ActionSelection s) {
  switch (s) {
    case ActionSelection::kAuto:
      return "auto";
    case ActionSelection::kSample:
      return "sample";
    case ActionSelection::kGreedy:
      return "greedy";
  }
  return "?";
}

absl::StatusOr<algos::ActionRule> ResolveActionRule(ActionSelection selection,
                                                    algos::AlgorithmKind kind) {
  const bool cql = kind == algos::AlgorithmKind::kCql;
  switch (selection) {
    case ActionSelection::kAuto:
      return cql ? algos::ActionRule::kGreedyQ
                 : algos::ActionRule::kSamplePolicy;
    case ActionSelection::kGreedy:
      return cql ? algos::ActionRule::kGreedyQ
                 : algos::ActionRule::kGreedyPolicy;
    case ActionSelection::kSample:
      if (cql) {
        return absl::InvalidArgumentError(
            "MT CQL-Sable has no trained policy to sample from; use --action "
            "greedy "
            "(or auto)");
      }
      return algos::ActionRule::kSamplePolicy;
  }
  return absl::InvalidArgumentError("bad action selection");
}

namespace {

double Mean(const std::vector<double>& v) {
  double s = 0;
  for (double x : v) s += x;
  return v.empty() ? 0 : s / v.size();
}

// One env step through the net's recurrent API (any device): batched
// encoder, then one batched decoder pass per agent; writes the actions of
// the active instances into `actions` ([B, N_max]).
void StepReference(model::SableNetImpl& net, algos::ActionRule rule,
                   const torch::Device& device, const std::vector<float>& obs,
                   const std::vector<uint8_t>& masks,
                   const std::vector<int>& active, int n, int n_max, int o,
                   int a, Rng& rng, std::vector<float>* uniforms_buf,
                   model::SableState* state_ptr,
                   std::vector<int32_t>* actions_buf) {
  std::vector<float>& uniforms = *uniforms_buf;
  model::SableState& state = *state_ptr;
  std::vector<int32_t>& actions = *actions_buf;
  const int ea = static_cast<int>(active.size());
  auto obs_h = torch::empty({ea, n, o});
  auto legal_h = torch::empty({ea, n, a}, torch::kBool);
  float* op = obs_h.data_ptr<float>();
  bool* lp = legal_h.data_ptr<bool>();
  for (int k = 0; k < ea; ++k) {
    const int b = active[k];
    std::memcpy(op + static_cast<size_t>(k) * n * o,
                obs.data() + static_cast<size_t>(b) * n_max * o,
                sizeof(float) * n * o);
    const uint8_t* m = masks.data() + static_cast<size_t>(b) * n_max * a;
    for (int j = 0; j < n * a; ++j)
      lp[static_cast<size_t>(k) * n * a + j] = m[j] != 0;
  }
  auto obs_d = obs_h.to(device);
  auto illegal_d = legal_h.to(device).logical_not();
  net.BeginStep(&state, torch::Tensor());
  auto rep = net.EncodeStep(obs_d, &state);
  auto cross_q = net.CrossQueries(rep);
  auto token = torch::zeros(
      {ea}, torch::TensorOptions().dtype(torch::kInt64).device(device));
  std::vector<torch::Tensor> chosen;
  for (int i = 0; i < n; ++i) {
    auto u = net.DecodeAgent(token, rep.select(1, i), cross_q, i, &state);
    const auto illegal = illegal_d.select(1, i);
    torch::Tensor act;
    if (rule == algos::ActionRule::kGreedyQ) {
      act = net.QValues(u, nullptr)
                .masked_fill(illegal, model::kMaskedValue)
                .argmax(-1);
    } else {
      auto logits =
          net.PolicyLogits(u).masked_fill(illegal, model::kMaskedValue);
      if (rule == algos::ActionRule::kGreedyPolicy) {
        act = logits.argmax(-1);
      } else {
        // Inverse-CDF sampling with uniforms from the project RNG; u in
        // (0, total] so zero-probability (illegal) actions are never hit.
        auto cdf = torch::softmax(logits, -1).cumsum(-1);
        uniforms.resize(ea);
        for (int k = 0; k < ea; ++k)
          uniforms[k] = static_cast<float>(1.0 - rng.Uniform());
        auto uu = torch::from_blob(uniforms.data(), {ea, 1}).to(device) *
                  cdf.select(-1, a - 1).unsqueeze(-1);
        act = cdf.lt(uu).sum(-1).clamp_max(a - 1);
      }
    }
    chosen.push_back(act);
    token = act + 1;
  }
  auto acts =
      torch::stack(chosen, 1).to(torch::kCPU, torch::kInt32).contiguous();
  const int32_t* ap = acts.data_ptr<int32_t>();
  for (int k = 0; k < ea; ++k) {
    std::memcpy(actions.data() + static_cast<size_t>(active[k]) * n_max,
                ap + static_cast<size_t>(k) * n, sizeof(int32_t) * n);
  }
}

}  // namespace

absl::Status CheckReferenceReturn(const std::string& task, double reference) {
  if (std::isnan(reference)) return absl::OkStatus();
  if (std::isfinite(reference) && reference > 0) return absl::OkStatus();
  return absl::InvalidArgumentError(absl::StrCat(
      "task '", task, "': reference return ", reference,
      " is not a positive number; normalised scores divide by it, so a value "
      "<= 0 would flip or break them. The reference is the expert's mean "
      "return recorded in the task's dataset manifest (or given with "
      "--reference TASK=RETURN); fix the task's expert or give a positive "
      "reference"));
}

absl::StatusOr<TaskEvalResult> EvaluateTask(model::SableNetImpl& net,
                                            algos::ActionRule rule,
                                            const envs::FamilyLayout& layout,
                                            const envs::Task& task,
                                            const EvalOptions& options,
                                            double reference_return,
                                            const ProgressCallback& progress) {
  RETURN_IF_ERROR(CheckReferenceReturn(task.name, reference_return));
  const int task_index = layout.IndexOf(&task);
  if (task_index < 0) {
    return absl::InvalidArgumentError(absl::StrCat(
        "task '", task.name, "' is not in the model's family layout (",
        layout.tasks().empty() ? "?" : layout.tasks()[0]->family,
        ", observation variant '",
        layout.tasks().empty() ? "?" : layout.tasks()[0]->variant,
        "'); a checkpoint evaluates only tasks of the env family and "
        "observation variant it was trained on"));
  }
  const model::ModelConfig& mc = net.config();
  if (layout.obs_width() != mc.obs_width ||
      layout.max_actions() != mc.num_actions) {
    return absl::InvalidArgumentError(
        absl::StrCat("layout gives obs width ", layout.obs_width(), " and ",
                     layout.max_actions(), " actions but the model expects ",
                     mc.obs_width, " and ", mc.num_actions));
  }
  if (options.episodes <= 0)
    return absl::InvalidArgumentError("episodes must be > 0");
  const data::ObsStandardisation& standardise = options.obs_standardisation;
  if (standardise.enabled() && standardise.width() != layout.obs_width()) {
    return absl::InvalidArgumentError(
        absl::StrCat("observation standardisation has ", standardise.width(),
                     " features, the layout ", layout.obs_width()));
  }
  const bool wants_q = rule == algos::ActionRule::kGreedyQ;
  if (wants_q ? mc.q_head == model::QHeadKind::kNone : !mc.policy_head) {
    return absl::InvalidArgumentError(absl::StrCat(
        "action rule ", algos::ActionRuleName(rule), " needs a ",
        wants_q ? "Q" : "policy", " head, which this model does not have"));
  }
  const int n = task.spec.num_agents, n_max = layout.max_agents();
  const int o = layout.obs_width(), a = layout.max_actions();
  const int total = options.episodes;
  const int wave =
      options.max_parallel > 0 ? std::min(options.max_parallel, total) : total;
  const torch::Device device = net.parameters().front().device();
  const auto start = std::chrono::steady_clock::now();

  const bool fast = options.fast_cpu_path && device.is_cpu();
  std::unique_ptr<model::SableExecutor> exec;
  if (fast) {
    ASSIGN_OR_RETURN(exec, model::SableExecutor::Create(net, n, wave));
  }
  const model::ExecActionRule exec_rule =
      rule == algos::ActionRule::kGreedyQ ? model::ExecActionRule::kGreedyQ
      : rule == algos::ActionRule::kGreedyPolicy
          ? model::ExecActionRule::kGreedyPolicy
          : model::ExecActionRule::kSamplePolicy;

  TaskEvalResult res;
  res.task = task.name;
  res.action_rule = algos::ActionRuleName(rule);
  res.obs_standardised = standardise.enabled();
  std::vector<envs::EpisodeInfo> infos;
  c10::InferenceMode inference_mode;  // cheaper than NoGradGuard per op
  for (int first = 0; first < total; first += wave) {
    const int e = std::min(wave, total - first);
    envs::VecEnvConfig vc;
    vc.seed = options.seed;
    vc.first_instance = static_cast<uint64_t>(first);
    vc.num_threads = options.env_threads;
    vc.auto_reset = false;
    // The buffers below live for the whole wave and are only read here, so
    // the padding need not be rewritten every step.
    vc.buffers_persist = true;
    ASSIGN_OR_RETURN(auto vec,
                     envs::VecEnv::Create(
                         layout, std::vector<const envs::Task*>(e, &task), vc));
    std::vector<float> obs(static_cast<size_t>(e) * n_max * o),
        rewards(e * n_max), team(e);
    std::vector<uint8_t> masks(static_cast<size_t>(e) * n_max * a), term(e),
        trunc(e);
    std::vector<int32_t> actions(static_cast<size_t>(e) * n_max, 0);
    envs::VecStepBuffers bufs{absl::MakeSpan(obs),     absl::MakeSpan(masks),
                              absl::MakeSpan(rewards), absl::MakeSpan(team),
                              absl::MakeSpan(term),    absl::MakeSpan(trunc)};
    vec->ResetAll(bufs);
    // With standardisation the network reads a standardised copy (the env
    // writes only the native features each step, so `obs` stays raw); pads
    // stay zero.
    std::vector<float> std_obs;
    if (standardise.enabled()) std_obs.assign(obs.size(), 0.f);
    const std::vector<float>& net_obs = standardise.enabled() ? std_obs : obs;
    model::SableState state;
    if (fast) {
      exec->Reset(e);
    } else {
      state = net.InitialState(e, device);
    }
    std::vector<int> active(e);
    for (int b = 0; b < e; ++b) active[b] = b;
    std::vector<double> returns(e, 0.0);
    Rng rng(options.seed, 0x5eed0000ULL + static_cast<uint64_t>(first));
    const int64_t max_steps = 100LL * std::max(1, task.spec.time_limit) + 100;
    std::vector<float> uniforms;
    for (int64_t t = 0; !active.empty(); ++t) {
      if (t > max_steps) {
        return absl::InternalError(absl::StrCat(
            task.name, ": episodes did not end within ", max_steps, " steps"));
      }
      const int ea = static_cast<int>(active.size());
      if (standardise.enabled()) {
        for (int b : active) {
          for (int i = 0; i < n; ++i) {
            const size_t row = (static_cast<size_t>(b) * n_max + i) * o;
            std::copy_n(obs.data() + row, o, std_obs.data() + row);
            standardise.ApplyRow(std_obs.data() + row);
          }
        }
      }
      if (fast) {
        // Same draws in the same order as the reference path below.
        if (exec_rule == model::ExecActionRule::kSamplePolicy) {
          uniforms.resize(static_cast<size_t>(n) * ea);
          for (float& u : uniforms) u = static_cast<float>(1.0 - rng.Uniform());
        }
        model::ExecStepIo io;
        io.obs = net_obs.data();
        io.obs_row_stride = static_cast<int64_t>(n_max) * o;
        io.legal = masks.data();
        io.legal_row_stride = static_cast<int64_t>(n_max) * a;
        io.source_rows = active.data();
        io.uniforms = uniforms.data();
        io.actions = actions.data();
        io.action_row_stride = n_max;
        exec->Step(io, exec_rule);
      } else {
        StepReference(net, rule, device, net_obs, masks, active, n, n_max, o, a,
                      rng, &uniforms, &state, &actions);
      }
      vec->Step(actions, bufs);
      std::vector<int64_t> keep;
      std::vector<int> still;
      for (int k = 0; k < ea; ++k) {
        const int b = active[k];
        returns[b] += team[b];
        if (term[b] || trunc[b]) {
          res.returns.push_back(returns[b]);
          res.lengths.push_back(vec->last_episode_length(b));
          infos.push_back(vec->last_episode_info(b));
        } else {
          keep.push_back(k);
          still.push_back(b);
        }
      }
      if (static_cast<int>(still.size()) != ea && !still.empty()) {
        if (fast) {
          exec->KeepRows(keep);
        } else {
          auto idx = torch::tensor(keep, torch::kInt64).to(device);
          for (auto* group : {&state.enc, &state.dec_self, &state.dec_cross}) {
            for (auto& s : *group) s = s.index_select(0, idx);
          }
        }
      }
      active.swap(still);
    }
    if (progress) progress(task.name, first + e, total);
  }
  res.episodes = static_cast<int>(res.returns.size());
  res.mean_return = Mean(res.returns);
  double var = 0;
  for (double r : res.returns)
    var += (r - res.mean_return) * (r - res.mean_return);
  res.std_return = std::sqrt(var / std::max<size_t>(1, res.returns.size()));
  res.min_return = *std::min_element(res.returns.begin(), res.returns.end());
  res.max_return = *std::max_element(res.returns.begin(), res.returns.end());
  double len = 0;
  for (int l : res.lengths) len += l;
  res.mean_length = len / res.episodes;
  res.reference_return = reference_return;
  if (std::isfinite(reference_return)) {  // > 0, checked above
    res.normalised_return = res.mean_return / reference_return;
  }
  double won = 0, deliveries = 0, connections = 0, eaten = 0;
  for (const auto& info : infos) {
    won += info.won;
    deliveries += info.deliveries;
    connections += info.connections;
    eaten += info.percent_eaten;
  }
  const double k = res.episodes;
  if (task.family == "smax") res.win_rate = won / k;
  if (task.family == "rware") res.mean_deliveries = deliveries / k;
  if (task.family == "connector") res.mean_connections = connections / k;
  if (task.family == "lbf") res.mean_percent_eaten = eaten / k;
  res.seconds =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - start)
          .count();
  return res;
}

absl::StatusOr<envs::FamilyLayout> LayoutFromMeta(const nlohmann::json& meta) {
  if (!meta.contains(checkpoint::kMetaLayoutTasks) ||
      !meta[checkpoint::kMetaLayoutTasks].is_array()) {
    return absl::InvalidArgumentError(
        "checkpoint meta has no 'layout_tasks' (not written by RunTraining)");
  }
  std::vector<const envs::Task*> tasks;
  for (const auto& name : meta[checkpoint::kMetaLayoutTasks]) {
    ASSIGN_OR_RETURN(const envs::Task* t,
                     envs::FindTask(name.get<std::string>()));
    tasks.push_back(t);
  }
  return envs::FamilyLayout::Create(
      tasks, meta.value(checkpoint::kMetaWithAgentId, true));
}

absl::StatusOr<EvalReport> EvaluateCheckpoint(
    const EvalJobConfig& config, const ProgressCallback& progress) {
  try {
    checkpoint::CheckpointInfo info;
    ASSIGN_OR_RETURN(auto net, checkpoint::LoadModelFromCheckpoint(
                                   config.checkpoint, config.device, &info));
    ASSIGN_OR_RETURN(envs::FamilyLayout layout, LayoutFromMeta(info.meta));
    ASSIGN_OR_RETURN(
        algos::ActionRule rule,
        ResolveActionRule(config.options.selection, info.algorithm.kind));
    std::vector<std::string> names = config.tasks;
    if (names.empty() && info.meta.contains(checkpoint::kMetaTrainTasks)) {
      names = info.meta[checkpoint::kMetaTrainTasks]
                  .get<std::vector<std::string>>();
    }
    if (names.empty())
      return absl::InvalidArgumentError("no tasks to evaluate");
    std::map<std::string, double> refs;
    if (info.meta.contains(checkpoint::kMetaReferenceReturns)) {
      refs = info.meta[checkpoint::kMetaReferenceReturns]
                 .get<std::map<std::string, double>>();
    }
    for (const auto& [k, v] : config.reference_returns) refs[k] = v;
    EvalOptions options = config.options;
    if (info.meta.contains(checkpoint::kMetaObsStandardisation)) {
      ASSIGN_OR_RETURN(options.obs_standardisation,
                       data::ObsStandardisation::FromJson(
                           info.meta[checkpoint::kMetaObsStandardisation],
                           layout.obs_width()));
    }
    // Every reference is checked before any episode runs (no partial report).
    for (const std::string& name : names) {
      auto it = refs.find(name);
      if (it != refs.end())
        RETURN_IF_ERROR(CheckReferenceReturn(name, it->second));
    }
    EvalReport report;
    report.checkpoint = config.checkpoint;
    report.checkpoint_step = info.step;
    report.algorithm = algos::AlgorithmName(info.algorithm.kind);
    double norm_sum = 0;
    int norm_count = 0;
    for (const std::string& name : names) {
      ASSIGN_OR_RETURN(const envs::Task* task, envs::FindTask(name));
      auto it = refs.find(name);
      ASSIGN_OR_RETURN(
          TaskEvalResult r,
          EvaluateTask(*net, rule, layout, *task, options,
                       it == refs.end() ? NAN : it->second, progress));
      report.mean_return += r.mean_return / names.size();
      if (std::isfinite(r.normalised_return)) {
        norm_sum += r.normalised_return;
        ++norm_count;
      }
      report.tasks.push_back(std::move(r));
    }
    if (norm_count > 0) report.mean_normalised_return = norm_sum / norm_count;
    return report;
  } catch (const std::exception& e) {
    const auto* c10e = dynamic_cast<const c10::Error*>(&e);
    return absl::InternalError(
        absl::StrCat("evaluation: LibTorch error: ",
                     c10e ? c10e->what_without_backtrace() : e.what()));
  }
}

namespace {
nlohmann::json Num(double x) {
  return std::isfinite(x) ? nlohmann::json(x) : nlohmann::json();
}
}  // namespace

nlohmann::json TaskEvalResultToJson(const TaskEvalResult& r,
                                    bool with_episodes) {
  nlohmann::json j = {{"task", r.task},
                      {"episodes", r.episodes},
                      {"mean_return", r.mean_return},
                      {"std_return", r.std_return},
                      {"min_return", r.min_return},
                      {"max_return", r.max_return},
                      {"reference_return", Num(r.reference_return)},
                      {"normalised_return", Num(r.normalised_return)},
                      {"mean_length", r.mean_length},
                      {"win_rate", Num(r.win_rate)},
                      {"mean_deliveries", Num(r.mean_deliveries)},
                      {"mean_connections", Num(r.mean_connections)},
                      {"mean_percent_eaten", Num(r.mean_percent_eaten)},
                      {"seconds", r.seconds},
                      {"action_rule", r.action_rule},
                      {"obs_standardised", r.obs_standardised}};
  if (with_episodes) {
    j["returns"] = r.returns;
    j["lengths"] = r.lengths;
  }
  return j;
}

nlohmann::json EvalReportToJson(const EvalReport& report, bool with_episodes) {
  nlohmann::json tasks = nlohmann::json::array();
  for (const auto& t : report.tasks)
    tasks.push_back(TaskEvalResultToJson(t, with_episodes));
  return {{"checkpoint", report.checkpoint},
          {"checkpoint_step", report.checkpoint_step},
          {"algorithm", report.algorithm},
          {"mean_return", report.mean_return},
          {"mean_normalised_return", Num(report.mean_normalised_return)},
          {"tasks", tasks}};
}

}  // namespace mtmarl::eval

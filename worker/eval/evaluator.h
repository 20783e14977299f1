// File: worker/eval/evaluator.h
//
// The paper's evaluation protocol (docs/models.md, 'Evaluation'): a Sable
// checkpoint run on a set of tasks, 320 episodes per task by default. All
// episodes of a task are stepped together through one envs::VecEnv in the
// model's padded family layout; every env step is one batched encoder pass plus
// one batched decoder pass per agent (autoregressive over agents, native agent
// order, no permutation), with the recurrent retention state carried across
// steps. On the CPU this runs through model::SableExecutor (worker/model/
// sable_exec.h), elsewhere through the net's recurrent API.
// Each VecEnv instance plays exactly one episode; finished episodes leave the
// batch (their rows of the state are dropped), so the memory of a finished
// episode never leaks into another.
//
// Action choice (docs/models.md, 'Evaluation', ActionSelection): auto = the
// algorithm's default (MT Oryx and MT BC-Sable sample from the masked policy,
// MT CQL-Sable is greedy on Q); sample / greedy force one. Sampling draws from
// mtmarl::Rng (seeded per task and wave), so a seed gives identical returns.
//
// Functions are stateless; the model must not be used concurrently.
#ifndef MTMARL_WORKER_EVAL_EVALUATOR_H_
#define MTMARL_WORKER_EVAL_EVALUATOR_H_

#include <cmath>
#include <functional>
#include <map>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "envs/core/family_layout.h"
#include "envs/core/task.h"
#include "nlohmann/json.hpp"
#include "jobspec/algo_config.h"
#include "worker/data/obs_standardise.h"

namespace mtmarl::model {
class SableNetImpl;
}
namespace mtmarl::algos {
enum class ActionRule;
}

namespace mtmarl::eval {

enum class ActionSelection { kAuto, kSample, kGreedy };
absl::StatusOr<ActionSelection> ParseActionSelection(const std::string& name);
const char* ActionSelectionName(ActionSelection selection);
// kAuto -> the algorithm default; kGreedy -> argmax Q for CQL, argmax policy
// otherwise; kSample -> sample the policy (INVALID_ARGUMENT for CQL-Sable,
// whose policy head is not trained).
absl::StatusOr<algos::ActionRule> ResolveActionRule(ActionSelection selection,
                                                    algos::AlgorithmKind kind);

struct EvalOptions {
  int episodes = 320;  // per task (paper's absolute metric)
  ActionSelection selection = ActionSelection::kAuto;
  uint64_t seed = 0;     // env seeds (seed, instance) and sampling
  int env_threads = 1;   // VecEnv stepping threads
  int max_parallel = 0;  // episodes stepped together; 0 = all of a task
  // CPU models run through model::SableExecutor (fused weights, token
  // tables, fused loops; same maths). false = the net's recurrent API
  // (always used on other devices); kept for tests and benchmarks.
  bool fast_cpu_path = true;
  // z-scores of the training datasets (checkpoint meta
  // checkpoint::kMetaObsStandardisation), applied to the real agents'
  // observation rows before the network sees them; empty = off.
  data::ObsStandardisation obs_standardisation;
};

struct TaskEvalResult {
  std::string task;
  int episodes = 0;
  double mean_return = 0, std_return = 0, min_return = 0, max_return = 0;
  double reference_return = NAN;   // NaN when none was given
  double normalised_return = NAN;  // mean / reference
  double mean_length = 0;
  double win_rate = NAN;            // SMAX
  double mean_deliveries = NAN;     // RWARE
  double mean_connections = NAN;    // Connector
  double mean_percent_eaten = NAN;  // LBF
  std::vector<double> returns;
  std::vector<int> lengths;
  double seconds = 0;
  std::string action_rule;
  bool obs_standardised = false;  // EvalOptions::obs_standardisation applied
};

struct EvalReport {
  std::string checkpoint;
  int64_t checkpoint_step = 0;
  std::string algorithm;
  std::vector<TaskEvalResult> tasks;
  double mean_return = 0;
  double mean_normalised_return = NAN;  // over tasks with a reference
};

// Called after each finished batch of episodes of a task.
using ProgressCallback =
    std::function<void(const std::string& task, int done, int total)>;

// A task's reference return (the normaliser of its score) must be a positive
// finite number: a negative one would flip the sign of the normalised score
// and zero divides by zero. NaN means "no reference given" and is OK.
// INVALID_ARGUMENT naming the task otherwise.
absl::Status CheckReferenceReturn(const std::string& task, double reference);

// Evaluates `net` (already on its device) on one task of `layout`.
// INVALID_ARGUMENT if the task is not in the layout, the widths differ
// from the model's, or the reference return fails CheckReferenceReturn.
absl::StatusOr<TaskEvalResult> EvaluateTask(
    model::SableNetImpl& net, algos::ActionRule rule,
    const envs::FamilyLayout& layout, const envs::Task& task,
    const EvalOptions& options, double reference_return = NAN,
    const ProgressCallback& progress = nullptr);

struct EvalJobConfig {
  std::string checkpoint;
  std::vector<std::string> tasks;  // empty = the checkpoint's training tasks
  EvalOptions options;
  std::string device = "auto";
  std::map<std::string, double> reference_returns;  // overrides checkpoint meta
};

absl::StatusOr<EvalReport> EvaluateCheckpoint(
    const EvalJobConfig& config, const ProgressCallback& progress = nullptr);

nlohmann::json TaskEvalResultToJson(const TaskEvalResult& r,
                                    bool with_episodes);
nlohmann::json EvalReportToJson(const EvalReport& report,
                                bool with_episodes = false);

// Rebuilds the family layout recorded in a checkpoint's meta
// (checkpoint::kMetaLayoutTasks, kMetaWithAgentId).
absl::StatusOr<envs::FamilyLayout> LayoutFromMeta(const nlohmann::json& meta);

}  // namespace mtmarl::eval

#endif  // MTMARL_WORKER_EVAL_EVALUATOR_H_

// File: jobspec/train_config.h
//
// The training job in the job vocabulary: TrainConfig (optimiser, schedule,
// evaluation cadence, checkpoints) and TrainJobConfig, the whole description
// of one training job. One JSON form serves three readers, with the key
// names users write in sweep files (docs/sweep-file.md, 'Keys'):
//   - a sweep cell's train payload, built by the sweep expander (which
//     validates every cell with TrainJobConfigFromJson at submit),
//   - mtworker, which parses that payload with the same function,
//   - `mttrain --config FILE` (YAML or JSON).
//
//   env: rware
//   train_tasks: [tiny-2ag, small-4ag]
//   algorithm: oryx                 # oryx | cql | bc
//   seed: 0
//   model: {embed_dim: 64, heads: 4, blocks: 1}
//   train: {updates: 400, lr: 0.001, batch_size: 480, gamma: 0.99, ...}
//   ablations: {hl_gauss: true, shuffle_agents: true, task_sampling: ...}
//   dataset: {quality: all}
//   dataset_dirs: [...]             # mttrain; mtworker fills them in
//   out_dir: /tmp/run               # mttrain; mtworker fills it in
//
// `train` holds the optimiser keys (TrainConfig) and the algorithm's
// hyperparameters (AlgoConfig, jobspec/algo_config.h), as in a sweep file.
// `ablations` are the paper's switches; they set fields of the structs
// (ApplyAblations below is their one definition; TrainJobConfigToJson writes
// them back from the fields). Keys of the other parts of
// a sweep cell (test_tasks, collect, extra, the payload's ids) are accepted
// and ignored. Plain data, no LibTorch; thread-compatible.
#ifndef MTMARL_JOBSPEC_TRAIN_CONFIG_H_
#define MTMARL_JOBSPEC_TRAIN_CONFIG_H_

#include <cstdint>
#include <map>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "jobspec/algo_config.h"
#include "jobspec/model_config.h"
#include "nlohmann/json.hpp"

namespace mtmarl::train {

struct TrainConfig {
  int64_t updates = 60000;  // paper: 60,000 updates
  double lr = 1e-3;         // paper (og-marl default 3e-4), constant
  double adam_beta1 = 0.9;
  double adam_beta2 = 0.999;
  double adam_eps = 1e-8;       // optax default; no weight decay
  double max_grad_norm = 10.0;  // clip by global norm before Adam
  int batch_size = 480;         // sequences per update (task-balanced)
  int seq_len = 20;             // T, env steps per sampled window
  // Periodic evaluation on the training tasks to pick the best checkpoint:
  // paper 600 evaluations x 32 episodes over 60,000 updates. 0 disables.
  int64_t eval_every = 100;
  int eval_episodes = 32;
  int64_t checkpoint_every = 1000;  // latest checkpoint; 0 = only at the end
  int64_t log_every = 10;           // metrics callback cadence (updates)
  uint64_t seed = 0;                // model init, permutations, eval seeds
  std::string device = "auto";      // auto | cpu | cuda | cuda:K
  int torch_threads = 0;            // intra-op threads; 0 = LibTorch default
  // How an update runs the network (docs/models.md, 'Training'): "packed"
  // runs each task's sequences at its own agent count (no pad token is
  // computed), "padded" runs the whole batch at N_max with pads masked;
  // "auto" (default) = packed unless the job makes pads visible
  // (ablations.zero_token_after_pad), then padded. Both give the same
  // losses and gradients up to float summation order. Written to JSON only
  // when not "auto", so existing payloads, job ids and checkpoints keep
  // their bytes.
  std::string execution = "auto";
};

// Whether an update runs packed: execution "packed", or "auto" without
// zero_token_after_pad. (TrainJobConfigFromJson rejects "packed" together
// with zero_token_after_pad.)
bool UsesPackedExecution(const TrainConfig& train, bool zero_token_after_pad);

// JSON keys are the field names. TrainConfigFromJson rejects unknown keys
// (jobspec::KeyError "train.<key>").
nlohmann::json TrainConfigToJson(const TrainConfig& config);
absl::StatusOr<TrainConfig> TrainConfigFromJson(const nlohmann::json& json);
// The keys TrainConfigFromJson reads.
const std::vector<std::string>& TrainConfigKeys();

// The paper's ablation switches as a sweep file writes them.
struct Ablations {
  bool hl_gauss = true;        // false: plain MSE Q head (model.q_head scalar)
  bool shuffle_agents = true;  // false: no agent shuffling and no pad masking
  // false: the paper's one-task-per-update ablation (task_sampling one_task).
  bool balanced_batching = true;
  // "" = from balanced_batching; else balanced | one_task | proportional,
  // which wins over balanced_batching.
  std::string task_sampling;
  // One-hot agent id of size N_max (every train and test task of the env)
  // added to each observation (og-marl). Off, as the paper: its parameter
  // count (116,582 at embed 64 on RWARE) fits no ids.
  bool agent_id = false;
  // z-score every observation feature with the training datasets' mean and
  // std (stored in the checkpoint, applied at evaluation).
  bool obs_standardisation = false;
  // The decoder-token rule before 2026-12-20 (measures that fix only).
  bool zero_token_after_pad = false;
};

struct TrainJobConfig {
  std::string env;  // family: lbf | rware | connector | smax
  std::vector<std::string>
      train_tasks;  // full names; empty = all train tasks of env
  std::vector<std::string> dataset_dirs;  // passed to the dataset sampler
  algos::AlgoConfig algorithm;
  // Architecture. obs_width, num_actions and the HL-Gauss support are filled
  // in from the family layout and Task::value_min/value_max by RunTraining.
  model::ModelConfig model;
  TrainConfig train;
  std::string out_dir;  // checkpoints land here
  // Set from ablations.agent_id.
  bool with_agent_id = false;
  // Dataset selection, passed to the sampler (`dataset.quality`,
  // `dataset.max_rollouts`):
  std::string quality = "all";  // all | low (first 2/3 of rollouts) | high
  int max_rollouts = 0;         // 0 = every rollout (dataset-size sweeps)
  // How batches mix the tasks (from ablations.task_sampling /
  // balanced_batching): "balanced" (the paper: floor(B/M) sequences of every
  // task per update), "one_task" (the paper's ablation) or "proportional".
  std::string task_sampling = "balanced";
  bool mask_padding = true;      // false: the masking ablation
  bool standardise_obs = false;  // from ablations.obs_standardisation
  // Reference returns for normalised scores (per task name); optional.
  std::map<std::string, double> reference_returns;
};

// Parses an `ablations` section and sets the fields the switches stand for
// (the one place that defines them): hl_gauss false -> model.q_head scalar;
// shuffle_agents false -> algorithm.permutation none and mask_padding false
// (the paper ablates the two together); task_sampling (when given, else
// balanced_batching) -> task_sampling; agent_id -> with_agent_id;
// obs_standardisation -> standardise_obs; zero_token_after_pad ->
// model.zero_token_after_pad. A switch that contradicts an explicit
// model.q_head or train.permutation is an error.
absl::Status ApplyAblations(const nlohmann::json& ablations,
                            TrainJobConfig& config);

// Parses the job vocabulary above. Unknown keys, wrong types and bad values
// are jobspec::KeyError naming the key path. `out_dir` is required unless
// `for_submit` (a sweep cell at submit has none yet; the worker sets it).
absl::StatusOr<TrainJobConfig> TrainJobConfigFromJson(
    const nlohmann::json& json, bool for_submit = false);
// Reads YAML or JSON; errors are prefixed with `path`.
absl::StatusOr<TrainJobConfig> LoadTrainJobConfig(const std::string& path);
nlohmann::json TrainJobConfigToJson(const TrainJobConfig& config);

}  // namespace mtmarl::train

#endif  // MTMARL_JOBSPEC_TRAIN_CONFIG_H_

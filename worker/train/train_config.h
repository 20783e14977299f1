// File: worker/train/train_config.h
//
// TrainConfig (optimiser, schedule, evaluation cadence, checkpoints; paper
// defaults, docs/sweep-file.md, 'Keys') and TrainJobConfig, the whole
// description of one training job as `mttrain --config FILE` reads it (YAML or
// JSON) and the worker builds it: env family, training tasks, dataset dirs,
// algorithm, model, train params, output dir. Plain data, no LibTorch.
#ifndef MTMARL_WORKER_TRAIN_TRAIN_CONFIG_H_
#define MTMARL_WORKER_TRAIN_TRAIN_CONFIG_H_

#include <cstdint>
#include <map>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "nlohmann/json.hpp"
#include "worker/algos/algo_config.h"
#include "worker/model/model_config.h"

namespace mtmarl::train {

struct TrainConfig {
  int64_t num_updates = 60000;  // paper: 60,000 updates
  double learning_rate = 1e-3;  // paper (og-marl default 3e-4), constant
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
};

nlohmann::json TrainConfigToJson(const TrainConfig& config);
absl::StatusOr<TrainConfig> TrainConfigFromJson(const nlohmann::json& json);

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
  // One-hot agent id of size N_max (every train and test task of the env)
  // added to each observation (og-marl). Off by default, as the paper: its
  // parameter count (116,582 at embed 64 on RWARE) fits no ids, and id
  // columns of agents that never occur in training keep their random
  // initial weights, an untrained input shift for most test agents.
  bool with_agent_id = false;
  // Dataset selection and the paper's ablations, passed to the sampler:
  std::string quality = "all";  // all | low (first 2/3 of rollouts) | high
  int max_rollouts = 0;         // 0 = every rollout (dataset-size sweeps)
  // How batches mix the tasks: "balanced" (the paper: floor(B/M) sequences
  // of every task per update), "one_task" (the paper's ablation: one task per
  // update fills the batch) or "proportional" (dataset-size mix). The legacy
  // key `balance_tasks: false` means the paper's ablation, "one_task".
  std::string task_sampling = "balanced";
  bool mask_padding = true;  // false: the masking ablation
  // z-score every observation feature with the mean / std of the training
  // datasets (stored in the checkpoint, applied at evaluation). Off: the
  // paper's "standardised per environment" read as one common layout per
  // env only (worker/data/obs_standardise.h).
  bool standardise_obs = false;
  // Reference returns for normalised scores (per task name); optional.
  std::map<std::string, double> reference_returns;
};

// Reads YAML or JSON (YAML is parsed; JSON is a subset). Unknown keys, wrong
// types and bad values are INVALID_ARGUMENT naming the key.
absl::StatusOr<TrainJobConfig> TrainJobConfigFromJson(
    const nlohmann::json& json);
absl::StatusOr<TrainJobConfig> LoadTrainJobConfig(const std::string& path);
nlohmann::json TrainJobConfigToJson(const TrainJobConfig& config);

// YAML text -> JSON (scalars typed: bool, int, float, else string).
absl::StatusOr<nlohmann::json> YamlToJson(const std::string& text);

}  // namespace mtmarl::train

#endif  // MTMARL_WORKER_TRAIN_TRAIN_CONFIG_H_

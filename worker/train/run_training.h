// File: worker/train/run_training.h
//
// RunTraining: one complete training job as mttrain and the worker run it —
// resolve the tasks, build the family layout (every task of the env, so any
// task of the env can be evaluated later), open the dataset sampler, train
// with periodic evaluation on the training tasks (best checkpoint), resume
// from out_dir/checkpoint.pt when present. Thread-compatible: one job per
// call; the StopToken may be set from another thread.
#ifndef MTMARL_WORKER_TRAIN_RUN_TRAINING_H_
#define MTMARL_WORKER_TRAIN_RUN_TRAINING_H_

#include <functional>
#include <memory>
#include <vector>

#include "absl/status/statusor.h"
#include "envs/core/family_layout.h"
#include "envs/core/task.h"
#include "jobspec/train_config.h"
#include "worker/train/trainer.h"

namespace mtmarl::train {

// Makes the job's batch source. The default (null) opens data::Sampler on
// config.dataset_dirs with the job's batch size, window, seed, agent-id and
// permutation settings (the sampler then permutes, not the trainer).
using BatchSourceFactory =
    std::function<absl::StatusOr<std::unique_ptr<BatchSource>>(
        const TrainJobConfig& config, const envs::FamilyLayout& layout)>;

struct RunOptions {
  bool resume = true;                 // continue from out_dir/checkpoint.pt
  BatchSourceFactory source_factory;  // null = dataset sampler
  // Set when the factory's source permutes agents itself.
  bool source_permutes = false;
};

absl::StatusOr<TrainResult> RunTraining(
    const TrainJobConfig& config, const MetricsCallback& on_metrics,
    const StopToken& stop, const RunOptions& options = RunOptions());

// The job's training tasks (config.train_tasks, or every train task of the
// env) and the family layout over every task of the env.
absl::StatusOr<std::vector<const envs::Task*>> ResolveTrainTasks(
    const TrainJobConfig& config);
absl::StatusOr<envs::FamilyLayout> FamilyLayoutFor(const std::string& env,
                                                   bool with_agent_id);
// The layout a model of `train_tasks` uses: envs::LayoutTasksFor of the
// first (the family's paper tasks, or their observation variant, e.g. LBF's
// grid observation). INVALID_ARGUMENT when the tasks mix variants: one model
// sees one kind of observation.
absl::StatusOr<envs::FamilyLayout> FamilyLayoutFor(
    const std::vector<const envs::Task*>& train_tasks, bool with_agent_id);

// The complete network config RunTraining trains for `config`: config.model
// with obs_width and num_actions from the env's family layout (agent ids as
// config.with_agent_id says) and the HL-Gauss support of the env.
absl::StatusOr<model::ModelConfig> TrainedModelConfig(
    const TrainJobConfig& config);

}  // namespace mtmarl::train

#endif  // MTMARL_WORKER_TRAIN_RUN_TRAINING_H_

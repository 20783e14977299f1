// File: worker/train/trainer.h
//
// Trainer: the offline training loop for one Sable model and one algorithm
// (docs/models.md, 'Losses'; docs/sweep-file.md, 'Keys'): batch -> agent
// permutation -> (packed execution: the batch split by task at each task's
// own agent count, train.execution) -> loss -> global grad-norm clip -> Adam ->
// Polyak target update, with periodic evaluation (best-checkpoint selection),
// atomic checkpoints and bit-identical resume on CPU. Owns the online and
// target networks and the optimiser state; borrows the BatchSource. Not
// thread-safe (one training loop per Trainer).
//
// Checkpoints are worker/checkpoint/checkpoint.h's format; the trainer fills
// and restores them.
#ifndef MTMARL_WORKER_TRAIN_TRAINER_H_
#define MTMARL_WORKER_TRAIN_TRAINER_H_

#include <atomic>
#include <functional>
#include <memory>
#include <string>
#include <utility>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "jobspec/algo_config.h"
#include "jobspec/model_config.h"
#include "jobspec/train_config.h"
#include "nlohmann/json.hpp"
#include "worker/checkpoint/checkpoint.h"
#include "worker/data/batch.h"

namespace mtmarl::model {
class SableNetImpl;
}

namespace mtmarl::train {

// Where training batches come from: the dataset sampler in production, a
// synthetic generator in tests. SaveState/RestoreState make resume exact.
class BatchSource {
 public:
  virtual ~BatchSource() = default;
  virtual absl::Status Next(data::Batch* batch) = 0;
  virtual std::string SaveState() const { return ""; }
  virtual absl::Status RestoreState(const std::string& state) {
    return absl::OkStatus();
  }
};

// Cooperative cancellation shared between a caller and a running job.
class StopToken {
 public:
  StopToken() : flag_(std::make_shared<std::atomic<bool>>(false)) {}
  void RequestStop() { flag_->store(true); }
  bool stop_requested() const { return flag_->load(); }

 private:
  std::shared_ptr<std::atomic<bool>> flag_;
};

using Metrics = std::vector<std::pair<std::string, double>>;
// Called every log_every updates (losses, Q stats, grad norm, updates/s) and
// after every evaluation (eval/... keys). Runs on the training thread.
using MetricsCallback =
    std::function<void(int64_t step, const Metrics& metrics)>;
// Periodic evaluation: returns the selection score (higher is better, e.g.
// mean normalised return over the training tasks) and may append metrics.
using EvalFunction = std::function<absl::StatusOr<double>(
    model::SableNetImpl& model, int64_t step, Metrics* metrics)>;

struct TrainerOptions {
  model::ModelConfig model;  // complete (obs_width, num_actions set)
  algos::AlgoConfig algorithm;
  TrainConfig train;
  std::string out_dir;  // checkpoint::kLatestCheckpoint and kBestCheckpoint
  nlohmann::json meta;  // stored verbatim in checkpoints (layout, tasks)
  // Apply algorithm.permutation in the trainer. false when the BatchSource
  // already permutes (the dataset sampler does, docs/models.md, 'Losses').
  bool permute_in_trainer = true;
};

struct TrainResult {
  int64_t steps = 0;       // updates done in total (including resumed ones)
  bool stopped = false;    // ended by the StopToken
  int64_t best_step = -1;  // step of the best evaluation, -1 if none
  double best_score = 0.0;
  std::string last_checkpoint;  // path
  std::string best_checkpoint;  // path ("" if no evaluation ran)
  Metrics last_metrics;
  double seconds = 0.0;
};

class Trainer {
 public:
  // Builds and initialises the networks on the configured device; the target
  // starts as an exact copy. INVALID_ARGUMENT for bad configs (unknown
  // algorithm, missing heads); UNAVAILABLE if cuda is requested but absent.
  static absl::StatusOr<std::unique_ptr<Trainer>> Create(
      const TrainerOptions& options, BatchSource* source);
  ~Trainer();
  Trainer(const Trainer&) = delete;
  Trainer& operator=(const Trainer&) = delete;

  // One update. FAILED_PRECONDITION if the loss or gradient is not finite
  // (nothing is applied; checkpoints on disk stay the last good ones).
  absl::Status Step(Metrics* metrics = nullptr);

  // Runs until train.updates updates in total (or stop), evaluating every
  // eval_every updates with `eval` (may be null), checkpointing every
  // checkpoint_every updates and at the end.
  absl::StatusOr<TrainResult> Run(const StopToken& stop,
                                  const MetricsCallback& on_metrics,
                                  const EvalFunction& eval);

  absl::Status SaveCheckpoint(const std::string& path);
  // Restores everything SaveCheckpoint wrote (resume). INVALID_ARGUMENT when
  // the file is from another architecture (names the tensor and shapes).
  absl::Status LoadCheckpoint(const std::string& path);

  int64_t step() const;
  model::SableNetImpl& model();
  model::SableNetImpl* target();
  std::string device_name() const;

 private:
  Trainer();
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

// For worker/process/torch_runners.cc, which still names these through
// train::; drop them once it names checkpoint:: (new code should).
using checkpoint::CheckpointInfo;
using checkpoint::kBestCheckpoint;
using checkpoint::kLatestCheckpoint;
using checkpoint::ReadCheckpointInfo;

}  // namespace mtmarl::train

#endif  // MTMARL_WORKER_TRAIN_TRAINER_H_

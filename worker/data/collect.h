// File: worker/data/collect.h
//
// Offline dataset collection (docs/datasets.md): emulates the checkpoints of
// an improving online learner with the task's scripted expert mixed with
// random legal actions (envs MakeQualityPolicy). One rollout = one
// "evaluation" of `episodes_per_rollout` episodes (or, with
// `steps_per_rollout`, as many episodes as reach that many steps); rollout j
// of R uses quality
//
//   q_j = (j / (R - 1)) ^ quality_exponent      (q = 1 when R = 1),
//
// i.e. linear from 0 (random) to 1 (expert) by default. Every step of every
// episode is recorded (observations, actions, legal masks, per-agent and team
// rewards, terminated, truncated, rollout index) into a Zarr dataset
// (worker/data/dataset.h) that is written as the rollouts finish, never held
// in memory as a whole (one rollout's episodes are buffered at a time).
//
// Determinism: episode e of rollout j runs env seed (DeriveSeed(seed, j), e)
// and policy Rng (DeriveSeed(seed, j) ^ kPolicySalt, e), so the dataset is
// bit-identical for a seed whatever the thread count, and a resumed
// collection equals an uninterrupted one.
//
// Atomicity / resume: data are staged in `<out>.partial/`; after each rollout
// its rows are flushed and a resume state is committed. Rerunning the same
// collection continues from the last committed rollout. On success the
// staging directory is renamed to `<out>`; `<out>` never exists half-written.
//
// Thread-safety: CollectDataset may be called concurrently for different
// output directories; it runs `threads` worker threads internally.
#ifndef MTMARL_WORKER_DATA_COLLECT_H_
#define MTMARL_WORKER_DATA_COLLECT_H_

#include <cstdint>
#include <functional>
#include <string>

#include "absl/status/statusor.h"
#include "envs/core/task.h"
#include "worker/data/dataset.h"
#include "worker/data/zarr.h"

namespace mtmarl::data {

// Resolves a task name ("lbf/8x8-2p-2f"); the default is envs::FindTask.
using TaskResolver =
    std::function<absl::StatusOr<const envs::Task*>(const std::string&)>;
TaskResolver RegistryTaskResolver();

struct CollectConfig {
  std::string task;                // registered task name, required
  std::string out_dir;             // dataset directory to create, required
  uint64_t seed = 0;               // the collection's master seed
  int rollouts = 122;              // R (paper, RWARE: 122 / 244 / 610)
  int episodes_per_rollout = 128;  // one evaluation (paper: 128 episodes)
  // Timestep budget per rollout; 0 = off (each rollout is exactly
  // episodes_per_rollout episodes). When > 0, a rollout plays waves of
  // episodes_per_rollout episodes (episode e of the rollout always has the
  // same seeds) and keeps the shortest prefix of its episodes whose steps
  // reach the budget: the paper sizes its Connector / SMAX / LBF datasets in
  // transitions (Connector: 50 checkpoints x 160 x 1,280 = 10.24 M steps).
  // The data do not depend on the thread count.
  int64_t steps_per_rollout = 0;
  double quality_exponent = 1.0;  // q_j = (j/(R-1))^exponent; 1 = linear
  int reference_episodes = 320;   // expert episodes for the reference return
  int threads = 1;                // worker threads (episodes in parallel)
  Compressor compressor = Compressor::kZstd;
  int compression_level = 3;
  int64_t chunk_target_bytes = 1 << 19;  // raw bytes per chunk (~512 KiB)
  bool resume = true;  // continue a matching `<out>.partial`; false = restart
  bool show_progress = true;  // progress bar on stderr (common/progress.h)
  TaskResolver resolve_task;  // empty = RegistryTaskResolver()
};

struct CollectProgress {
  int rollouts_done = 0;
  int rollouts_total = 0;
  int64_t episodes_done = 0;    // dataset episodes only (not reference ones)
  int64_t episodes_total = 0;   // R * E; with a step budget, not known ahead
  int64_t timesteps_total = 0;  // R * steps_per_rollout; 0 without a budget
  int64_t timesteps = 0;
};
// Called after every committed rollout (from the calling thread). Return
// false to stop: CollectDataset then returns CANCELLED and keeps
// `<out>.partial` for a later resume.
using ProgressCallback = std::function<bool(const CollectProgress&)>;

struct CollectSummary {
  std::string out_dir;
  DatasetManifest manifest;
  int resumed_from_rollout = 0;  // 0 unless a partial collection was resumed
  double seconds = 0.0;          // wall time of this call
  double episodes_per_second = 0.0;  // dataset episodes collected by this call
};

// The quality of rollout j of R under the schedule above.
double RolloutQuality(int rollout, int num_rollouts, double exponent);

// The reference return's env seed: fixed, so every dataset of a task (any
// collection seed) and the evaluator share one normaliser.
inline constexpr uint64_t kReferenceSeed = 0x5245464552454e43ULL;  // "REFERENC"

// Mean / std of the expert's team return (sum over steps of
// StepResult::team_reward) over `episodes` episodes with env seeds
// (seed, 0..episodes-1) and policy Rng (seed ^ kPolicySalt, e).
absl::StatusOr<ReferenceReturn> ComputeReferenceReturn(const envs::Task& task,
                                                       uint64_t seed,
                                                       int episodes,
                                                       int threads);

// Collects the dataset described by `config`. Errors (nothing is written):
// INVALID_ARGUMENT for bad sizes, NOT_FOUND for an unknown task,
// ALREADY_EXISTS if `out_dir` exists, FAILED_PRECONDITION if a
// `<out>.partial` from a different configuration is in the way.
absl::StatusOr<CollectSummary> CollectDataset(const CollectConfig& config,
                                              ProgressCallback progress = {});

}  // namespace mtmarl::data

#endif  // MTMARL_WORKER_DATA_COLLECT_H_

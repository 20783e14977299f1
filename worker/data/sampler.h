// File: worker/data/sampler.h
//
// The multi-task sampler: the trainer's input. Draws fixed-length windows of
// T consecutive steps from the datasets of several tasks of ONE env family
// and writes them, padded to one layout (envs/core/family_layout.h), into a
// worker/data/batch.h Batch. Implements (docs/datasets.md, '6. The sampler
// (trainer input)'):
//
//  * how a batch mixes the tasks (TaskSampling):
//    - kBalanced (the paper's method): with M tasks each batch takes
//      q = floor(B/M) windows from every task; the remainder r = B - qM goes
//      to tasks (c + k) mod M, k < r, then c <- (c + r) mod M. Sequences are
//      laid out grouped by task, in task order.
//    - kOneTask (the paper's ablation): each update draws one task uniformly
//      and fills the whole batch from it.
//    - kProportional: each window is drawn uniformly over all windows of all
//      tasks (dataset-size proportional mix; neither the paper's method nor
//      its ablation, kept for comparison).
//  * windows: start uniform with replacement in [a, b - T] of each selected
//    segment of rows (a segment = consecutive selected rollouts), so windows
//    may cross episode boundaries (the dones mark them) but never leave the
//    selected rollouts or wrap the dataset end.
//  * padding (docs/envs.md, 'Padding: `FamilyLayout` and `VecEnv`'): agents to
//  N_max (zero obs row incl. the id block, legal
//    only action 0, action 0, reward 0, agent_mask 0), observation entity
//    blocks to the family's maximum counts with each block's "absent" value,
//    actions to A_max (padded actions illegal). With `with_agent_id` (off by
//    default, as the paper) a one-hot agent id of size N_max is added and
//    stays with its agent when shuffled.
//  * agent permutation (docs/models.md, 'Losses'): one random permutation of
//  the N_max slots per
//    batch, shared by every sequence and time step; `pads_last` instead
//    permutes only the real agents of each sequence (own permutation per
//    sequence) and keeps padded slots last. Slot k of the output holds
//    source agent perm[k].
//  * quality subsets (all / low / high, dataset.h) and a rollout-count limit
//    (`max_rollouts` evenly spaced rollouts, first and last included: the
//    same span of the learner's training with fewer evaluations, as the
//    paper's 122/244/610-rollout datasets).
//
// Reads: uncompressed datasets are mmapped chunk by chunk (the OS page cache
// holds them); zstd datasets go through an LRU cache of decoded chunks
// (`cache_bytes`). Every chunk's SHA-256 is checked when first loaded; a bad
// chunk makes Next() return DATA_LOSS naming the file.
//
// Determinism: batches depend only on (seed, config, datasets). Windows are
// drawn from Rng(seed, 0) and permutations from Rng(seed, 1), so turning
// shuffling on or off leaves the windows unchanged.
//
// Threading: with prefetch > 0 a background thread prepares up to `prefetch`
// batches ahead; Next() swaps a ready batch into the caller's Batch (no copy;
// the caller's old buffers are recycled). Next() is for one consumer thread.
#ifndef MTMARL_WORKER_DATA_SAMPLER_H_
#define MTMARL_WORKER_DATA_SAMPLER_H_

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "common/rng.h"
#include "envs/core/family_layout.h"
#include "envs/core/task.h"
#include "worker/data/batch.h"
#include "worker/data/collect.h"
#include "worker/data/dataset.h"
#include "worker/data/obs_standardise.h"

namespace mtmarl::data {

enum class TaskSampling { kBalanced, kOneTask, kProportional };
// "balanced" | "one_task" | "proportional".
const char* TaskSamplingName(TaskSampling sampling);
absl::StatusOr<TaskSampling> ParseTaskSampling(const std::string& name);

struct SamplerConfig {
  int batch_size = 480;  // B (paper)
  int seq_len = 20;      // T (paper: sample_sequence_length)
  uint64_t seed = 0;

  // Ablation switches (all on = the paper's multi-task method).
  TaskSampling task_sampling = TaskSampling::kBalanced;
  bool mask_padding = true;    // false: agent_mask = 1 on padded slots too
  bool shuffle_agents = true;  // random agent order per update
  bool pads_last = false;      // permute real agents only; pads stay last
  bool with_agent_id = false;  // one-hot id of size N_max (og-marl; not paper)

  QualityFilter quality = QualityFilter::kAll;
  int max_rollouts = 0;  // 0 = every rollout; else L evenly spaced rollouts

  // Which tasks define the padded layout (N_max, A_max, block counts):
  // kFamily = every registered task of the env (train and test, so
  // evaluation on any task of the env uses the same widths; for datasets of
  // an observation variant, the env's tasks of that variant:
  // envs::LayoutTasksFor); kDatasets = the
  // datasets' tasks plus `extra_layout_tasks`.
  enum class LayoutScope { kFamily, kDatasets };
  LayoutScope layout_scope = LayoutScope::kFamily;
  std::vector<std::string> extra_layout_tasks;

  // z-scores applied to real agents' rows (pads stay zero); empty = off.
  // Its width must be the layout's obs width. See ComputeObsStandardisation.
  ObsStandardisation obs_standardisation;

  int prefetch = 2;                        // batches ahead; 0 = fill in Next()
  int64_t cache_bytes = int64_t{4} << 30;  // decoded-chunk cache (zstd data)

  TaskResolver resolve_task;  // empty = the registry (envs::FindTask)
};

class Sampler {
 public:
  // Opens and validates every dataset. Errors name the offending directory:
  // NOT_FOUND (missing dir / unknown task), INVALID_ARGUMENT (not a dataset,
  // datasets of different envs, the same task twice, batch_size < number of
  // tasks with balancing, no window of seq_len steps in the selection, bad
  // sizes), FAILED_PRECONDITION (dataset does not match the registered
  // task's spec), DATA_LOSS (arrays disagree with the manifest).
  static absl::StatusOr<std::unique_ptr<Sampler>> Create(
      const SamplerConfig& config, std::vector<std::string> dataset_dirs);
  ~Sampler();
  Sampler(const Sampler&) = delete;
  Sampler& operator=(const Sampler&) = delete;

  // The next batch; `out` is resized to [B, T, N_max, ...] and its previous
  // buffers are reused. With prefetch the vectors are swapped in, so their
  // data() pointers change between calls: wrap them (torch::from_blob) after
  // every Next. Errors (e.g. DATA_LOSS) are sticky.
  absl::Status Next(Batch* out);

  // Fills slot `slot` of `out` (already Resize()d to this sampler's shape)
  // with the window of task `task` starting at dataset row `start`, in agent
  // order (no permutation). For tests and inspection tools.
  absl::Status ReadWindow(int task, int64_t start, Batch* out, int slot);

  // Per-feature mean / std of the padded observations of the real agents,
  // over up to `max_rows_per_task` evenly spaced rows of each task's selected
  // rollouts, tasks weighted equally; agent-id columns are left as they are.
  // Reads the data as stored (without config().obs_standardisation).
  absl::StatusOr<ObsStandardisation> ComputeObsStandardisation(
      int64_t max_rows_per_task = 50000);

  const SamplerConfig& config() const { return config_; }
  const envs::FamilyLayout& layout() const { return *layout_; }
  int num_tasks() const { return static_cast<int>(tasks_.size()); }
  // Tasks in the order of `dataset_dirs` (Batch::task_index indexes this).
  const envs::Task& task(int i) const;
  const DatasetManifest& manifest(int i) const;
  // Window starts available for task i, and the rows of its selected rollouts.
  int64_t num_windows(int i) const;
  int64_t selected_rows(int i) const;
  // Selected rollout indices of task i, ascending.
  const std::vector<int>& selected_rollouts(int i) const;

 private:
  struct TaskData;
  struct Prefetcher;
  Sampler();
  absl::Status Fill(Batch* out);
  absl::StatusOr<const uint8_t*> Chunk(
      int task, Field field, int64_t chunk,
      std::shared_ptr<const std::vector<uint8_t>>* hold);
  absl::Status CopyRows(int task, Field field, int64_t start, int64_t n,
                        uint8_t* dst);

  SamplerConfig config_;
  std::unique_ptr<envs::FamilyLayout> layout_;
  std::vector<std::unique_ptr<TaskData>> tasks_;
  struct Cache;
  std::unique_ptr<Cache> cache_;
  // Producer state (only the filling thread touches these).
  Rng window_rng_;
  Rng perm_rng_;
  int remainder_counter_ = 0;
  std::vector<int> perm_;
  std::vector<float> obs_scratch_;
  std::vector<uint8_t> legal_scratch_;
  absl::Status sync_error_;  // sticky error when prefetch == 0
  std::unique_ptr<Prefetcher> prefetcher_;
};

}  // namespace mtmarl::data

#endif  // MTMARL_WORKER_DATA_SAMPLER_H_

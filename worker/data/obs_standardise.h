// File: worker/data/obs_standardise.h
//
// Optional observation standardisation (z-scores per feature of an env's
// padded observation layout). The paper says observations are "standardised
// per environment"; this project always aligns them in one layout per env
// (envs/core/family_layout.h). This switch (TrainJobConfig::standardise_obs,
// off by default) also scales features: mean and standard deviation of every
// feature over the real agents' rows of the env's training datasets, each
// training task weighted equally, stored in the checkpoint and applied at
// evaluation. Padded (absent) agents' rows are never touched, so they stay
// exactly zero (invisible to the network); agent-id columns keep their 0/1.
//
// Plain data; ObsStandardisation is immutable once built and safe to share
// across threads; ObsStatsAccumulator is not thread-safe.
#ifndef MTMARL_WORKER_DATA_OBS_STANDARDISE_H_
#define MTMARL_WORKER_DATA_OBS_STANDARDISE_H_

#include <cstdint>
#include <vector>

#include "absl/status/statusor.h"
#include "nlohmann/json.hpp"

namespace mtmarl::data {

struct ObsStandardisation {
  std::vector<float> mean;    // per feature of the padded layout; empty = off
  std::vector<float> stddev;  // > 0 (constant features get 1: centred only)

  bool enabled() const { return !mean.empty(); }
  int width() const { return static_cast<int>(mean.size()); }
  // row[f] = (row[f] - mean[f]) / stddev[f] for one real agent's row of
  // width().
  void ApplyRow(float* row) const;

  nlohmann::json ToJson() const;  // {"mean": [...], "std": [...]}
  // INVALID_ARGUMENT unless both arrays have `width` entries and std > 0.
  static absl::StatusOr<ObsStandardisation> FromJson(const nlohmann::json& j,
                                                     int width);
};

// Per-feature statistics over rows grouped by task. Finish() returns the
// mean and std of the equal-weight mixture of the tasks (each task's own
// mean and variance, so a task with more rows weighs no more), with columns
// [keep_begin, keep_end) left as they are (mean 0, std 1).
class ObsStatsAccumulator {
 public:
  explicit ObsStatsAccumulator(int width);
  void BeginTask();
  void AddRow(const float* row);
  // INVALID_ARGUMENT if no task has a row.
  absl::StatusOr<ObsStandardisation> Finish(int keep_begin = 0,
                                            int keep_end = 0) const;

 private:
  struct TaskSums {
    int64_t rows = 0;
    std::vector<double> sum, sum_sq;
  };
  int width_;
  std::vector<TaskSums> tasks_;
};

}  // namespace mtmarl::data

#endif  // MTMARL_WORKER_DATA_OBS_STANDARDISE_H_

// File: worker/data/stats.h
//
// Dataset statistics (`mtdata stats`): episodes, timesteps and the episode
// return distribution per checkpoint (rollout) and per quality subset
// (all / low / high, dataset.h). Computed by streaming the team_rewards,
// terminated, truncated and rollout arrays (verified chunk by chunk), so it
// also checks that the data agree with the manifest. Stateless functions;
// thread-safe.
#ifndef MTMARL_WORKER_DATA_STATS_H_
#define MTMARL_WORKER_DATA_STATS_H_

#include <cstdint>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "nlohmann/json.hpp"
#include "worker/data/dataset.h"

namespace mtmarl::data {

struct ReturnSummary {
  int64_t episodes = 0;
  int64_t timesteps = 0;
  double mean = 0, std = 0, min = 0, p25 = 0, median = 0, p75 = 0, max = 0;
  // mean / reference return (the expert's; NaN if the reference is 0).
  double normalised_mean = 0;
  int64_t terminated = 0;  // episodes ended by the env's end condition
  int64_t truncated = 0;   // episodes ended by the time limit
};

struct DatasetStats {
  std::string dir;
  std::string task;
  int rollouts = 0;
  double reference_return = 0;
  struct Checkpoint {
    int rollout = 0;
    double quality = 0;
    ReturnSummary returns;
  };
  std::vector<Checkpoint> checkpoints;
  ReturnSummary all, low, high;
};

// Streams the dataset at `dir`. DATA_LOSS if the arrays contradict the
// manifest (episode counts, rollout boundaries) or a chunk is corrupt.
absl::StatusOr<DatasetStats> ComputeStats(const std::string& dir);

// Summary of a set of episode returns / lengths (quantiles by linear
// interpolation, numpy's default).
ReturnSummary Summarise(std::vector<double> returns, int64_t timesteps,
                        double reference);

nlohmann::json StatsToJson(const DatasetStats& stats);
std::string StatsToTable(const DatasetStats& stats);

}  // namespace mtmarl::data

#endif  // MTMARL_WORKER_DATA_STATS_H_

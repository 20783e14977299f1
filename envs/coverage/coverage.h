// File: envs/coverage/coverage.h
//
// Proxy coverage (paper §"Proxy coverage", App. "Proxy Coverage: Computation
// Details") and a coverage planner that goes beyond the paper.
//
// Each task is a descriptor vector (envs Task::descriptor: LBF max level and
// agents; SMAX allies and enemies; RWARE shelves and agents; Connector agent
// density and grid size). Components are min-max normalised to [0, 1] over
// train ∪ test. For a test task, PCE = min over the training set of the L2
// distance; PC = 1 − PCE. The set's PC is the mean over test tasks; curves are
// reported normalised by their value at N = 1, as in the paper's figure.
//
// Pure functions; thread-safe.
#ifndef MTMARL_ENVS_COVERAGE_COVERAGE_H_
#define MTMARL_ENVS_COVERAGE_COVERAGE_H_

#include <string>
#include <vector>

#include "absl/status/statusor.h"

namespace mtmarl::coverage {

using Descriptor = std::vector<double>;

// Min-max normalises every component over all given descriptors (a component
// that is constant becomes 0). INVALID_ARGUMENT if lengths differ or empty.
absl::StatusOr<std::vector<Descriptor>> NormalizeDescriptors(
    const std::vector<Descriptor>& descriptors);

// Mean over `test` of 1 − min_i ||train_i − test_j||_2 (already normalised).
// INVALID_ARGUMENT if either set is empty.
absl::StatusOr<double> ProxyCoverage(const std::vector<Descriptor>& train,
                                     const std::vector<Descriptor>& test);

struct CoveragePoint {
  int num_train_tasks = 0;  // N
  double coverage = 0.0;    // PC of the first N tasks of the order
  double normalized = 0.0;  // coverage / coverage at N = 1
  int added_task = -1;      // index (into the candidate list) added at this N
};

// PC of prefixes of `order` (indices into `train_pool`): one point per N.
// Descriptors are normalised over train_pool ∪ test first.
absl::StatusOr<std::vector<CoveragePoint>> CoverageCurve(
    const std::vector<Descriptor>& train_pool,
    const std::vector<Descriptor>& test, const std::vector<int>& order);

struct PlanConfig {
  // Number of tasks to choose (0 = the whole pool).
  int budget = 0;
  // Pools up to this size are solved exactly for every k (exhaustive search
  // over subsets); larger pools use the greedy order.
  int exact_max_pool = 16;
};

struct CoveragePlan {
  // Greedy order: at each step the candidate that maximises PC.
  std::vector<int> greedy_order;
  std::vector<CoveragePoint> greedy_curve;
  // For each k = 1..budget, the best subset of size k and its PC (only when
  // the pool is small enough for exact search; empty otherwise).
  std::vector<std::vector<int>> optimal_subsets;
  std::vector<double> optimal_coverage;
};

// Proposes the order in which to add training tasks from `train_pool` to
// maximise PC of `test`. Ties break towards the lower index (deterministic).
absl::StatusOr<CoveragePlan> PlanCoverage(
    const std::vector<Descriptor>& train_pool,
    const std::vector<Descriptor>& test, const PlanConfig& config = {});

}  // namespace mtmarl::coverage

#endif  // MTMARL_ENVS_COVERAGE_COVERAGE_H_

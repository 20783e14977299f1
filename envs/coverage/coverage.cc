#include "envs/coverage/coverage.h"

#include <algorithm>
#include <cmath>
#include <limits>

#include "absl/status/status.h"
#include "absl/strings/str_cat.h"
#include "common/status_macros.h"

namespace mtmarl::coverage {
namespace {

double Distance(const Descriptor& a, const Descriptor& b) {
  double sum = 0.0;
  for (size_t k = 0; k < a.size(); ++k) sum += (a[k] - b[k]) * (a[k] - b[k]);
  return std::sqrt(sum);
}

// PC of a subset given by indices into `train` (normalised descriptors).
double CoverageOfSubset(const std::vector<Descriptor>& train,
                        const std::vector<Descriptor>& test,
                        const std::vector<int>& subset) {
  double total = 0.0;
  for (const Descriptor& t : test) {
    double best = std::numeric_limits<double>::infinity();
    for (int i : subset) best = std::min(best, Distance(train[i], t));
    total += 1.0 - best;
  }
  return total / static_cast<double>(test.size());
}

struct Normalized {
  std::vector<Descriptor> train, test;
};

absl::StatusOr<Normalized> NormalizeTogether(
    const std::vector<Descriptor>& train, const std::vector<Descriptor>& test) {
  if (train.empty())
    return absl::InvalidArgumentError("the training pool is empty");
  if (test.empty()) return absl::InvalidArgumentError("the test set is empty");
  std::vector<Descriptor> all = train;
  all.insert(all.end(), test.begin(), test.end());
  ASSIGN_OR_RETURN(std::vector<Descriptor> normalized,
                   NormalizeDescriptors(all));
  Normalized out;
  out.train.assign(normalized.begin(), normalized.begin() + train.size());
  out.test.assign(normalized.begin() + train.size(), normalized.end());
  return out;
}

std::vector<CoveragePoint> CurveOf(const Normalized& n,
                                   const std::vector<int>& order) {
  std::vector<CoveragePoint> curve;
  std::vector<int> prefix;
  for (int index : order) {
    prefix.push_back(index);
    CoveragePoint point;
    point.num_train_tasks = static_cast<int>(prefix.size());
    point.coverage = CoverageOfSubset(n.train, n.test, prefix);
    point.added_task = index;
    curve.push_back(point);
  }
  const double base = curve.empty() ? 0.0 : curve.front().coverage;
  for (auto& point : curve) {
    point.normalized = base != 0.0 ? point.coverage / base : 0.0;
  }
  return curve;
}

}  // namespace

absl::StatusOr<std::vector<Descriptor>> NormalizeDescriptors(
    const std::vector<Descriptor>& descriptors) {
  if (descriptors.empty())
    return absl::InvalidArgumentError("no descriptors to normalise");
  const size_t dims = descriptors.front().size();
  if (dims == 0)
    return absl::InvalidArgumentError("descriptors have no components");
  for (size_t i = 0; i < descriptors.size(); ++i) {
    if (descriptors[i].size() != dims) {
      return absl::InvalidArgumentError(
          absl::StrCat("descriptor ", i, " has ", descriptors[i].size(),
                       " components, expected ", dims));
    }
  }
  std::vector<Descriptor> out = descriptors;
  for (size_t k = 0; k < dims; ++k) {
    double lo = std::numeric_limits<double>::infinity();
    double hi = -lo;
    for (const auto& d : descriptors)
      lo = std::min(lo, d[k]), hi = std::max(hi, d[k]);
    for (auto& d : out) d[k] = hi > lo ? (d[k] - lo) / (hi - lo) : 0.0;
  }
  return out;
}

absl::StatusOr<double> ProxyCoverage(const std::vector<Descriptor>& train,
                                     const std::vector<Descriptor>& test) {
  if (train.empty())
    return absl::InvalidArgumentError("the training set is empty");
  if (test.empty()) return absl::InvalidArgumentError("the test set is empty");
  std::vector<int> all(train.size());
  for (size_t i = 0; i < train.size(); ++i) all[i] = static_cast<int>(i);
  return CoverageOfSubset(train, test, all);
}

absl::StatusOr<std::vector<CoveragePoint>> CoverageCurve(
    const std::vector<Descriptor>& train_pool,
    const std::vector<Descriptor>& test, const std::vector<int>& order) {
  ASSIGN_OR_RETURN(Normalized n, NormalizeTogether(train_pool, test));
  for (int index : order) {
    if (index < 0 || index >= static_cast<int>(train_pool.size())) {
      return absl::InvalidArgumentError(absl::StrCat(
          "task index ", index, " is outside the pool of ", train_pool.size()));
    }
  }
  return CurveOf(n, order);
}

absl::StatusOr<CoveragePlan> PlanCoverage(
    const std::vector<Descriptor>& train_pool,
    const std::vector<Descriptor>& test, const PlanConfig& config) {
  ASSIGN_OR_RETURN(Normalized n, NormalizeTogether(train_pool, test));
  const int pool = static_cast<int>(train_pool.size());
  if (config.budget < 0 || config.budget > pool) {
    return absl::InvalidArgumentError(
        absl::StrCat("budget ", config.budget, " must be in [0, ", pool, "]"));
  }
  const int budget = config.budget == 0 ? pool : config.budget;

  CoveragePlan plan;
  std::vector<bool> used(pool, false);
  for (int step = 0; step < budget; ++step) {
    int best = -1;
    double best_pc = -std::numeric_limits<double>::infinity();
    for (int c = 0; c < pool; ++c) {
      if (used[c]) continue;
      std::vector<int> trial = plan.greedy_order;
      trial.push_back(c);
      const double pc = CoverageOfSubset(n.train, n.test, trial);
      if (pc > best_pc + 1e-12) best = c, best_pc = pc;
    }
    used[best] = true;
    plan.greedy_order.push_back(best);
  }
  plan.greedy_curve = CurveOf(n, plan.greedy_order);

  if (pool <= config.exact_max_pool) {
    plan.optimal_subsets.resize(budget);
    plan.optimal_coverage.assign(budget,
                                 -std::numeric_limits<double>::infinity());
    for (uint32_t mask = 1; mask < (1u << pool); ++mask) {
      const int k = __builtin_popcount(mask);
      if (k > budget) continue;
      std::vector<int> subset;
      for (int c = 0; c < pool; ++c) {
        if (mask & (1u << c)) subset.push_back(c);
      }
      const double pc = CoverageOfSubset(n.train, n.test, subset);
      if (pc > plan.optimal_coverage[k - 1] + 1e-12) {
        plan.optimal_coverage[k - 1] = pc;
        plan.optimal_subsets[k - 1] = subset;
      }
    }
  }
  return plan;
}

}  // namespace mtmarl::coverage

#include "envs/coverage/coverage.h"

#include <cmath>

#include "common/rng.h"
#include "common/status_matchers.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"

namespace mtmarl::coverage {
namespace {

using ::mtmarl::testing::StatusIs;
using ::testing::ElementsAre;

TEST(CoverageTest, NormalizesOverTheUnionAndHandlesConstantComponents) {
  ASSERT_OK_AND_ASSIGN(auto n, NormalizeDescriptors({{2, 7}, {4, 7}, {3, 7}}));
  EXPECT_THAT(n[0], ElementsAre(0.0, 0.0));
  EXPECT_THAT(n[1], ElementsAre(1.0, 0.0));
  EXPECT_THAT(n[2], ElementsAre(0.5, 0.0));
  EXPECT_THAT(NormalizeDescriptors({{1, 2}, {1}}),
              StatusIs(absl::StatusCode::kInvalidArgument));
}

TEST(CoverageTest, HandExampleInTwoDimensions) {
  // Already normalised: train at (0,0) and (1,0); test at (0,1) and (1,1).
  // Nearest distances are 1 and 1 -> PC = 0. Adding (0.5, 1) to train gives
  // distances 0.5 and 0.5 -> PC = 0.5.
  ASSERT_OK_AND_ASSIGN(double pc,
                       ProxyCoverage({{0, 0}, {1, 0}}, {{0, 1}, {1, 1}}));
  EXPECT_DOUBLE_EQ(pc, 0.0);
  ASSERT_OK_AND_ASSIGN(
      pc, ProxyCoverage({{0, 0}, {1, 0}, {0.5, 1}}, {{0, 1}, {1, 1}}));
  EXPECT_DOUBLE_EQ(pc, 0.5);
  EXPECT_THAT(ProxyCoverage({}, {{0}}),
              StatusIs(absl::StatusCode::kInvalidArgument));
}

TEST(CoverageTest, CurveIsMonotoneAndNormalisedByFirstPoint) {
  // LBF-like descriptors (max level, agents) before normalisation.
  const std::vector<Descriptor> pool = {{2, 2}, {2, 3}, {2, 4}, {2, 5}};
  const std::vector<Descriptor> test = {{2, 4}, {2, 8}};
  ASSERT_OK_AND_ASSIGN(auto curve, CoverageCurve(pool, test, {0, 1, 2, 3}));
  ASSERT_EQ(curve.size(), 4u);
  // Normalised over agents in [2, 8]: pool = 0, 1/6, 2/6, 3/6; test = 2/6, 1.
  EXPECT_NEAR(curve[0].coverage, 1.0 - (2.0 / 6 + 1.0) / 2, 1e-12);
  EXPECT_NEAR(curve[3].coverage, 1.0 - (0.0 + 0.5) / 2, 1e-12);
  EXPECT_DOUBLE_EQ(curve[0].normalized, 1.0);
  for (size_t i = 1; i < curve.size(); ++i) {
    EXPECT_GE(curve[i].coverage, curve[i - 1].coverage);
  }
  EXPECT_THAT(CoverageCurve(pool, test, {0, 9}),
              StatusIs(absl::StatusCode::kInvalidArgument));
}

TEST(CoverageTest, ExactPlanBeatsGreedyWhereGreedyIsMyopic) {
  // Test tasks at both ends; candidates at the middle and both ends. Greedy
  // takes the middle first (best single task), the optimum for k = 2 is the
  // two ends.
  const std::vector<Descriptor> pool = {{0.5}, {0.0}, {1.0}};
  const std::vector<Descriptor> test = {{0.0}, {1.0}};
  ASSERT_OK_AND_ASSIGN(CoveragePlan plan,
                       PlanCoverage(pool, test, {.budget = 2}));
  ASSERT_EQ(plan.greedy_order.size(), 2u);
  EXPECT_EQ(plan.greedy_order[0], 0);
  EXPECT_NEAR(plan.greedy_curve[0].coverage, 0.5, 1e-12);
  EXPECT_NEAR(plan.greedy_curve[1].coverage, 0.75, 1e-12);
  ASSERT_EQ(plan.optimal_subsets.size(), 2u);
  EXPECT_THAT(plan.optimal_subsets[1], ElementsAre(1, 2));
  EXPECT_NEAR(plan.optimal_coverage[1], 1.0, 1e-12);
  EXPECT_THAT(PlanCoverage(pool, test, {.budget = 4}),
              StatusIs(absl::StatusCode::kInvalidArgument));
}

TEST(CoverageTest, ExactOptimumIsNeverBelowGreedyOnRandomPools) {
  Rng rng(11);
  for (int trial = 0; trial < 20; ++trial) {
    std::vector<Descriptor> pool(8), test(5);
    for (auto& d : pool) d = {rng.Uniform(), rng.Uniform()};
    for (auto& d : test) d = {rng.Uniform(), rng.Uniform()};
    ASSERT_OK_AND_ASSIGN(CoveragePlan plan, PlanCoverage(pool, test));
    ASSERT_EQ(plan.optimal_coverage.size(), 8u);
    for (int k = 0; k < 8; ++k) {
      EXPECT_GE(plan.optimal_coverage[k] + 1e-12,
                plan.greedy_curve[k].coverage);
    }
    // With the whole pool both are the same set.
    EXPECT_NEAR(plan.optimal_coverage[7], plan.greedy_curve[7].coverage, 1e-12);
  }
}

}  // namespace
}  // namespace mtmarl::coverage

// Tests for envs/registry/scenario_env.h: family dispatch, the upstream
// discounts and SMAX's enemy-side step.
#include "envs/registry/scenario_env.h"

#include <memory>
#include <vector>

#include "common/status_matchers.h"
#include "envs/registry/registry.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"

namespace mtmarl::envs {
namespace {

using ::mtmarl::testing::StatusIs;
using nlohmann::json;
using ::testing::ElementsAre;
using ::testing::HasSubstr;

TEST(ScenarioEnvTest, EveryTaskRoundTripsThroughItsFamilysReader) {
  for (const Task& t : AllTasks()) {
    std::unique_ptr<Env> env = t.make_env(5, 1);
    auto loaded = CreateEnvFromScenario(env->ToJson());
    ASSERT_TRUE(loaded.ok()) << t.name << ": " << loaded.status();
    EXPECT_EQ((*loaded)->ToJson(), env->ToJson()) << t.name;
    EXPECT_EQ((*loaded)->spec().obs_dim, t.spec.obs_dim) << t.name;
  }
}

TEST(ScenarioEnvTest, UnknownFamilyAndBadFieldsAreNamed) {
  EXPECT_THAT(
      CreateEnvFromScenario(json{{"family", "mpe"}}),
      StatusIs(absl::StatusCode::kInvalidArgument,
               HasSubstr("field 'family': unknown or unbuilt family "
                         "'mpe' (known: lbf, rware, connector, smax)")));
  EXPECT_THAT(CreateEnvFromScenario(json::array()),
              StatusIs(absl::StatusCode::kInvalidArgument));
  json rware = {{"family", "rware"},
                {"config", {{"shelf_columns", 4}}},
                {"state", json::object()}};
  EXPECT_THAT(CreateEnvFromScenario(rware),
              StatusIs(absl::StatusCode::kInvalidArgument,
                       HasSubstr("config.shelf_columns")));
}

json Smax2v1(double ally1_health) {
  return {{"family", "smax"},
          {"config", {{"num_allies", 2}, {"num_enemies", 1}}},
          {"state",
           {{"step", 3},
            {"units",
             {{{"pos", {10.0, 16.0}}, {"health", 45}},
              {{"pos", {10.5, 17.0}}, {"health", ally1_health}},
              {{"pos", {13.0, 16.5}}, {"health", 45}}}}}}};
}

TEST(ScenarioEnvTest, SmaxDiscountIsZeroForADeadAlly) {
  auto env = CreateEnvFromScenario(Smax2v1(0.0));
  ASSERT_TRUE(env.ok()) << env.status();
  std::vector<float> d(2, -1.f), rewards(2);
  WriteUpstreamDiscounts(**env, absl::MakeSpan(d));
  EXPECT_THAT(d, ElementsAre(1.f, 0.f));
  EXPECT_EQ(NumEnemies(**env), 1);
  EXPECT_EQ(NumEnemyActions(**env), 7);
  EXPECT_EQ(EnemyObservationDim(**env), 13 * 2 + 10);
}

TEST(ScenarioEnvTest, HeuristicEnemyStepEqualsEnvStep) {
  auto a = CreateEnvFromScenario(Smax2v1(20.0));
  auto b = CreateEnvFromScenario(Smax2v1(20.0));
  ASSERT_TRUE(a.ok() && b.ok());
  std::vector<float> ra(2), rb(2);
  StepResult sa, sb;
  for (int k = 0; k < 6; ++k) {
    std::vector<int32_t> enemy = {kHeuristicEnemyAction};
    StepWithEnemyActions(**a, {5, 1}, absl::MakeSpan(enemy), absl::MakeSpan(ra),
                         &sa);
    (*b)->Step({5, 1}, absl::MakeSpan(rb), &sb);
    EXPECT_NE(enemy[0], kHeuristicEnemyAction);
    EXPECT_EQ(ra, rb);
    ASSERT_EQ((*a)->ToJson(), (*b)->ToJson()) << "step " << k;
  }
  // Given actions leave the heuristic's state alone: stop (4) keeps the
  // enemy in place.
  auto c = CreateEnvFromScenario(Smax2v1(20.0));
  ASSERT_TRUE(c.ok());
  const json before = (*c)->ToJson();
  std::vector<int32_t> stop = {4};
  StepWithEnemyActions(**c, {4, 4}, absl::MakeSpan(stop), absl::MakeSpan(ra),
                       &sa);
  const json after = (*c)->ToJson();
  EXPECT_EQ(after["state"]["heuristic"], before["state"]["heuristic"]);
  EXPECT_EQ(after["state"]["units"][2]["pos"],
            before["state"]["units"][2]["pos"]);
}

}  // namespace
}  // namespace mtmarl::envs

// Tests for LBF: the upstream golden cases (docs/envs.md, 'LBF (`envs/lbf/`)')
// and rule tests on hand-placed states.
#include "envs/lbf/lbf.h"

#include <cmath>
#include <numeric>
#include <vector>

#include "common/status_matchers.h"
#include "envs/core/alloc_counter_for_test.h"
#include "envs/core/vec_env_test_util.h"
#include "envs/lbf/lbf_expert.h"
#include "envs/lbf/lbf_tasks.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"

namespace mtmarl::envs::lbf {
namespace {

using ::mtmarl::testing::IsOk;
using ::mtmarl::testing::StatusIs;
using nlohmann::json;
using ::testing::ElementsAre;
using ::testing::ElementsAreArray;
using ::testing::HasSubstr;

// The common setup of the upstream golden tests (Jumanji conftest.py) on a 6x6
// grid.
std::unique_ptr<LbfEnv> GoldenEnv(int fov = 2, int time_limit = 100) {
  json scenario = {{"family", "lbf"},
                   {"config",
                    {{"grid_size", 6},
                     {"fov", fov},
                     {"max_agent_level", 4},
                     {"time_limit", time_limit}}},
                   {"state",
                    {{"step_count", 0},
                     {"agents",
                      {{{"row", 0}, {"col", 0}, {"level", 1}},
                       {{"row", 1}, {"col", 1}, {"level", 2}},
                       {{"row", 2}, {"col", 2}, {"level", 4}}}},
                     {"foods",
                      {{{"row", 2}, {"col", 1}, {"level", 4}},
                       {{"row", 2}, {"col", 3}, {"level", 4}},
                       {{"row", 4}, {"col", 2}, {"level", 3}}}}}}};
  auto env = LbfEnv::CreateFromScenario(scenario);
  EXPECT_TRUE(env.ok()) << env.status();
  return std::move(env).value();
}

struct StepOut {
  std::vector<float> rewards;
  StepResult result;
};

StepOut DoStep(LbfEnv& env, std::vector<int32_t> actions) {
  StepOut out;
  out.rewards.assign(env.spec().num_agents, -99.f);
  env.Step(actions, absl::MakeSpan(out.rewards), &out.result);
  return out;
}

std::vector<std::pair<int, int>> Positions(const LbfEnv& env) {
  std::vector<std::pair<int, int>> pos;
  for (const LbfAgent& a : env.agents()) pos.emplace_back(a.row, a.col);
  return pos;
}

std::vector<float> Obs(const LbfEnv& env, int agent) {
  std::vector<float> all(env.spec().num_agents * env.spec().obs_dim);
  env.WriteObservations(absl::MakeSpan(all));
  return std::vector<float>(all.begin() + agent * env.spec().obs_dim,
                            all.begin() + (agent + 1) * env.spec().obs_dim);
}

std::vector<uint8_t> Mask(const LbfEnv& env, int agent) {
  std::vector<uint8_t> all(env.spec().num_agents * kLbfNumActions);
  env.WriteActionMasks(absl::MakeSpan(all));
  return std::vector<uint8_t>(all.begin() + agent * kLbfNumActions,
                              all.begin() + (agent + 1) * kLbfNumActions);
}

// ---------------------------------------------------------------- goldens

TEST(LbfGoldenTest, Lbf1Movement) {
  using P = std::pair<int, int>;
  {
    auto env = GoldenEnv();
    DoStep(*env, {kRight, kNoop, kNoop});
    EXPECT_EQ(Positions(*env)[0], P(0, 1));
  }
  {
    auto env = GoldenEnv();
    DoStep(*env, {kNoop, kLeft, kNoop});
    EXPECT_EQ(Positions(*env)[1], P(1, 0));
  }
  {
    auto env = GoldenEnv();
    DoStep(*env, {kUp, kNoop, kNoop});  // out of bounds
    EXPECT_EQ(Positions(*env)[0], P(0, 0));
  }
  {
    auto env = GoldenEnv();
    DoStep(*env, {kNoop, kDown, kNoop});  // F0 is in the way
    EXPECT_EQ(Positions(*env)[1], P(1, 1));
  }
  for (int32_t a : {kNoop, kLoad}) {
    auto env = GoldenEnv();
    DoStep(*env, {kNoop, kNoop, a});
    EXPECT_EQ(Positions(*env)[2], P(2, 2));
  }
}

TEST(LbfGoldenTest, Lbf2Eating) {
  auto env = GoldenEnv();
  StepOut s = DoStep(*env, {kLoad, kLoad, kLoad});
  // F0: adjacent loading levels [0, 2, 4] -> eaten; F1: [0, 0, 4] -> eaten;
  // F2: [0, 0, 0] -> not eaten.
  EXPECT_TRUE(env->foods()[0].eaten);
  EXPECT_TRUE(env->foods()[1].eaten);
  EXPECT_FALSE(env->foods()[2].eaten);
  // r_i = sum_f level_i * level_f / (S_f * L_tot), L_tot = 11.
  EXPECT_FLOAT_EQ(s.rewards[0], 0.f);
  EXPECT_FLOAT_EQ(s.rewards[1], 2.f * 4 / (6 * 11));
  EXPECT_FLOAT_EQ(s.rewards[2], 4.f * 4 / (6 * 11) + 4.f * 4 / (4 * 11));
  EXPECT_FLOAT_EQ(s.result.team_reward, 8.f / 11);
  EXPECT_FALSE(s.result.terminated);
  // Evaluating the already-eaten F0 again: nothing is eaten or rewarded.
  StepOut again = DoStep(*env, {kLoad, kLoad, kLoad});
  EXPECT_THAT(again.rewards, ElementsAre(0.f, 0.f, 0.f));
  EXPECT_FALSE(env->foods()[2].eaten);
  EXPECT_EQ(env->step_count(), 2);
}

TEST(LbfGoldenTest, Lbf3CollisionResolution) {
  // Proposed [[0,1],[0,1],[2,1]] from [[0,0],[1,1],[2,2]]; F0 is eaten here so
  // that (2,1) is free, as in the upstream fix_collisions test.
  auto env = GoldenEnv();
  std::vector<LbfFood> foods = env->foods();
  foods[0].eaten = true;
  ASSERT_OK(env->SetState(env->agents(), foods, 0));
  DoStep(*env, {kRight, kUp, kLeft});
  EXPECT_THAT(Positions(*env),
              ElementsAre(std::pair(0, 0), std::pair(1, 1), std::pair(2, 1)));
}

TEST(LbfGoldenTest, Lbf5Truncation) {
  LbfConfig c;
  c.time_limit = 5;
  ASSERT_OK_AND_ASSIGN(auto env, LbfEnv::Create(c, 3, 0));
  for (int t = 1; t <= 5; ++t) {
    StepOut s = DoStep(*env, {kNoop, kNoop});
    EXPECT_FALSE(s.result.terminated) << t;
    EXPECT_EQ(s.result.truncated, t == 5)
        << t;  // LAST with discount 1 at t = 5
  }
  EXPECT_EQ(env->step_count(), 5);
}

TEST(LbfGoldenTest, Lbf7FullObservation) {
  auto env = GoldenEnv(/*fov=*/6);
  EXPECT_THAT(Obs(*env, 0), ElementsAre(2, 1, 4, 2, 3, 4, 4, 2, 3, 0, 0, 1, 1,
                                        1, 2, 2, 2, 4));
  EXPECT_THAT(Obs(*env, 1), ElementsAre(2, 1, 4, 2, 3, 4, 4, 2, 3, 1, 1, 2, 0,
                                        0, 1, 2, 2, 4));
  EXPECT_THAT(Obs(*env, 2), ElementsAre(2, 1, 4, 2, 3, 4, 4, 2, 3, 2, 2, 4, 0,
                                        0, 1, 1, 1, 2));
}

// ----------------------------------------------------------- rule tests

// A hand-placed env: grid g, agents {row, col, level}, foods {row, col, level}.
std::unique_ptr<LbfEnv> Place(int g, std::vector<std::array<int, 3>> agents,
                              std::vector<std::array<int, 3>> foods,
                              double penalty = 0.0, int fov = 2,
                              int time_limit = 100) {
  json a = json::array(), f = json::array();
  for (auto& x : agents)
    a.push_back({{"row", x[0]}, {"col", x[1]}, {"level", x[2]}});
  for (auto& x : foods)
    f.push_back({{"row", x[0]}, {"col", x[1]}, {"level", x[2]}});
  json s = {{"family", "lbf"},
            {"config",
             {{"grid_size", g},
              {"penalty", penalty},
              {"fov", fov},
              {"time_limit", time_limit}}},
            {"state", {{"agents", a}, {"foods", f}}}};
  auto env = LbfEnv::CreateFromScenario(s);
  EXPECT_TRUE(env.ok()) << env.status();
  return std::move(env).value();
}

TEST(LbfRuleTest, MoversIntoTheSameCellBothStay) {
  auto env = Place(5, {{0, 0, 1}, {0, 2, 1}, {4, 4, 1}}, {{3, 3, 1}});
  DoStep(*env, {kRight, kLeft, kUp});
  EXPECT_THAT(Positions(*env),
              ElementsAre(std::pair(0, 0), std::pair(0, 2), std::pair(3, 4)));
}

TEST(LbfRuleTest, NoFollowingIntoAVacatedCellAndNoSwaps) {
  // A0 follows A1, which moves away: A0 is blocked by A1's start cell.
  auto env = Place(5, {{0, 0, 1}, {0, 1, 1}}, {{3, 3, 1}});
  DoStep(*env, {kRight, kRight});
  EXPECT_THAT(Positions(*env), ElementsAre(std::pair(0, 0), std::pair(0, 2)));
  // Swap attempt: both blocked.
  auto swap = Place(5, {{0, 0, 1}, {0, 1, 1}}, {{3, 3, 1}});
  DoStep(*swap, {kRight, kLeft});
  EXPECT_THAT(Positions(*swap), ElementsAre(std::pair(0, 0), std::pair(0, 1)));
}

TEST(LbfRuleTest, EatenFoodNoLongerBlocks) {
  auto env = Place(5, {{1, 2, 1}, {4, 4, 1}}, {{2, 2, 1}, {0, 4, 1}});
  StepOut s = DoStep(*env, {kLoad, kNoop});
  EXPECT_TRUE(env->foods()[0].eaten);
  EXPECT_FLOAT_EQ(s.rewards[0], 0.5f);  // level 1 of L_tot = 2
  DoStep(*env, {kDown, kNoop});
  EXPECT_EQ(Positions(*env)[0], std::pair(2, 2));
}

TEST(LbfRuleTest, LoadingNeedsEnoughLevelAndIsSimultaneous) {
  // Two level-1 agents next to a level-2 food.
  auto env = Place(5, {{1, 2, 1}, {2, 1, 1}}, {{2, 2, 2}});
  StepOut one = DoStep(*env, {kLoad, kNoop});  // alone: not enough
  EXPECT_FALSE(env->foods()[0].eaten);
  EXPECT_THAT(one.rewards, ElementsAre(0.f, 0.f));
  EXPECT_TRUE(env->agents()[0].loading);
  StepOut other = DoStep(*env, {kNoop, kLoad});  // loading flag was rewritten
  EXPECT_FALSE(env->agents()[0].loading);
  EXPECT_FALSE(env->foods()[0].eaten);
  StepOut both = DoStep(*env, {kLoad, kLoad});
  EXPECT_TRUE(env->foods()[0].eaten);
  EXPECT_THAT(both.rewards, ElementsAre(0.5f, 0.5f));
  EXPECT_FLOAT_EQ(both.result.team_reward, 1.f);
  EXPECT_TRUE(both.result.terminated);
  EXPECT_FALSE(both.result.truncated);
}

TEST(LbfRuleTest, DiagonalAgentsDoNotCountAndOneAgentFeedsTwoFoods) {
  // Diagonal (1,1) to food (2,2) does not count.
  auto diag = Place(5, {{1, 1, 2}, {4, 4, 1}}, {{2, 2, 1}});
  DoStep(*diag, {kLoad, kNoop});
  EXPECT_FALSE(diag->foods()[0].eaten);
  // (2,2) is 4-adjacent to foods (2,1) and (2,3): both eaten by one LOAD.
  auto two = Place(5, {{2, 2, 2}, {4, 4, 1}}, {{2, 1, 1}, {2, 3, 2}});
  StepOut s = DoStep(*two, {kLoad, kNoop});
  EXPECT_TRUE(two->foods()[0].eaten);
  EXPECT_TRUE(two->foods()[1].eaten);
  // r = 2*1/(2*3) + 2*2/(2*3) = 1.
  EXPECT_FLOAT_EQ(s.rewards[0], 1.f);
  EXPECT_FLOAT_EQ(s.rewards[1], 0.f);
}

TEST(LbfRuleTest, RewardSplitsByLevelAmongLoadingAgents) {
  auto env =
      Place(6, {{1, 2, 1}, {2, 1, 2}, {0, 5, 1}}, {{2, 2, 3}, {4, 4, 1}});
  StepOut s = DoStep(*env, {kLoad, kLoad, kLoad});
  // L_tot = 4; S = 3. r0 = 1*3/(3*4), r1 = 2*3/(3*4); A2 loads but is far.
  EXPECT_FLOAT_EQ(s.rewards[0], 0.25f);
  EXPECT_FLOAT_EQ(s.rewards[1], 0.5f);
  EXPECT_FLOAT_EQ(s.rewards[2], 0.f);
  EXPECT_FALSE(s.result.terminated);
}

TEST(LbfRuleTest, PenaltyOffByDefaultAndHitsEveryAgentWhenOn) {
  auto off = Place(5, {{1, 2, 1}, {4, 4, 1}}, {{2, 2, 2}});
  StepOut s0 = DoStep(*off, {kLoad, kNoop});
  EXPECT_THAT(s0.rewards, ElementsAre(0.f, 0.f));
  auto on = Place(5, {{1, 2, 1}, {4, 4, 1}}, {{2, 2, 2}}, /*penalty=*/0.1);
  StepOut s1 = DoStep(*on, {kLoad, kNoop});
  // -penalty / (S * L_tot) = -0.1 / (1 * 2), for the far agent too.
  EXPECT_FLOAT_EQ(s1.rewards[0], -0.05f);
  EXPECT_FLOAT_EQ(s1.rewards[1], -0.05f);
  // No penalty without any adjacent loading agent.
  StepOut s2 = DoStep(*on, {kNoop, kLoad});
  EXPECT_THAT(s2.rewards, ElementsAre(0.f, 0.f));
}

TEST(LbfRuleTest, TruncationAtOneHundredSteps) {
  auto env = Place(6, {{0, 0, 1}, {5, 5, 1}}, {{2, 2, 2}});
  for (int t = 1; t <= 100; ++t) {
    StepOut s = DoStep(*env, {kNoop, kNoop});
    ASSERT_FALSE(s.result.terminated);
    ASSERT_EQ(s.result.truncated, t == 100) << t;
  }
  EXPECT_TRUE(env->done());
  // The state stays terminal until Reset.
  StepOut after = DoStep(*env, {kRight, kNoop});
  EXPECT_TRUE(after.result.truncated);
  EXPECT_EQ(env->step_count(), 100);
  EXPECT_EQ(Positions(*env)[0], std::pair(0, 0));
}

TEST(LbfRuleTest, TerminationWinsOverTruncationOnTheLastStep) {
  auto env =
      Place(5, {{1, 2, 1}, {4, 4, 1}}, {{2, 2, 1}}, 0.0, 2, /*time_limit=*/3);
  DoStep(*env, {kNoop, kNoop});
  DoStep(*env, {kNoop, kNoop});
  StepOut s = DoStep(*env, {kLoad, kNoop});
  EXPECT_TRUE(s.result.terminated);
  EXPECT_FALSE(s.result.truncated);
  EXPECT_DOUBLE_EQ(env->episode_info().percent_eaten, 100.0);
  StepOut after = DoStep(*env, {kLoad, kLoad});
  EXPECT_TRUE(after.result.terminated);
  EXPECT_THAT(after.rewards, ElementsAre(0.f, 0.f));
}

TEST(LbfRuleTest, MasksOfTheGoldenSetup) {
  auto env = GoldenEnv();
  //                              NOOP UP DOWN LEFT RIGHT LOAD
  EXPECT_THAT(Mask(*env, 0), ElementsAre(1, 0, 1, 0, 1, 0));
  EXPECT_THAT(Mask(*env, 1), ElementsAre(1, 1, 0, 1, 1, 1));
  EXPECT_THAT(Mask(*env, 2), ElementsAre(1, 1, 1, 0, 0, 1));
}

TEST(LbfRuleTest, ObservationIsRelativeToTheClippedWindowOrigin) {
  // fov 2 on 8x8: A0 at (5,5) has origin (3,3); A1 at (0,1) has origin (0,0).
  auto env = Place(8, {{5, 5, 2}, {0, 1, 1}, {6, 7, 1}},
                   {{4, 4, 2}, {1, 2, 1}, {5, 2, 1}});
  // A0: food0 (4,4) -> (1,1); food1 (1,2) unseen; food2 (5,2): |dc| = 3 unseen.
  EXPECT_THAT(Obs(*env, 0), ElementsAre(1, 1, 2, -1, -1, 0, -1, -1, 0,  // foods
                                        2, 2, 2,                        // self
                                        -1, -1, 0, 3, 4, 1));  // A1 unseen, A2
  EXPECT_THAT(Obs(*env, 1), ElementsAre(-1, -1, 0, 1, 2, 1, -1, -1, 0,  // foods
                                        0, 1, 1,                        // self
                                        -1, -1, 0, -1, -1, 0));
  // Eaten food disappears from observations.
  std::vector<LbfFood> foods = env->foods();
  foods[0].eaten = true;
  ASSERT_OK(env->SetState(env->agents(), foods, 0));
  const std::vector<float> obs = Obs(*env, 0);
  EXPECT_THAT(std::vector<float>(obs.begin(), obs.begin() + 3),
              ElementsAre(-1, -1, 0));
}

TEST(LbfRuleTest, StepResetAndWritesDoNotAllocate) {
  const Task t = LbfTasks()[8];
  auto env = t.make_env(5, 0);
  std::vector<float> obs(t.spec.num_agents * t.spec.obs_dim),
      rewards(t.spec.num_agents);
  std::vector<uint8_t> mask(t.spec.num_agents * kLbfNumActions);
  std::vector<int32_t> actions(t.spec.num_agents);
  Rng rng(6);
  alloc_test::AllocationCounter counter;
  for (int step = 0; step < 1000; ++step) {
    for (auto& a : actions) a = static_cast<int32_t>(rng.Below(kLbfNumActions));
    StepResult r;
    env->Step(actions, absl::MakeSpan(rewards), &r);
    if (r.terminated || r.truncated) env->Reset();
    env->WriteObservations(absl::MakeSpan(obs));
    env->WriteActionMasks(absl::MakeSpan(mask));
  }
  EXPECT_EQ(counter.count(), 0);
}

TEST(LbfGeneratorTest, DrawsValidEpisodes) {
  for (bool coop : {false, true}) {
    LbfConfig c;
    c.grid_size = 12;
    c.num_agents = 4;
    c.num_food = 5;
    c.max_agent_level = 3;
    c.force_coop = coop;
    ASSERT_OK_AND_ASSIGN(auto env, LbfEnv::Create(c, 11, 2));
    std::vector<int> level_count(4, 0);
    for (int e = 0; e < 300; ++e) {
      env->Reset();
      const auto& foods = env->foods();
      const auto& agents = env->agents();
      std::vector<int> levels;
      for (const LbfAgent& a : agents) {
        ASSERT_GE(a.level, 1);
        ASSERT_LE(a.level, 3);
        level_count[a.level]++;
        levels.push_back(a.level);
        ASSERT_FALSE(a.loading);
      }
      std::sort(levels.begin(), levels.end());
      const int bound = levels[0] + levels[1] + levels[2];
      for (size_t f = 0; f < foods.size(); ++f) {
        const LbfFood& o = foods[f];
        ASSERT_FALSE(o.eaten);
        ASSERT_TRUE(o.row > 0 && o.col > 0 && o.row < 11 && o.col < 11)
            << "food on the border";
        ASSERT_LE(o.level, bound);
        if (coop) {
          ASSERT_EQ(o.level, bound);
        }
        for (size_t h = 0; h < f; ++h) {
          ASSERT_GT(
              std::abs(o.row - foods[h].row) + std::abs(o.col - foods[h].col),
              1);
        }
        for (const LbfAgent& a : agents)
          ASSERT_FALSE(a.row == o.row && a.col == o.col);
      }
      for (size_t i = 0; i < agents.size(); ++i) {
        for (size_t j = 0; j < i; ++j) {
          ASSERT_FALSE(agents[i].row == agents[j].row &&
                       agents[i].col == agents[j].col);
        }
      }
    }
    for (int l = 1; l <= 3; ++l)
      EXPECT_GT(level_count[l], 250) << "level " << l;
  }
}

TEST(LbfConfigTest, GeneratorChecks) {
  LbfConfig c;
  EXPECT_OK(CheckLbfGenerator(c));
  c.grid_size = 4;
  EXPECT_THAT(LbfEnv::Create(c), StatusIs(absl::StatusCode::kInvalidArgument,
                                          HasSubstr("grid_size must be >= 5")));
  c = LbfConfig();
  c.num_food = 8;  // (8-2)^2 - 2 = 34 <= 40
  EXPECT_THAT(CheckLbfGenerator(c),
              StatusIs(absl::StatusCode::kInvalidArgument));
  c = LbfConfig();
  c.max_agent_level = 1;
  EXPECT_THAT(CheckLbfGenerator(c),
              StatusIs(absl::StatusCode::kInvalidArgument));
  for (const Task& t : LbfTasks()) {
    ASSERT_OK_AND_ASSIGN(LbfConfig tc, LbfConfigFromJson(t.config));
    EXPECT_OK(CheckLbfGenerator(tc)) << t.name;
  }
}

TEST(LbfJsonTest, ErrorsNameTheField) {
  auto env = GoldenEnv();
  json s = env->ToJson();
  const json before = s;
  s["state"]["agents"][1]["row"] = 9;
  EXPECT_THAT(
      env->FromJson(s),
      StatusIs(
          absl::StatusCode::kInvalidArgument,
          "field 'state.agents[1].row': expected integer in [0, 5], got 9"));
  EXPECT_EQ(env->ToJson(), before);  // unchanged on error
  s = before;
  s["state"]["foods"][0]["lvl"] = 2;
  EXPECT_THAT(env->FromJson(s),
              StatusIs(absl::StatusCode::kInvalidArgument,
                       HasSubstr("unknown field 'state.foods[0].lvl'")));
  s = before;
  s["state"]["agents"][2]["row"] = 2;
  s["state"]["agents"][2]["col"] = 1;  // on F0
  EXPECT_THAT(env->FromJson(s), StatusIs(absl::StatusCode::kInvalidArgument,
                                         HasSubstr("occupied by agent 2")));
  s = before;
  s["config"]["num_agents"] = 4;
  EXPECT_THAT(env->FromJson(s), StatusIs(absl::StatusCode::kInvalidArgument,
                                         HasSubstr("config.num_agents")));
  s = before;
  s["family"] = "rware";
  EXPECT_THAT(env->FromJson(s), StatusIs(absl::StatusCode::kInvalidArgument,
                                         HasSubstr("family")));
  s = before;
  s["rng"] = "garbage";
  EXPECT_THAT(env->FromJson(s),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("rng")));
}

TEST(LbfJsonTest, RoundTripIncludesRngState) {
  ASSERT_OK_AND_ASSIGN(auto env, LbfEnv::Create(LbfConfig(), 5, 1));
  DoStep(*env, {kRight, kDown});
  const json j = env->ToJson();
  ASSERT_OK_AND_ASSIGN(auto copy, LbfEnv::CreateFromScenario(j));
  EXPECT_EQ(copy->ToJson(), j);
  env->Reset();
  copy->Reset();
  EXPECT_EQ(copy->ToJson(), env->ToJson());
}

TEST(LbfTasksTest, TableMatchesTheSpec) {
  std::vector<Task> tasks = LbfTasks();
  ASSERT_EQ(tasks.size(), 9u);
  int train = 0;
  for (const Task& t : tasks) train += t.split == Split::kTrain;
  EXPECT_EQ(train, 5);
  const Task& big = tasks[8];
  EXPECT_EQ(big.name, "lbf/17x17-8p-10f");
  EXPECT_EQ(big.split, Split::kTest);
  EXPECT_EQ(big.spec.obs_dim, 54);
  EXPECT_EQ(big.spec.num_actions, 6);
  EXPECT_EQ(big.spec.time_limit, 100);
  EXPECT_EQ(big.config["fov"], 2);
  EXPECT_EQ(big.config["max_agent_level"], 2);
  EXPECT_EQ(big.config["force_coop"], false);
  EXPECT_THAT(big.descriptor,
              ElementsAre(std::pair<std::string, double>("max_level", 2),
                          std::pair<std::string, double>("agents", 8)));
  EXPECT_EQ(big.spec.blocks[0].name, "food");
  EXPECT_EQ(big.spec.blocks[0].count, 10);
  EXPECT_EQ(big.spec.blocks[2].count, 7);
  EXPECT_THAT(big.spec.blocks[2].pad, ElementsAre(-1.f, -1.f, 0.f));
}

// Mean return of `episodes` episodes of `task` under a policy.
double MeanReturn(const Task& task, Policy& policy, int episodes,
                  bool* all_full = nullptr) {
  auto env = task.make_env(77, 0);
  Rng rng(78);
  std::vector<int32_t> actions(task.spec.num_agents);
  std::vector<float> rewards(task.spec.num_agents);
  double total = 0;
  if (all_full) *all_full = true;
  for (int e = 0; e < episodes; ++e) {
    env->Reset();
    policy.Reset(*env);
    double ret = 0;
    StepResult r;
    do {
      policy.Act(*env, rng, absl::MakeSpan(actions));
      env->Step(actions, absl::MakeSpan(rewards), &r);
      ret += r.team_reward;
    } while (!r.terminated && !r.truncated);
    if (r.terminated) {
      EXPECT_NEAR(ret, 1.0, 1e-5);  // every food eaten => return 1
    }
    if (all_full && !r.terminated) *all_full = false;
    total += ret;
  }
  return total / episodes;
}

TEST(LbfExpertTest, NearOptimalOnEveryTask) {
  for (const Task& t : LbfTasks()) {
    auto expert = t.make_expert();
    auto random = MakeRandomPolicy();
    const double e = MeanReturn(t, *expert, 20);
    const double r = MeanReturn(t, *random, 20);
    EXPECT_GE(e, 0.9) << t.name;
    EXPECT_GT(e, r + 0.3) << t.name;
  }
}

TEST(LbfExpertTest, ActionsAreLegal) {
  const Task t = LbfTasks()[8];
  auto env = t.make_env(1, 2);
  auto expert = t.make_expert();
  expert->Reset(*env);
  Rng rng(3);
  std::vector<int32_t> actions(t.spec.num_agents);
  std::vector<float> rewards(t.spec.num_agents);
  std::vector<uint8_t> mask(t.spec.num_agents * 6);
  for (int step = 0; step < 500; ++step) {
    env->WriteActionMasks(absl::MakeSpan(mask));
    expert->Act(*env, rng, absl::MakeSpan(actions));
    for (int i = 0; i < t.spec.num_agents; ++i)
      ASSERT_TRUE(mask[i * 6 + actions[i]]);
    StepResult r;
    env->Step(actions, absl::MakeSpan(rewards), &r);
    if (r.terminated || r.truncated) {
      env->Reset();
      expert->Reset(*env);
    }
  }
}

// VecEnv (mixed tasks of the family, 1 and 3 threads, with and without
// buffers_persist) gives bit for bit the rows of raw envs stepped alone and
// padded by FamilyLayout: pins the env's PaddedObservationWriter and the
// direct mask/reward writes to the plain Env interface.
TEST(LbfVecEnvTest, VecEnvRowsEqualRawEnvsSteppedAlone) {
  vec_env_test::ExpectFamilyVecEnvMatchesRawEnvs(LbfTasks(), 250);
}

// ------------------------------------------------------- grid observation

std::unique_ptr<LbfEnv> GoldenGridEnv() {
  std::unique_ptr<LbfEnv> vec = GoldenEnv();
  json scenario = vec->ToJson();
  scenario["config"]["grid_observation"] = true;
  auto env = LbfEnv::CreateFromScenario(scenario);
  EXPECT_TRUE(env.ok()) << env.status();
  return std::move(env).value();
}

// The golden setup's channels, computed by hand from the layout in
// docs/scenario-json.md, 'Grid observation' (Jumanji's GridObserver):
// [agents | foods | access], 5x5 each, row-major, agent at the centre.
TEST(LbfGridObservationTest, HandComputedChannelsOfTheGoldenSetup) {
  std::unique_ptr<LbfEnv> env = GoldenGridEnv();
  ASSERT_EQ(env->spec().obs_dim, 75);
  ASSERT_EQ(env->spec().blocks.size(), 1u);
  EXPECT_EQ(env->spec().blocks[0].name, "grid");
  const float X = -1.f;  // outside the grid
  // Agent 0 at (0, 0): view rows -2..2, cols -2..2.
  EXPECT_THAT(Obs(*env, 0), ElementsAreArray<float>({
                                // agent levels
                                X, X, X, X, X,  //
                                X, X, X, X, X,  //
                                X, X, 1, 0, 0,  //
                                X, X, 0, 2, 0,  //
                                X, X, 0, 0, 4,  //
                                // food levels
                                X, X, X, X, X,  //
                                X, X, X, X, X,  //
                                X, X, 0, 0, 0,  //
                                X, X, 0, 0, 0,  //
                                X, X, 0, 4, 0,  //
                                // access
                                0, 0, 0, 0, 0,  //
                                0, 0, 0, 0, 0,  //
                                0, 0, 1, 1, 1,  //
                                0, 0, 1, 0, 1,  //
                                0, 0, 1, 0, 0,  //
                            }));
  // Agent 2 at (2, 2): the view is rows 0..4, cols 0..4, all inside.
  EXPECT_THAT(Obs(*env, 2), ElementsAreArray<float>({
                                1, 0, 0, 0, 0,  //
                                0, 2, 0, 0, 0,  //
                                0, 0, 4, 0, 0,  //
                                0, 0, 0, 0, 0,  //
                                0, 0, 0, 0, 0,  //
                                0, 0, 0, 0, 0,  //
                                0, 0, 0, 0, 0,  //
                                0, 4, 0, 4, 0,  //
                                0, 0, 0, 0, 0,  //
                                0, 0, 3, 0, 0,  //
                                0, 1, 1, 1, 1,  //
                                1, 0, 1, 1, 1,  //
                                1, 0, 1, 0, 1,  //
                                1, 1, 1, 1, 1,  //
                                1, 1, 0, 1, 1,  //
                            }));
  // Eaten food leaves the food channel and frees its access cell: agents 1
  // and 2 eat foods 0 and 1 (golden case LBF-2).
  StepOut out = DoStep(*env, {kNoop, kLoad, kLoad});
  EXPECT_GT(out.rewards[2], 0.f);
  const std::vector<float> o = Obs(*env, 2);
  EXPECT_EQ(o[25 + 2 * 5 + 1], 0.f);  // food 0 at view (2, 1): eaten
  EXPECT_EQ(o[50 + 2 * 5 + 1], 1.f);  // and accessible
  EXPECT_EQ(o[25 + 4 * 5 + 2], 3.f);  // food 2 still there
}

TEST(LbfGridObservationTest, OffByDefaultAndAbsentFromTheConfigJson) {
  std::unique_ptr<LbfEnv> env = GoldenEnv();
  EXPECT_FALSE(env->config().grid_observation);
  EXPECT_EQ(env->spec().obs_dim, 18);
  EXPECT_FALSE(env->ToJson()["config"].contains("grid_observation"));
  EXPECT_TRUE(GoldenGridEnv()->ToJson()["config"]["grid_observation"]);
  json bad = env->ToJson();
  bad["config"]["grid_observation"] = 1;
  EXPECT_THAT(env->FromJson(bad),
              StatusIs(absl::StatusCode::kInvalidArgument,
                       HasSubstr("config.grid_observation")));
}

// Usable in training: FamilyLayout pads grid tasks of different team sizes
// to N_max (agent ids) + 3 S^2 and VecEnv's padded writes equal the raw envs'.
TEST(LbfGridObservationTest, FamilyLayoutAndVecEnvUseTheGridWidth) {
  std::vector<Task> tasks;
  for (const Task& t : LbfTasks()) tasks.push_back(GridObservationTask(t));
  EXPECT_EQ(tasks[0].name, LbfTasks()[0].name + "-grid");
  EXPECT_EQ(tasks[0].spec.obs_dim, 75);
  std::vector<const Task*> ptrs;
  int max_agents = 0;
  for (const Task& t : tasks) {
    ptrs.push_back(&t);
    max_agents = std::max(max_agents, t.spec.num_agents);
  }
  auto layout = FamilyLayout::Create(ptrs);
  ASSERT_TRUE(layout.ok()) << layout.status();
  EXPECT_EQ(layout->obs_width(), max_agents + 75);
  vec_env_test::ExpectFamilyVecEnvMatchesRawEnvs(tasks, 100);
}

}  // namespace
}  // namespace mtmarl::envs::lbf

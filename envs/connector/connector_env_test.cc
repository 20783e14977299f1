// Rule, golden (docs/envs-connector.md, 'Tests'), JSON and determinism tests of
// ConnectorEnv.
#include "envs/connector/connector_env.h"

#include <set>
#include <string>
#include <vector>

#include "common/status_matchers.h"
#include "envs/connector/connector_test_util.h"
#include "envs/core/alloc_counter_for_test.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"

namespace mtmarl::envs {
namespace {

using ::mtmarl::testing::IsOk;
using ::mtmarl::testing::StatusIs;
using ::testing::ElementsAre;
using ::testing::ElementsAreArray;
using ::testing::HasSubstr;
using Cell = ConnectorEnv::Cell;

constexpr int32_t N = kConnectorNoop, U = kConnectorUp, R = kConnectorRight,
                  D = kConnectorDown, L = kConnectorLeft;

std::unique_ptr<ConnectorEnv> Load(const nlohmann::json& scenario) {
  auto env = ConnectorEnv::CreateFromJson(scenario);
  EXPECT_THAT(env.status(), IsOk());
  return env.ok() ? std::move(*env) : nullptr;
}

std::vector<std::vector<int>> Grid(const ConnectorEnv& env) {
  std::vector<std::vector<int>> rows(env.grid_size(),
                                     std::vector<int>(env.grid_size()));
  for (int r = 0; r < env.grid_size(); ++r) {
    for (int c = 0; c < env.grid_size(); ++c) rows[r][c] = env.cell(r, c);
  }
  return rows;
}

std::vector<std::vector<bool>> Masks(const ConnectorEnv& env) {
  std::vector<uint8_t> flat(env.num_agents() * kConnectorNumActions);
  env.WriteActionMasks(absl::MakeSpan(flat));
  std::vector<std::vector<bool>> masks(env.num_agents());
  for (int k = 0; k < env.num_agents(); ++k) {
    for (int a = 0; a < kConnectorNumActions; ++a) {
      masks[k].push_back(flat[k * kConnectorNumActions + a] != 0);
    }
  }
  return masks;
}

std::vector<float> Discounts(const ConnectorEnv& env) {
  std::vector<float> d(env.num_agents());
  env.WriteDiscounts(absl::MakeSpan(d));
  return d;
}

struct StepOut {
  std::vector<float> rewards;
  StepResult result;
};

StepOut DoStep(ConnectorEnv& env, std::vector<int32_t> actions) {
  StepOut out;
  out.rewards.assign(env.num_agents(), 99.f);
  env.Step(actions, absl::MakeSpan(out.rewards), &out.result);
  return out;
}

std::vector<float> Observation(const ConnectorEnv& env, int agent) {
  const int dim = env.spec().obs_dim;
  std::vector<float> all(env.num_agents() * dim);
  env.WriteObservations(absl::MakeSpan(all));
  return std::vector<float>(all.begin() + agent * dim,
                            all.begin() + (agent + 1) * dim);
}

// ---------------------------------------------------------------- golden ---

TEST(ConnectorGolden, CN1_ActionMask) {
  auto env = Load(testing::ConftestScenario());
  const auto masks = Masks(*env);
  EXPECT_THAT(masks[0], ElementsAre(true, true, false, true, true));
  EXPECT_THAT(masks[1], ElementsAre(true, true, true, false, true));
  EXPECT_THAT(masks[2], ElementsAre(true, false, true, false, true));
}

TEST(ConnectorGolden, CN2_TwoAgentsConnect) {
  auto env = Load(testing::ConftestScenario());
  const StepOut out = DoStep(*env, {U, L, L});
  const std::vector<std::vector<int>> expected = {
      {0, 0, 2, 0, 0, 0}, {0, 0, 1, 1, 1, 0}, {0, 0, 0, 8, 7, 0},
      {6, 5, 4, 0, 7, 0}, {0, 0, 4, 0, 7, 0}, {0, 0, 4, 0, 0, 0}};
  EXPECT_EQ(Grid(*env), expected);
  EXPECT_EQ(env->position(0), (Cell{0, 2}));
  EXPECT_EQ(env->position(1), (Cell{3, 1}));
  EXPECT_EQ(env->position(2), (Cell{2, 3}));
  EXPECT_THAT(out.rewards,
              ElementsAre(::testing::FloatEq(0.97f), ::testing::FloatEq(-0.03f),
                          ::testing::FloatEq(0.97f)));
  EXPECT_FLOAT_EQ(out.result.team_reward, (0.97f - 0.03f + 0.97f) / 3.f);
  EXPECT_FALSE(out.result.terminated);
  EXPECT_FALSE(out.result.truncated);
  EXPECT_FALSE(env->terminal());
  EXPECT_THAT(Discounts(*env), ElementsAre(0.f, 1.f, 0.f));
  EXPECT_TRUE(env->connected(0));
  EXPECT_FALSE(env->connected(1));
  EXPECT_TRUE(env->connected(2));
  EXPECT_EQ(env->num_connections(), 2);
  EXPECT_EQ(env->episode_info().connections, 2);
}

TEST(ConnectorGolden, CN5_TimeLimit) {
  auto env = Load(testing::ConftestScenario());
  for (int t = 1; t <= 4; ++t) {
    const StepOut out = DoStep(*env, {N, N, N});
    EXPECT_FALSE(out.result.terminated) << t;
    EXPECT_FALSE(out.result.truncated) << t;
    EXPECT_THAT(Discounts(*env), ElementsAre(1.f, 1.f, 1.f)) << t;
    EXPECT_THAT(out.rewards, ElementsAre(::testing::FloatEq(-0.03f),
                                         ::testing::FloatEq(-0.03f),
                                         ::testing::FloatEq(-0.03f)));
  }
  const StepOut out = DoStep(*env, {N, N, N});
  EXPECT_TRUE(env->terminal());
  EXPECT_TRUE(out.result.truncated);
  EXPECT_FALSE(out.result.terminated);
  EXPECT_EQ(env->step_count(), 5);
  EXPECT_THAT(Discounts(*env), ElementsAre(0.f, 0.f, 0.f));
}

// Named conftest states: state (setup), state1 (after CN-2), state2 (all
// connected: state1 then A1 LEFT onto its target).
TEST(ConnectorGolden, CN7_RewardFunction) {
  ConnectorConfig config;
  config.grid_size = 6;
  config.num_agents = 3;
  config.connected_reward = 0.1f;
  auto state = Load(testing::ConftestScenario(0.1f));
  auto state1 = Load(testing::ConftestScenario(0.1f));
  DoStep(*state1, {U, L, L});
  auto state2 = Load(state1->ToJson());
  const StepOut to_state2 = DoStep(*state2, {N, L, N});
  ASSERT_EQ(state2->num_connections(), 3);

  auto connected = [](const ConnectorEnv& env) {
    std::vector<uint8_t> c(env.num_agents());
    for (int k = 0; k < env.num_agents(); ++k) c[k] = env.connected(k);
    return c;
  };
  auto reward = [&](const ConnectorEnv& a, const ConnectorEnv& b) {
    std::vector<float> r(3);
    ConnectorDenseReward(config, connected(a), connected(b), absl::MakeSpan(r));
    return r;
  };
  using ::testing::FloatEq;
  EXPECT_THAT(reward(*state, *state),
              ElementsAre(FloatEq(-0.03f), FloatEq(-0.03f), FloatEq(-0.03f)));
  EXPECT_THAT(reward(*state, *state1),
              ElementsAre(FloatEq(0.07f), FloatEq(-0.03f), FloatEq(0.07f)));
  EXPECT_THAT(reward(*state1, *state2),
              ElementsAre(FloatEq(0.f), FloatEq(0.07f), FloatEq(0.f)));
  EXPECT_THAT(reward(*state, *state2),
              ElementsAre(FloatEq(0.07f), FloatEq(0.07f), FloatEq(0.07f)));
  EXPECT_THAT(reward(*state2, *state2),
              ElementsAre(FloatEq(0.f), FloatEq(0.f), FloatEq(0.f)));
  // The env's own step pays the same as the function.
  EXPECT_THAT(to_state2.rewards,
              ElementsAre(FloatEq(0.f), FloatEq(0.07f), FloatEq(0.f)));
  auto again = Load(testing::ConftestScenario(0.1f));
  EXPECT_THAT(DoStep(*again, {U, L, L}).rewards,
              ElementsAre(FloatEq(0.07f), FloatEq(-0.03f), FloatEq(0.07f)));
  // All connected => every agent done => terminated (discount 0).
  EXPECT_TRUE(to_state2.result.terminated);
  EXPECT_FALSE(to_state2.result.truncated);
}

// ----------------------------------------------------------------- rules ---

// A 5x5 scenario builder: grid rows + agents (position, target).
nlohmann::json Scenario(std::vector<std::vector<int>> grid,
                        std::vector<std::pair<Cell, Cell>> agents,
                        int time_limit = 0) {
  nlohmann::json a = nlohmann::json::array();
  for (const auto& [pos, target] : agents) {
    a.push_back({{"position", {pos.row, pos.col}},
                 {"target", {target.row, target.col}}});
  }
  return {{"family", "connector"},
          {"config",
           {{"grid_size", static_cast<int>(grid.size())},
            {"num_agents", static_cast<int>(agents.size())},
            {"time_limit", time_limit}}},
          {"state", {{"grid", grid}, {"agents", a}}}};
}

TEST(ConnectorRules, CollisionHigherIdWins) {
  // A0 at (1,1) and A1 at (1,3) both move into (1,2); A2 at (0,2) too.
  auto env =
      Load(Scenario({{0, 0, 8, 0, 0},
                     {0, 2, 0, 5, 0},
                     {0, 0, 0, 0, 0},
                     {3, 0, 0, 0, 6},
                     {0, 0, 9, 0, 0}},
                    {{{1, 1}, {3, 0}}, {{1, 3}, {3, 4}}, {{0, 2}, {4, 2}}}));
  DoStep(*env, {R, L, D});
  EXPECT_EQ(env->position(0), (Cell{1, 1}));
  EXPECT_EQ(env->position(1), (Cell{1, 3}));
  EXPECT_EQ(env->position(2), (Cell{1, 2}));
  EXPECT_EQ(env->cell(1, 1), ConnectorHeadValue(0));  // losers keep their head
  EXPECT_EQ(env->cell(1, 3), ConnectorHeadValue(1));
  EXPECT_EQ(env->cell(1, 2), ConnectorHeadValue(2));
  EXPECT_EQ(env->cell(0, 2), ConnectorPathValue(2));
  // Two agents only: the higher id still wins.
  auto two = Load(Scenario({{0, 0, 0, 0, 0},
                            {0, 2, 0, 5, 0},
                            {0, 0, 0, 0, 0},
                            {3, 0, 0, 0, 6},
                            {0, 0, 0, 0, 0}},
                           {{{1, 1}, {3, 0}}, {{1, 3}, {3, 4}}}));
  DoStep(*two, {R, L});
  EXPECT_EQ(two->position(0), (Cell{1, 1}));
  EXPECT_EQ(two->position(1), (Cell{1, 2}));
  EXPECT_EQ(two->total_path_length(), 1 + 2);
}

TEST(ConnectorRules, BlockedMovesStayPut) {
  // A0 at (2,2): up = own trail, right = A1's head, down = A1's target, left =
  // A1's trail. A2 sits in the corner (0,0).
  auto env =
      Load(Scenario({{8, 0, 0, 0, 0},
                     {0, 0, 1, 0, 0},
                     {0, 4, 2, 5, 0},
                     {0, 0, 6, 0, 0},
                     {9, 0, 0, 3, 0}},
                    {{{2, 2}, {4, 3}}, {{2, 3}, {3, 2}}, {{0, 0}, {4, 0}}}));
  EXPECT_THAT(Masks(*env)[0], ElementsAre(true, false, false, false, false));
  EXPECT_TRUE(env->agent_done(0));  // no valid move, not connected
  EXPECT_FALSE(env->agent_done(1));
  const auto before = Grid(*env);
  DoStep(*env, {U, N, U});  // A0 into its trail; A2 out of bounds
  EXPECT_EQ(Grid(*env), before);
  DoStep(*env, {R, N, L});  // A0 into a head; A2 out of bounds
  DoStep(*env, {D, N, N});  // into another agent's target
  DoStep(*env, {L, N, N});  // into another agent's trail
  EXPECT_EQ(Grid(*env), before);
  EXPECT_EQ(env->position(0), (Cell{2, 2}));
  EXPECT_EQ(env->position(2), (Cell{0, 0}));
  // A1 may move anywhere free but not into A0's head.
  EXPECT_THAT(Masks(*env)[1], ElementsAre(true, true, true, true, false));
  EXPECT_THAT(Masks(*env)[2], ElementsAre(true, false, true, true, false));
}

TEST(ConnectorRules, TrailsConnectionAndDone) {
  // A0 walks (0,0) -> (0,1) -> (0,2) = target; A1 stays.
  auto env =
      Load(Scenario({{2, 0, 3, 0, 0},
                     {0, 0, 0, 0, 0},
                     {0, 0, 0, 0, 0},
                     {0, 0, 0, 0, 0},
                     {5, 0, 0, 0, 6}},
                    {{{0, 0}, {0, 2}}, {{4, 0}, {4, 4}}}, /*time_limit=*/10));
  StepOut out = DoStep(*env, {R, N});
  EXPECT_EQ(env->cell(0, 0), ConnectorPathValue(0));
  EXPECT_EQ(env->cell(0, 1), ConnectorHeadValue(0));
  EXPECT_FLOAT_EQ(out.rewards[0], -0.03f);
  EXPECT_FLOAT_EQ(out.rewards[1], -0.03f);
  EXPECT_EQ(env->total_path_length(), 1 + 2);
  // The trail blocks the way back.
  EXPECT_THAT(Masks(*env)[0], ElementsAre(true, false, true, true, false));
  out = DoStep(*env, {R, N});
  EXPECT_TRUE(env->connected(0));
  EXPECT_EQ(env->cell(0, 2),
            ConnectorHeadValue(0));  // head overwrote the target
  EXPECT_FLOAT_EQ(out.rewards[0], 0.97f);
  EXPECT_FLOAT_EQ(out.result.team_reward, (0.97f - 0.03f) / 2.f);
  EXPECT_TRUE(env->agent_done(0));
  EXPECT_THAT(Masks(*env)[0], ElementsAre(true, false, false, false, false));
  EXPECT_THAT(Discounts(*env), ElementsAre(0.f, 1.f));
  EXPECT_FALSE(out.result.terminated);
  // A connected agent earns 0 and cannot move any more.
  out = DoStep(*env, {D, N});
  EXPECT_FLOAT_EQ(out.rewards[0], 0.f);
  EXPECT_EQ(env->position(0), (Cell{0, 2}));
  // Observation of a connected agent: target coordinates (0, 0), no own
  // target in the window.
  const std::vector<float> obs = Observation(*env, 0);
  EXPECT_FLOAT_EQ(obs[0], 0.f);
  EXPECT_FLOAT_EQ(obs[1], 2.f / 25.f);
  EXPECT_FLOAT_EQ(obs[2], 0.f);
  EXPECT_FLOAT_EQ(obs[3], 0.f);
  EXPECT_FLOAT_EQ(obs[4 + 25 + 12], 0.f);
  // A1 walks right along the bottom edge to connect: the episode terminates.
  for (int i = 0; i < 3; ++i) {
    out = DoStep(*env, {N, R});
    EXPECT_FALSE(out.result.terminated);
  }
  out = DoStep(*env, {N, R});
  EXPECT_TRUE(out.result.terminated);
  EXPECT_FALSE(out.result.truncated);
  EXPECT_FLOAT_EQ(out.rewards[1], 0.97f);
  EXPECT_EQ(env->episode_info().connections, 2);
  EXPECT_EQ(env->total_path_length(), 2 + 4 + 2);
  // Terminal until Reset: further steps change nothing and pay nothing.
  const auto grid = Grid(*env);
  const int steps = env->step_count();
  out = DoStep(*env, {N, N});
  EXPECT_THAT(out.rewards, ElementsAre(0.f, 0.f));
  EXPECT_EQ(Grid(*env), grid);
  EXPECT_EQ(env->step_count(), steps);
  EXPECT_TRUE(out.result.terminated);
}

TEST(ConnectorRules, EpisodeEndsWhenEveryAgentIsStuckOrConnected) {
  // A0 at (0,0) with a wall of A1's trail at (1,0), (1,1), (1,2), (0,2):
  // moving right into (0,1) traps it.
  auto env = Load(Scenario({{2, 0, 4, 0, 3},
                            {4, 4, 4, 0, 0},
                            {0, 0, 0, 0, 0},
                            {0, 0, 0, 0, 0},
                            {0, 0, 5, 0, 6}},
                           {{{0, 0}, {0, 4}}, {{4, 2}, {4, 4}}}));
  EXPECT_FALSE(env->agent_done(0));
  StepOut out = DoStep(*env, {R, R});
  EXPECT_TRUE(env->agent_done(0));
  EXPECT_FALSE(env->connected(0));
  EXPECT_FALSE(out.result.terminated);
  EXPECT_THAT(Discounts(*env), ElementsAre(0.f, 1.f));
  out = DoStep(*env, {N, R});
  EXPECT_TRUE(out.result.terminated);
  EXPECT_FLOAT_EQ(out.rewards[0], -0.03f);  // stuck agents keep paying
  EXPECT_FLOAT_EQ(out.rewards[1], 0.97f);
  EXPECT_THAT(Discounts(*env), ElementsAre(0.f, 0.f));
}

TEST(ConnectorRules, ObservationOfConftestState) {
  auto env = Load(testing::ConftestScenario());
  ASSERT_EQ(env->spec().obs_dim, 54);
  const std::vector<float> expected0 = {1.f / 36, 2.f / 36, 0.f / 36, 2.f / 36,
                                        // blockers around (1,2)
                                        1, 1, 1, 1, 1, 0, 0, 0, 0, 0, 0, 0, 1,
                                        -1, -1, 0, 0, 0, 0, 1, 0, 0, 1, 0, -1,
                                        // targets around (1,2)
                                        1, 1, 1, 1, 1, 0, 0, 1, 0, 0, 0, 0, 0,
                                        0, 0, 0, 0, 0, -1, 0, -1, 0, 0, 0, 0};
  EXPECT_THAT(Observation(*env, 0), ElementsAreArray(expected0));
  const std::vector<float> expected2 = {2.f / 36, 4.f / 36, 2.f / 36, 3.f / 36,
                                        // blockers around (2,4)
                                        0, 0, 0, 0, 1, 1, -1, -1, 0, 1, 0, 0, 1,
                                        0, 1, 1, 0, -1, 0, 1, -1, 0, -1, 0, 1,
                                        // targets around (2,4)
                                        -1, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 1, 0,
                                        0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1};
  EXPECT_THAT(Observation(*env, 2), ElementsAreArray(expected2));
}

TEST(ConnectorRules, ObservationFovIsConfigurable) {
  nlohmann::json scenario = testing::ConftestScenario();
  scenario["config"]["fov"] = 1;
  auto env = Load(scenario);
  ASSERT_EQ(env->spec().obs_dim, 4 + 2 * 9);
  // Agent 1 at (3,2): 3x3 window rows 2..4, cols 1..3.
  const std::vector<float> expected = {
      3.f / 36, 2.f / 36, 3.f / 36, 0.f, 0,  0, 0, 0, 1, 0, 0,
      -1,       0,        0,        0,   -1, 0, 0, 0, 0, 0, 0};
  EXPECT_THAT(Observation(*env, 1), ElementsAreArray(expected));
}

// The observation's head and target coordinates (from padded indices by a
// multiply-shift) match position() and target() (by division) for every
// grid size and field of view the config allows, with heads and targets
// spread over the grid by many resets.
TEST(ConnectorRules, ObservationPositionsForEveryGridSizeAndFov) {
  for (int g = 3; g <= 128; ++g) {
    for (int fov = 1; fov <= 8; ++fov) {
      ConnectorConfig config;
      config.grid_size = g;
      config.num_agents = 1;
      config.fov = fov;
      auto created = ConnectorEnv::Create(config);
      ASSERT_THAT(created.status(), IsOk());
      ConnectorEnv& env = **created;
      env.Seed(static_cast<uint64_t>(g), static_cast<uint64_t>(fov));
      const float inv_area = 1.f / static_cast<float>(g * g);
      for (int e = 0; e < 4; ++e) {
        env.Reset();
        const std::vector<float> obs = Observation(env, 0);
        const Cell head = env.position(0), target = env.target(0);
        ASSERT_EQ(obs[0], static_cast<float>(head.row) * inv_area) << g;
        ASSERT_EQ(obs[1], static_cast<float>(head.col) * inv_area) << g;
        ASSERT_EQ(obs[2], static_cast<float>(target.row) * inv_area) << g;
        ASSERT_EQ(obs[3], static_cast<float>(target.col) * inv_area) << g;
      }
    }
  }
}

// ------------------------------------------------------------- generator ---

TEST(ConnectorGenerator, InstancesAreWellFormedAndSolvable) {
  ConnectorConfig config;
  config.grid_size = 12;
  config.num_agents = 4;
  auto created = ConnectorEnv::Create(config);
  ASSERT_THAT(created.status(), IsOk());
  ConnectorEnv& env = **created;
  env.Seed(7, 0);
  double mean_walk = 0;
  const int kEpisodes = 200;
  for (int e = 0; e < kEpisodes; ++e) {
    env.Reset();
    ASSERT_EQ(env.step_count(), 0);
    std::set<std::pair<int, int>> used;
    int nonempty = 0;
    for (int r = 0; r < 12; ++r) {
      for (int c = 0; c < 12; ++c) nonempty += env.cell(r, c) != 0;
    }
    ASSERT_EQ(nonempty, 2 * config.num_agents)
        << "only heads and targets on a fresh grid";
    for (int k = 0; k < config.num_agents; ++k) {
      ASSERT_EQ(env.start(k), env.position(k));
      ASSERT_NE(env.position(k), env.target(k));
      ASSERT_EQ(env.cell(env.position(k).row, env.position(k).col),
                ConnectorHeadValue(k));
      ASSERT_EQ(env.cell(env.target(k).row, env.target(k).col),
                ConnectorTargetValue(k));
      const std::vector<Cell> walk = env.GeneratorSolution(k);
      ASSERT_GE(walk.size(), 2u);
      ASSERT_EQ(walk.front(), env.start(k));
      ASSERT_EQ(walk.back(), env.target(k));
      mean_walk += walk.size() - 1;
      for (size_t i = 0; i < walk.size(); ++i) {
        ASSERT_TRUE(used.insert({walk[i].row, walk[i].col}).second)
            << "walks are disjoint";
        if (i > 0) {
          ASSERT_EQ(std::abs(walk[i].row - walk[i - 1].row) +
                        std::abs(walk[i].col - walk[i - 1].col),
                    1);
        }
        if (i > 0 && i + 1 < walk.size()) {
          ASSERT_EQ(env.cell(walk[i].row, walk[i].col), 0);
        }
      }
    }
    ASSERT_FALSE(env.terminal());
  }
  mean_walk /= kEpisodes * config.num_agents;
  EXPECT_GT(mean_walk, 3.0);  // random walks wander
}

// The generator does not depend on the field of view (it only sets the
// padding of the grid, which every generator read must stay inside): the same
// seed gives the same instances for fov 1, 2 and 3, on a crowded grid whose
// walks reach the border all the time.
TEST(ConnectorGenerator, InstancesDoNotDependOnTheFieldOfView) {
  std::vector<std::vector<std::vector<Cell>>> by_fov;
  for (int fov : {1, 2, 3}) {
    ConnectorConfig config;
    config.grid_size = 5;
    config.num_agents = 6;
    config.fov = fov;
    auto created = ConnectorEnv::Create(config);
    ASSERT_THAT(created.status(), IsOk());
    ConnectorEnv& env = **created;
    env.Seed(11, 3);
    std::vector<std::vector<Cell>> instances;
    for (int e = 0; e < 300; ++e) {
      env.Reset();
      std::vector<Cell> cells;
      for (int k = 0; k < config.num_agents; ++k) {
        cells.push_back(env.start(k));
        cells.push_back(env.target(k));
        ASSERT_GE(env.target(k).row, 0);
        ASSERT_LT(env.target(k).row, 5);
        ASSERT_GE(env.target(k).col, 0);
        ASSERT_LT(env.target(k).col, 5);
      }
      instances.push_back(cells);
    }
    by_fov.push_back(instances);
  }
  EXPECT_EQ(by_fov[0], by_fov[1]);
  EXPECT_EQ(by_fov[1], by_fov[2]);
}

TEST(ConnectorGenerator, ReplayingTheWalkSolutionConnectsEveryAgent) {
  ConnectorConfig config;
  config.grid_size = 15;
  config.num_agents = 3;
  auto env = std::move(*ConnectorEnv::Create(config));
  for (int e = 0; e < 20; ++e) {
    env->Seed(11, e);
    env->Reset();
    std::vector<std::vector<Cell>> walks;
    size_t longest = 0;
    for (int k = 0; k < 3; ++k) {
      walks.push_back(env->GeneratorSolution(k));
      longest = std::max(longest, walks.back().size() - 1);
    }
    for (size_t t = 0; t < longest; ++t) {
      std::vector<int32_t> actions(3, N);
      for (int k = 0; k < 3; ++k) {
        if (t + 1 >= walks[k].size()) continue;
        const int dr = walks[k][t + 1].row - walks[k][t].row,
                  dc = walks[k][t + 1].col - walks[k][t].col;
        actions[k] = dr == -1 ? U : dr == 1 ? D : dc == 1 ? R : L;
      }
      DoStep(*env, actions);
    }
    EXPECT_EQ(env->num_connections(), 3) << "episode " << e;
    EXPECT_TRUE(env->terminal());
  }
}

// ----------------------------------------------- determinism and JSON ---

std::vector<float> Rollout(ConnectorEnv& env, uint64_t action_seed, int steps) {
  Rng rng(action_seed, 1);
  std::vector<float> trace;
  const int n = env.num_agents();
  std::vector<uint8_t> masks(n * kConnectorNumActions);
  std::vector<int32_t> actions(n);
  std::vector<float> rewards(n), obs(n * env.spec().obs_dim);
  for (int t = 0; t < steps; ++t) {
    env.WriteActionMasks(absl::MakeSpan(masks));
    env.WriteObservations(absl::MakeSpan(obs));
    trace.insert(trace.end(), obs.begin(), obs.end());
    testing::RandomLegalActions(masks, kConnectorNumActions, rng,
                                absl::MakeSpan(actions));
    StepResult result;
    env.Step(actions, absl::MakeSpan(rewards), &result);
    trace.insert(trace.end(), rewards.begin(), rewards.end());
    trace.push_back(result.terminated);
    trace.push_back(result.truncated);
    if (result.terminated || result.truncated) env.Reset();
  }
  return trace;
}

TEST(ConnectorDeterminism, SameSeedSameTrajectoryIncludingResets) {
  ConnectorConfig config;
  config.grid_size = 12;
  config.num_agents = 4;
  auto a = std::move(*ConnectorEnv::Create(config));
  auto b = std::move(*ConnectorEnv::Create(config));
  a->Seed(3, 5);
  a->Reset();
  b->Seed(3, 5);
  b->Reset();
  const auto ta = Rollout(*a, 9, 600);
  EXPECT_EQ(ta, Rollout(*b, 9, 600));
  auto c = std::move(*ConnectorEnv::Create(config));
  c->Seed(3, 6);
  c->Reset();
  EXPECT_NE(ta, Rollout(*c, 9, 600));
  // Clone continues identically.
  auto clone = a->Clone();
  auto* clone_c = dynamic_cast<ConnectorEnv*>(clone.get());
  ASSERT_NE(clone_c, nullptr);
  EXPECT_EQ(Rollout(*a, 4, 300), Rollout(*clone_c, 4, 300));
}

TEST(ConnectorJson, RoundTripPreservesStateAndFuture) {
  ConnectorConfig config;
  config.grid_size = 10;
  config.num_agents = 5;
  auto env = std::move(*ConnectorEnv::Create(config));
  env->Seed(21, 0);
  env->Reset();
  Rollout(*env, 1, 7);
  const nlohmann::json json = env->ToJson();
  auto copy = Load(json);
  ASSERT_NE(copy, nullptr);
  EXPECT_EQ(copy->ToJson(), json);
  EXPECT_EQ(copy->Render(), env->Render());
  // Same future, including resets (the RNG state travels in "rng").
  EXPECT_EQ(Rollout(*env, 2, 400), Rollout(*copy, 2, 400));
  // Through a string too.
  auto parsed = Load(nlohmann::json::parse(json.dump()));
  EXPECT_EQ(parsed->ToJson(), json);
  // FromJson on an env of another config resizes it.
  auto small = Load(testing::ConftestScenario());
  ASSERT_THAT(small->FromJson(json), IsOk());
  EXPECT_EQ(small->num_agents(), 5);
  EXPECT_EQ(small->ToJson(), json);
}

TEST(ConnectorJson, DefaultsForOptionalFields) {
  nlohmann::json scenario = testing::ConftestScenario();
  scenario["state"].erase("step_count");
  scenario.erase("rng");
  scenario["config"].erase("timestep_reward");
  scenario["config"].erase("time_limit");
  for (auto& a : scenario["state"]["agents"]) a.erase("start");
  auto env = Load(scenario);
  EXPECT_EQ(env->step_count(), 0);
  EXPECT_EQ(env->spec().time_limit, 36);  // 0 => G²
  EXPECT_FLOAT_EQ(env->config().timestep_reward, -0.03f);
  EXPECT_EQ(env->start(0), env->position(0));
}

struct BadCase {
  std::string name;
  std::function<void(nlohmann::json&)> mutate;
  std::string field;     // must appear in the message
  std::string expected;  // must appear in the message
};

TEST(ConnectorJson, BadInputIsInvalidArgumentNamingFieldAndExpectation) {
  const std::vector<BadCase> cases = {
      {"not an object", [](nlohmann::json& j) { j = 5; }, "scenario",
       "expected object"},
      {"unknown top-level", [](nlohmann::json& j) { j["grids"] = 1; },
       "'grids'", "known fields"},
      {"family", [](nlohmann::json& j) { j["family"] = "lbf"; }, "'family'",
       "\"connector\""},
      {"no config", [](nlohmann::json& j) { j.erase("config"); }, "'config'",
       "missing"},
      {"no state", [](nlohmann::json& j) { j.erase("state"); }, "'state'",
       "missing"},
      {"grid_size type",
       [](nlohmann::json& j) { j["config"]["grid_size"] = "6"; },
       "'config.grid_size'", "integer in [3, 128]"},
      {"grid_size range",
       [](nlohmann::json& j) { j["config"]["grid_size"] = 2; },
       "'config.grid_size'", "integer in [3, 128]"},
      {"num_agents range",
       [](nlohmann::json& j) { j["config"]["num_agents"] = 0; },
       "'config.num_agents'", "[1, 84]"},
      {"too crowded", [](nlohmann::json& j) { j["config"]["num_agents"] = 10; },
       "'config.num_agents'", "4 * num_agents <= grid_size²"},
      {"fov", [](nlohmann::json& j) { j["config"]["fov"] = 0; }, "'config.fov'",
       "[1, 8]"},
      {"time_limit", [](nlohmann::json& j) { j["config"]["time_limit"] = -1; },
       "'config.time_limit'", ">= 1, or 0 for grid_size²"},
      {"reward type",
       [](nlohmann::json& j) { j["config"]["connected_reward"] = true; },
       "'config.connected_reward'", "expected number"},
      {"unknown config", [](nlohmann::json& j) { j["config"]["gridsize"] = 6; },
       "'config.gridsize'", "known fields: grid_size"},
      {"unknown state", [](nlohmann::json& j) { j["state"]["heads"] = 6; },
       "'state.heads'", "known fields: step_count"},
      {"step_count", [](nlohmann::json& j) { j["state"]["step_count"] = 6; },
       "'state.step_count'", "integer in [0, 5]"},
      {"no grid", [](nlohmann::json& j) { j["state"].erase("grid"); },
       "'state.grid'", "missing (expected array of 6 elements)"},
      {"grid rows", [](nlohmann::json& j) { j["state"]["grid"].erase(0); },
       "'state.grid'", "expected array of 6 elements"},
      {"grid row width",
       [](nlohmann::json& j) { j["state"]["grid"][2].push_back(0); },
       "'state.grid[2]'", "expected array of 6 integers"},
      {"grid value", [](nlohmann::json& j) { j["state"]["grid"][0][0] = 10; },
       "'state.grid[0][0]'", "integer in [0, 9]"},
      {"grid value type",
       [](nlohmann::json& j) { j["state"]["grid"][5][5] = 0.5; },
       "'state.grid[5][5]'", "2+3k head"},
      {"agents count", [](nlohmann::json& j) { j["state"]["agents"].erase(2); },
       "'state.agents'", "expected array of 3 elements"},
      {"agent not object",
       [](nlohmann::json& j) { j["state"]["agents"][1] = 3; },
       "'state.agents[1]'", "expected object"},
      {"agent unknown",
       [](nlohmann::json& j) {
         j["state"]["agents"][1]["head"] = {3, 2};
       },
       "'state.agents[1].head'", "known fields: position, target, start"},
      {"agent missing target",
       [](nlohmann::json& j) { j["state"]["agents"][1].erase("target"); },
       "'state.agents[1].target'", "missing (expected array of 2 elements)"},
      {"position out of bounds",
       [](nlohmann::json& j) {
         j["state"]["agents"][0]["position"] = {6, 2};
       },
       "'state.agents[0].position[0]'", "integer in [0, 5]"},
      {"position shape",
       [](nlohmann::json& j) { j["state"]["agents"][0]["position"] = {1}; },
       "'state.agents[0].position'", "expected array of 2 elements"},
      {"start",
       [](nlohmann::json& j) {
         j["state"]["agents"][2]["start"] = {-1, 0};
       },
       "'state.agents[2].start[0]'", "integer in [0, 5]"},
      {"head mismatch",
       [](nlohmann::json& j) {
         j["state"]["agents"][0]["position"] = {1, 3};
       },
       "'state.agents[0].position'", "head value 2"},
      {"two heads", [](nlohmann::json& j) { j["state"]["grid"][5][5] = 5; },
       "'state.agents[1].position'", "head value 5"},
      {"target mismatch",
       [](nlohmann::json& j) {
         j["state"]["agents"][2]["target"] = {2, 2};
       },
       "'state.agents[2].target'", "target value 9"},
      {"connected but target in grid",
       [](nlohmann::json& j) {
         j["state"]["agents"][0]["target"] = {1, 2};
       },
       "'state.agents[0].target'", "no cell with target value 3"},
      {"rng", [](nlohmann::json& j) { j["rng"] = 12; }, "'rng'",
       "expected string"},
      {"rng text", [](nlohmann::json& j) { j["rng"] = "bogus"; }, "'rng'",
       "xoshiro256ss:<64 hex digits>"},
  };
  ConnectorConfig config;
  config.grid_size = 8;
  config.num_agents = 3;
  auto env = std::move(*ConnectorEnv::Create(config));
  const nlohmann::json before = env->ToJson();
  for (const BadCase& c : cases) {
    nlohmann::json scenario = testing::ConftestScenario();
    c.mutate(scenario);
    const absl::Status status = env->FromJson(scenario);
    EXPECT_THAT(status, StatusIs(absl::StatusCode::kInvalidArgument,
                                 ::testing::AllOf(HasSubstr(c.field),
                                                  HasSubstr(c.expected))))
        << c.name;
    EXPECT_EQ(env->ToJson(), before) << c.name << ": env changed on error";
    EXPECT_THAT(ConnectorEnv::CreateFromJson(scenario).status(),
                StatusIs(absl::StatusCode::kInvalidArgument))
        << c.name;
  }
}

TEST(ConnectorConfigTest, CreateRejectsInvalidConfig) {
  ConnectorConfig config;
  config.grid_size = 200;
  EXPECT_THAT(
      ConnectorEnv::Create(config).status(),
      StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("grid_size")));
  EXPECT_THAT(ConnectorConfig::FromJson(nlohmann::json::array()).status(),
              StatusIs(absl::StatusCode::kInvalidArgument,
                       HasSubstr("expected object")));
  ConnectorConfig defaults;
  auto round = ConnectorConfig::FromJson(defaults.ToJson());
  ASSERT_THAT(round.status(), IsOk());
  EXPECT_EQ(round->ToJson(), defaults.ToJson());
  EXPECT_EQ(defaults.EffectiveTimeLimit(), 100);
  EXPECT_EQ(defaults.ObsDim(), 54);
}

TEST(ConnectorRender, ShowsHeadsTargetsTrails) {
  auto env = Load(testing::ConftestScenario());
  const std::string text = env->Render();
  EXPECT_THAT(text,
              HasSubstr("connector 6x6, 3 agents, step 0/5, connected 0/3"));
  EXPECT_THAT(text, HasSubstr("\n.  .  T0 .  .  .\n"));  // row 0
  EXPECT_THAT(text, HasSubstr("\n.  .  H0 =0 =0 .\n"));  // row 1
  EXPECT_THAT(text, HasSubstr("\nT1 .  H1 .  =2 .\n"));  // row 3
  DoStep(*env, {U, L, L});
  EXPECT_THAT(env->Render(), HasSubstr("connected 2/3"));
}

TEST(ConnectorPerf, StepAndObservationsAllocateNothing) {
  ConnectorConfig config;
  config.grid_size = 24;
  config.num_agents = 6;
  auto env = std::move(*ConnectorEnv::Create(config));
  const int n = env->num_agents();
  std::vector<uint8_t> masks(n * kConnectorNumActions);
  std::vector<int32_t> actions(n);
  std::vector<float> rewards(n), obs(n * env->spec().obs_dim);
  Rng rng(1, 2);
  int episodes = 0;
  alloc_test::AllocationCounter counter;
  for (int t = 0; t < 5000; ++t) {
    env->WriteActionMasks(absl::MakeSpan(masks));
    env->WriteObservations(absl::MakeSpan(obs));
    testing::RandomLegalActions(masks, kConnectorNumActions, rng,
                                absl::MakeSpan(actions));
    StepResult result;
    env->Step(actions, absl::MakeSpan(rewards), &result);
    if (result.terminated || result.truncated) {
      env->Reset();
      ++episodes;
    }
  }
  EXPECT_EQ(counter.count(), 0);
  EXPECT_GT(episodes, 10);
}

}  // namespace
}  // namespace mtmarl::envs

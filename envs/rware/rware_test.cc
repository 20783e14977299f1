// File: envs/rware/rware_test.cc
//
// RWARE rules: the upstream golden cases (docs/envs-rware.md, 'Rules'), rule
// tests on hand-placed states, the layout and task table, determinism, JSON
// round trip and errors.
#include <algorithm>
#include <memory>
#include <set>
#include <string>
#include <vector>

#include "common/rng.h"
#include "common/status_matchers.h"
#include "envs/core/vec_env_test_util.h"
#include "envs/rware/rware_env.h"
#include "envs/rware/rware_tasks.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"

namespace mtmarl::envs {
namespace {

using ::mtmarl::testing::IsOk;
using ::mtmarl::testing::StatusIs;
using ::testing::ElementsAre;
using ::testing::ElementsAreArray;
using ::testing::HasSubstr;
using json = nlohmann::json;

// Common setup of the upstream golden tests: 5x10 grid, 8 shelves, 2 agents, Q
// = 4, T = 10.
RwareConfig GoldenConfig() {
  RwareConfig c;
  c.shelf_rows = 1;
  c.shelf_columns = 3;
  c.column_height = 2;
  c.num_agents = 2;
  c.sensor_range = 1;
  c.request_queue_size = 4;
  c.time_limit = 10;
  return c;
}

json GoldenScenario() {
  return json{{"family", "rware"},
              {"config", GoldenConfig().ToJson()},
              {"state",
               {{"step_count", 0},
                {"agents",
                 {{{"pos", {3, 4}}, {"dir", 2}, {"carrying", false}},
                  {{"pos", {1, 7}}, {"dir", 3}, {"carrying", false}}}},
                {"request_queue", {1, 2, 6, 7}}}}};
}

std::unique_ptr<RwareEnv> GoldenEnv(const json& scenario = GoldenScenario()) {
  auto env = RwareEnv::CreateFromJson(scenario);
  EXPECT_THAT(env.status(), IsOk());
  return std::move(env).value();
}

// Scenario with the golden config and agents placed by hand.
json WithAgents(const json& agents) {
  json s = GoldenScenario();
  s["state"]["agents"] = agents;
  return s;
}

json Agent(int x, int y, int dir, bool carrying = false) {
  return json{{"pos", {x, y}}, {"dir", dir}, {"carrying", carrying}};
}

StepResult DoStep(RwareEnv& env, std::vector<int32_t> actions,
                  std::vector<float>* rewards = nullptr) {
  std::vector<float> r(env.num_agents());
  StepResult result;
  env.Step(actions, absl::MakeSpan(r), &result);
  if (rewards) *rewards = r;
  return result;
}

std::vector<float> Obs(const RwareEnv& env, int agent) {
  std::vector<float> all(env.num_agents() * env.spec().obs_dim);
  env.WriteObservations(absl::MakeSpan(all));
  return std::vector<float>(all.begin() + agent * env.spec().obs_dim,
                            all.begin() + (agent + 1) * env.spec().obs_dim);
}

std::vector<uint8_t> Mask(const RwareEnv& env, int agent) {
  std::vector<uint8_t> all(env.num_agents() * kRwareNumActions);
  env.WriteActionMasks(absl::MakeSpan(all));
  return std::vector<uint8_t>(all.begin() + agent * kRwareNumActions,
                              all.begin() + (agent + 1) * kRwareNumActions);
}

// ------------------------------------------------------------ layout --

TEST(RwareLayoutTest, GoldenSetupShelvesAndGoals) {
  auto env = GoldenEnv();
  EXPECT_EQ(env->rows(), 5);
  EXPECT_EQ(env->cols(), 10);
  ASSERT_EQ(env->num_shelves(), 8);
  const std::vector<std::array<int, 2>> expected = {
      {1, 1}, {1, 2}, {1, 7}, {1, 8}, {2, 1}, {2, 2}, {2, 7}, {2, 8}};
  for (int k = 0; k < 8; ++k) {
    EXPECT_EQ(env->slot(k), expected[k]) << "shelf " << k;
    EXPECT_EQ(env->ShelfAt(expected[k][0], expected[k][1]), k);
  }
  EXPECT_EQ(env->goals()[0], (std::array<int, 2>{4, 4}));
  EXPECT_EQ(env->goals()[1], (std::array<int, 2>{4, 5}));
  // Requested flags [0,1,1,0,0,0,1,1] follow the queue [1, 2, 6, 7].
  std::vector<int> flags;
  for (int k = 0; k < 8; ++k) flags.push_back(env->shelf(k).requested);
  EXPECT_THAT(flags, ElementsAre(0, 1, 1, 0, 0, 0, 1, 1));
}

TEST(RwareLayoutTest, PaperSizes) {
  struct Row {
    const char* size;
    int h, w, shelves;
  };
  const Row rows[] = {{"tiny", 11, 10, 32},      {"small", 20, 10, 80},
                      {"medium", 20, 16, 144},   {"large", 29, 16, 224},
                      {"xlarge", 38, 16, 304},   {"giant", 38, 22, 432},
                      {"colossal", 47, 22, 544}, {"titanic", 47, 28, 704}};
  for (const Row& r : rows) {
    const RwareConfig c = RwarePaperConfig(r.size, 4);
    EXPECT_EQ(c.rows(), r.h) << r.size;
    EXPECT_EQ(c.cols(), r.w) << r.size;
    EXPECT_EQ(c.NumShelves(), r.shelves) << r.size;
    EXPECT_EQ(c.ObsDim(), 66);
  }
  RwareConfig c2 = RwarePaperConfig("tiny", 2);
  c2.sensor_range = 2;
  EXPECT_EQ(c2.ObsDim(), 178);
}

TEST(RwareLayoutTest, HighwayRules) {
  auto env = RwareEnv::Create(RwarePaperConfig("small", 2));
  ASSERT_THAT(env.status(), IsOk());
  const RwareEnv& e = **env;
  EXPECT_TRUE(e.IsHighway(5, 3));   // y mod 3 = 0
  EXPECT_TRUE(e.IsHighway(9, 1));   // x mod 9 = 0
  EXPECT_TRUE(e.IsHighway(19, 1));  // delivery row
  EXPECT_TRUE(e.IsHighway(12, 4));  // cleared bottom-middle cluster
  EXPECT_TRUE(e.IsHighway(12, 5));
  EXPECT_FALSE(e.IsHighway(5, 4));  // upper block keeps its middle shelves
  EXPECT_FALSE(e.IsHighway(12, 1));
  EXPECT_FALSE(e.IsHighway(12, 7));
}

TEST(RwareTasksTest, TwentyTasksOfTheScenarioTable) {
  const std::vector<Task> tasks = RwareTasks();
  ASSERT_EQ(tasks.size(), 20u);
  int train = 0;
  for (const Task& t : tasks) {
    train += t.split == Split::kTrain;
    EXPECT_EQ(t.family, "rware");
    EXPECT_EQ(t.name, "rware/" + t.scenario);
    EXPECT_EQ(t.spec.obs_dim, 66);
    EXPECT_EQ(t.spec.num_actions, 5);
    EXPECT_EQ(t.spec.time_limit, 500);
    ASSERT_EQ(t.spec.blocks.size(), 1u);
    EXPECT_EQ(t.spec.blocks[0].name, "features");
    EXPECT_EQ(t.spec.blocks[0].count, 1);
    EXPECT_EQ(t.spec.blocks[0].width, 66);
    EXPECT_EQ(t.value_min, -20.f);
    EXPECT_EQ(t.value_max, 20.f);
    EXPECT_EQ(t.config["request_queue_size"], t.spec.num_agents);
    ASSERT_EQ(t.descriptor.size(), 2u);
    EXPECT_EQ(t.descriptor[1].second, t.spec.num_agents);
    auto env = t.make_env(7, 3);
    EXPECT_EQ(env->spec().num_agents, t.spec.num_agents);
    EXPECT_NE(t.make_expert(), nullptr);
  }
  EXPECT_EQ(train, 8);
  EXPECT_EQ(tasks[0].name, "rware/tiny-2ag");
  EXPECT_EQ(tasks[7].name, "rware/xlarge-8ag");
  EXPECT_EQ(tasks[16].name, "rware/giant-32ag");
  EXPECT_EQ(tasks[16].descriptor[0].second, 432);
  EXPECT_EQ(tasks[19].name, "rware/titanic-32ag");
}

// ------------------------------------------------------------ goldens --

TEST(RwareGoldenTest, Rw1ObservationAfterNoops) {
  auto env = GoldenEnv();
  DoStep(*env, {kRwareNoop, kRwareNoop});
  std::vector<float> a0 = {3, 4, 0, 0, 0, 1, 0, 1};
  a0.resize(66, 0.f);
  EXPECT_THAT(Obs(*env, 0), ElementsAreArray(a0));
  std::vector<float> a1 = {1, 7, 0, 0, 0, 0, 1, 0};
  a1.resize(48, 0.f);
  for (float v : {0, 0, 0, 0, 0, 0, 0, 0, 1, 1, 1, 0, 0, 0, 1, 1, 1, 1})
    a1.push_back(v);
  EXPECT_THAT(Obs(*env, 1), ElementsAreArray(a1));
}

TEST(RwareGoldenTest, Rw4TimeLimitIsLastWithDiscountZero) {
  auto env = GoldenEnv();
  for (int t = 1; t <= 9; ++t) {
    const StepResult r = DoStep(*env, {kRwareNoop, kRwareNoop});
    EXPECT_FALSE(r.terminated || r.truncated) << "step " << t;
    EXPECT_EQ(env->upstream_discount(), 1.f);
  }
  const StepResult r = DoStep(*env, {kRwareNoop, kRwareNoop});
  EXPECT_TRUE(r.truncated);  // docs/envs.md, 'Episode ends': the time limit is
                             // the truncated flag
  EXPECT_FALSE(r.terminated);
  EXPECT_EQ(env->upstream_discount(), 0.f);  // upstream reports a termination
  EXPECT_EQ(env->step_count(), 10);
}

TEST(RwareGoldenTest, Rw5ActionMaskAndNoopConversion) {
  json s = GoldenScenario();
  s["state"]["agents"][1]["dir"] = 1;  // RIGHT
  s["state"]["agents"][1]["carrying"] = true;
  auto env = GoldenEnv(s);
  EXPECT_THAT(Mask(*env, 1), ElementsAre(1, 0, 1, 1, 1));
  EXPECT_THAT(Mask(*env, 0), ElementsAre(1, 1, 1, 1, 1));
  DoStep(*env, {kRwareForward, kRwareForward});
  // A0's FORWARD is kept, A1's becomes a NOOP (and drops: (1,7) is a slot).
  EXPECT_EQ(env->agent(0).x, 4);
  EXPECT_EQ(env->agent(0).y, 4);
  EXPECT_EQ(env->agent(1).x, 1);
  EXPECT_EQ(env->agent(1).y, 7);
  EXPECT_EQ(env->agent(1).carrying, 0);
  EXPECT_EQ(env->ShelfAt(1, 8), 3);
}

TEST(RwareGoldenTest, Rw6TurningAndForwardGeometry) {
  auto env = GoldenEnv();
  std::vector<int> dirs;
  for (int a :
       {kRwareLeft, kRwareLeft, kRwareRight, kRwareRight, kRwareRight}) {
    DoStep(*env, {a, kRwareNoop});
    dirs.push_back(env->agent(0).dir);
  }
  EXPECT_THAT(dirs, ElementsAre(1, 0, 1, 2, 3));
  const std::array<int, 2> expected[4] = {{2, 4}, {3, 5}, {4, 4}, {3, 3}};
  for (int dir = 0; dir < 4; ++dir) {
    json s = GoldenScenario();
    s["state"]["agents"][0]["dir"] = dir;
    auto e = GoldenEnv(s);
    DoStep(*e, {kRwareForward, kRwareNoop});
    EXPECT_EQ(e->agent(0).x, expected[dir][0]) << "dir " << dir;
    EXPECT_EQ(e->agent(0).y, expected[dir][1]) << "dir " << dir;
    EXPECT_EQ(e->agent(0).dir, dir);
  }
}

TEST(RwareGoldenTest, Rw8NoopDropsOnSlotButNotOnHighway) {
  auto env = GoldenEnv();
  DoStep(*env, {kRwareNoop, kRwareToggleLoad});
  EXPECT_EQ(env->agent(1).carrying, 1);
  DoStep(*env, {kRwareNoop, kRwareNoop});
  EXPECT_EQ(env->agent(1).carrying, 0);
  EXPECT_EQ(env->ShelfAt(1, 7), 2);

  auto hw = GoldenEnv();
  DoStep(*hw, {kRwareNoop, kRwareToggleLoad});
  DoStep(*hw, {kRwareNoop,
               kRwareForward});  // facing LEFT: (1,7) -> (1,6), a highway
  ASSERT_EQ(hw->agent(1).y, 6);
  ASSERT_EQ(hw->agent(1).carrying, 1);
  EXPECT_EQ(hw->ShelfAt(1, 6), 2);  // the shelf travels with the agent
  EXPECT_EQ(hw->ShelfAt(1, 7), -1);
  EXPECT_EQ(hw->shelf(2).y, 6);
  DoStep(*hw, {kRwareNoop, kRwareNoop});
  EXPECT_EQ(hw->agent(1).carrying, 1);
  DoStep(*hw, {kRwareNoop,
               kRwareToggleLoad});  // TOGGLE on a highway cannot drop either
  EXPECT_EQ(hw->agent(1).carrying, 1);
}

// ------------------------------------------------------- rule tests --

TEST(RwareRulesTest, TwoAgentsIntoOneCellTerminate) {
  auto env = GoldenEnv(
      WithAgents({Agent(0, 0, kRwareRightDir), Agent(0, 2, kRwareLeftDir)}));
  std::vector<float> rewards;
  const StepResult r = DoStep(*env, {kRwareForward, kRwareForward}, &rewards);
  EXPECT_TRUE(r.terminated);
  EXPECT_FALSE(r.truncated);
  EXPECT_EQ(env->upstream_discount(), 0.f);
  EXPECT_THAT(rewards, ElementsAre(0.f, 0.f));
  // The terminal observation: agent 0's centre holds agent 1 (LEFT), which is
  // written, not skipped, and the last window cell's write index is clamped.
  const std::vector<float> o = Obs(*env, 0);
  EXPECT_THAT(std::vector<float>(o.begin() + 28, o.begin() + 33),
              ElementsAre(1, 0, 0, 0, 1));
  // Terminal until Reset: further steps change nothing and pay nothing.
  const StepResult again =
      DoStep(*env, {kRwareForward, kRwareForward}, &rewards);
  EXPECT_TRUE(again.terminated);
  EXPECT_EQ(env->step_count(), 1);
  env->Reset();
  EXPECT_FALSE(env->terminated());
  EXPECT_EQ(env->step_count(), 0);
}

TEST(RwareRulesTest, SwapTerminates) {
  auto env = GoldenEnv(
      WithAgents({Agent(0, 0, kRwareRightDir), Agent(0, 1, kRwareLeftDir)}));
  EXPECT_TRUE(DoStep(*env, {kRwareForward, kRwareForward}).terminated);
}

TEST(RwareRulesTest, FollowingIsACollisionOnlyWhenTheFollowerHasTheLowerIndex) {
  auto low = GoldenEnv(
      WithAgents({Agent(0, 0, kRwareRightDir), Agent(0, 1, kRwareRightDir)}));
  EXPECT_TRUE(DoStep(*low, {kRwareForward, kRwareForward}).terminated);

  auto high = GoldenEnv(
      WithAgents({Agent(0, 1, kRwareRightDir), Agent(0, 0, kRwareRightDir)}));
  const StepResult r = DoStep(*high, {kRwareForward, kRwareForward});
  EXPECT_FALSE(r.terminated);
  EXPECT_EQ(high->agent(0).y, 2);
  EXPECT_EQ(high->agent(1).y, 1);
  EXPECT_EQ(high->AgentAt(0, 1), 1);
  EXPECT_EQ(high->AgentAt(0, 2), 0);
}

TEST(RwareRulesTest, MovingIntoAStandingAgentTerminates) {
  auto env = GoldenEnv(
      WithAgents({Agent(0, 0, kRwareRightDir), Agent(0, 1, kRwareUp)}));
  EXPECT_TRUE(DoStep(*env, {kRwareForward, kRwareNoop}).terminated);
}

TEST(RwareRulesTest, ForwardIntoTheWallStaysPut) {
  auto env = GoldenEnv(
      WithAgents({Agent(0, 0, kRwareUp), Agent(4, 9, kRwareRightDir)}));
  const StepResult r = DoStep(*env, {kRwareForward, kRwareForward});
  EXPECT_FALSE(r.terminated);
  EXPECT_EQ(env->agent(0).x, 0);
  EXPECT_EQ(env->agent(0).y, 0);
  EXPECT_EQ(env->agent(1).x, 4);
  EXPECT_EQ(env->agent(1).y, 9);
}

TEST(RwareRulesTest, LoadingAndUnloadingLegality) {
  // A0 on a highway without a shelf; A1 on the slot of shelf 2.
  auto env = GoldenEnv();
  DoStep(*env, {kRwareToggleLoad, kRwareToggleLoad});
  EXPECT_EQ(env->agent(0).carrying, 0);  // nothing to load on (3,4)
  EXPECT_EQ(env->agent(1).carrying, 1);
  EXPECT_THAT(Mask(*env, 1),
              ElementsAre(1, 1, 1, 1, 1));  // facing (1,6): a free highway
  DoStep(*env, {kRwareNoop, kRwareRight});  // turning never drops
  EXPECT_EQ(env->agent(1).carrying, 1);
  DoStep(*env,
         {kRwareNoop, kRwareRight});  // now facing RIGHT: (1,8) holds a shelf
  EXPECT_THAT(Mask(*env, 1), ElementsAre(1, 0, 1, 1, 1));
  DoStep(*env, {kRwareNoop,
                kRwareToggleLoad});  // TOGGLE while carrying on a slot drops
  EXPECT_EQ(env->agent(1).carrying, 0);
  EXPECT_EQ(env->ShelfAt(1, 7), 2);
  // An empty-handed agent may drive under shelves.
  EXPECT_THAT(Mask(*env, 1), ElementsAre(1, 1, 1, 1, 1));
  DoStep(*env, {kRwareNoop, kRwareForward});
  EXPECT_EQ(env->agent(1).y, 8);
  EXPECT_EQ(env->ShelfAt(1, 8), 3);
}

TEST(RwareRulesTest, DeliveryPaysEveryAgentAndReplacesTheRequest) {
  std::set<int> drawn;
  for (uint64_t seed = 0; seed < 64; ++seed) {
    // A0 carries requested shelf 1 on the highway just above goal (4,4).
    json s = WithAgents({Agent(3, 4, kRwareDown, true), Agent(0, 9, kRwareUp)});
    s["state"]["shelves"] = json::array();
    const int home[8][2] = {{1, 1}, {1, 2}, {1, 7}, {1, 8},
                            {2, 1}, {2, 2}, {2, 7}, {2, 8}};
    for (int k = 0; k < 8; ++k) {
      s["state"]["shelves"].push_back(
          {{"pos", k == 1 ? json{3, 4} : json{home[k][0], home[k][1]}}});
    }
    auto env = GoldenEnv(s);
    env->Seed(seed, 0);
    std::vector<float> rewards;
    const StepResult r = DoStep(*env, {kRwareForward, kRwareNoop}, &rewards);
    ASSERT_FALSE(r.terminated);
    EXPECT_EQ(r.team_reward, 1.f);
    EXPECT_THAT(rewards, ElementsAre(1.f, 1.f));
    EXPECT_EQ(env->deliveries(), 1);
    EXPECT_EQ(env->episode_info().deliveries, 1);
    const auto q = env->request_queue();
    EXPECT_EQ(q[1], 2);
    EXPECT_EQ(q[2], 6);
    EXPECT_EQ(q[3], 7);
    const int fresh = q[0];
    EXPECT_TRUE(fresh == 0 || fresh == 3 || fresh == 4 || fresh == 5) << fresh;
    drawn.insert(fresh);
    EXPECT_EQ(env->shelf(1).requested, 0);
    EXPECT_EQ(env->shelf(fresh).requested, 1);
    // Standing on the goal with the now unrequested shelf pays nothing more.
    EXPECT_EQ(DoStep(*env, {kRwareNoop, kRwareNoop}).team_reward, 0.f);
  }
  EXPECT_EQ(drawn,
            (std::set<int>{0, 3, 4, 5}));  // uniform over the 4 candidates
}

TEST(RwareRulesTest, UnrequestedShelfOnGoalPaysNothing) {
  json s = WithAgents({Agent(3, 4, kRwareDown, true), Agent(0, 9, kRwareUp)});
  s["state"]["shelves"] = json::array();
  const int home[8][2] = {{1, 1}, {1, 2}, {1, 7}, {1, 8},
                          {2, 1}, {2, 2}, {2, 7}, {2, 8}};
  for (int k = 0; k < 8; ++k) {
    s["state"]["shelves"].push_back(
        {{"pos", k == 0
                     ? json{3, 4}
                     : json{home[k][0], home[k][1]}}});  // shelf 0: unrequested
  }
  auto env = GoldenEnv(s);
  EXPECT_EQ(DoStep(*env, {kRwareForward, kRwareNoop}).team_reward, 0.f);
  EXPECT_EQ(env->ShelfAt(4, 4), 0);
}

TEST(RwareRulesTest, ObservationSkipsSelfAndSeesNeighbours) {
  auto env =
      GoldenEnv(WithAgents({Agent(3, 4, kRwareDown), Agent(3, 5, kRwareUp)}));
  const std::vector<float> o0 = Obs(*env, 0);
  // A1 is window cell 5 of A0 (row-major), i.e. slot 4 once the centre is
  // skipped.
  EXPECT_THAT(std::vector<float>(o0.begin() + 8 + 20, o0.begin() + 8 + 25),
              ElementsAre(1, 1, 0, 0, 0));
  EXPECT_EQ(std::count(o0.begin() + 8, o0.begin() + 48, 1.f), 2);
  const std::vector<float> o1 = Obs(*env, 1);
  // A0 is window cell 3 of A1: slot 3.
  EXPECT_THAT(std::vector<float>(o1.begin() + 8 + 15, o1.begin() + 8 + 20),
              ElementsAre(1, 0, 0, 1, 0));
}

TEST(RwareRulesTest, TimeLimit500Truncates) {
  auto env = RwareEnv::Create(RwarePaperConfig("tiny", 2), 5, 0);
  ASSERT_THAT(env.status(), IsOk());
  for (int t = 1; t < 500; ++t) {
    const StepResult r = DoStep(**env, {kRwareNoop, kRwareNoop});
    ASSERT_FALSE(r.terminated || r.truncated) << t;
  }
  const StepResult r = DoStep(**env, {kRwareNoop, kRwareNoop});
  EXPECT_TRUE(r.truncated);
  EXPECT_FALSE(r.terminated);
}

TEST(RwareRulesTest, GeneratorPlacesDistinctAgentsAndQDistinctRequests) {
  auto env = RwareEnv::Create(RwarePaperConfig("tiny", 16), 11, 2);
  ASSERT_THAT(env.status(), IsOk());
  for (int episode = 0; episode < 50; ++episode) {
    (*env)->Reset();
    std::set<int> cells, queue;
    for (int i = 0; i < 16; ++i) {
      cells.insert((*env)->agent(i).x * 100 + (*env)->agent(i).y);
      EXPECT_EQ((*env)->agent(i).carrying, 0);
    }
    EXPECT_EQ(cells.size(), 16u);
    for (int s : (*env)->request_queue()) queue.insert(s);
    EXPECT_EQ(queue.size(), 16u);
    int requested = 0;
    for (int k = 0; k < (*env)->num_shelves(); ++k)
      requested += (*env)->shelf(k).requested;
    EXPECT_EQ(requested, 16);
    EXPECT_THAT(Mask(**env, 3), ElementsAre(1, 1, 1, 1, 1));
  }
}

// ------------------------------------------------ determinism, JSON --

// Random legal actions from a seeded Rng.
void RandomActions(const RwareEnv& env, Rng& rng,
                   std::vector<int32_t>* actions) {
  for (int i = 0; i < env.num_agents(); ++i) {
    int a;
    do {
      a = static_cast<int>(rng.Below(kRwareNumActions));
    } while (!env.Legal(i, a));
    (*actions)[i] = a;
  }
}

TEST(RwareDeterminismTest, SameSeedSameTrajectoryIncludingResets) {
  const RwareConfig c = RwarePaperConfig("small", 4);
  auto a = RwareEnv::Create(c, 42, 7).value();
  auto b = RwareEnv::Create(c, 42, 7).value();
  auto other = RwareEnv::Create(c, 42, 8).value();
  EXPECT_NE(a->ToJson()["state"], other->ToJson()["state"]);
  Rng ra(1), rb(1);
  std::vector<int32_t> act(4);
  std::vector<float> rew_a(4), rew_b(4);
  int episodes = 0;
  for (int t = 0; t < 3000; ++t) {
    RandomActions(*a, ra, &act);
    StepResult sa, sb;
    a->Step(act, absl::MakeSpan(rew_a), &sa);
    RandomActions(*b, rb, &act);
    b->Step(act, absl::MakeSpan(rew_b), &sb);
    ASSERT_EQ(Obs(*a, 2), Obs(*b, 2));
    ASSERT_EQ(rew_a, rew_b);
    ASSERT_EQ(sa.terminated, sb.terminated);
    ASSERT_EQ(sa.truncated, sb.truncated);
    if (sa.terminated || sa.truncated) {
      a->Reset();
      b->Reset();
      ++episodes;
    }
  }
  EXPECT_GT(episodes, 5);
  EXPECT_EQ(a->ToJson(), b->ToJson());
}

// The observation (docs/envs-rware.md, 'Rules') computed naively from the
// public state accessors.
std::vector<float> ReferenceObs(const RwareEnv& env, int i) {
  std::vector<float> o(66, 0.f);
  const RwareAgent& a = env.agent(i);
  o[0] = a.x;
  o[1] = a.y;
  o[2] = a.carrying;
  o[3 + a.dir] = 1;
  o[7] = env.IsHighway(a.x, a.y);
  int k = 0, w = 0;
  for (int dx = -1; dx <= 1; ++dx) {
    for (int dy = -1; dy <= 1; ++dy, ++w) {
      const int x = a.x + dx, y = a.y + dy;
      const bool in = x >= 0 && x < env.rows() && y >= 0 && y < env.cols();
      const int id = in ? env.AgentAt(x, y) : -1;
      const int sid = in ? env.ShelfAt(x, y) : -1;
      if (sid >= 0) {
        o[48 + 2 * w] = 1;
        o[48 + 2 * w + 1] = env.shelf(sid).requested;
      }
      if (id == i) continue;
      const int slot = std::min(k++, 7);
      for (int f = 0; f < 5; ++f) o[8 + 5 * slot + f] = 0;
      if (id >= 0) {
        o[8 + 5 * slot] = 1;
        o[8 + 5 * slot + 1 + env.agent(id).dir] = 1;
      }
    }
  }
  return o;
}

TEST(RwareObservationTest, MatchesANaiveReferenceOnRandomTrajectories) {
  // Random play on dense maps: many collisions (terminal observations) and
  // some deliveries; every observation row must match the reference.
  for (const char* size : {"tiny", "small"}) {
    auto env = RwareEnv::Create(RwarePaperConfig(size, 8), 21, 0).value();
    Rng rng(4);
    std::vector<int32_t> act(8);
    std::vector<float> rew(8);
    int terminal = 0;
    for (int t = 0; t < 20000; ++t) {
      RandomActions(*env, rng, &act);
      StepResult r;
      env->Step(act, absl::MakeSpan(rew), &r);
      for (int i = 0; i < 8; ++i)
        ASSERT_THAT(Obs(*env, i), ElementsAreArray(ReferenceObs(*env, i)))
            << t << " " << i << "\n"
            << env->Render();
      if (r.terminated || r.truncated) {
        ++terminal;
        env->Reset();
        for (int i = 0; i < 8; ++i)
          ASSERT_EQ(Obs(*env, i), ReferenceObs(*env, i));
      }
    }
    EXPECT_GT(terminal, 100);
  }
}

TEST(RwareJsonTest, RoundTripMidEpisodeReproducesTheFuture) {
  const RwareConfig c = RwarePaperConfig("tiny", 4);
  auto env = RwareEnv::Create(c, 3, 0).value();
  Rng rng(9);
  std::vector<int32_t> act(4);
  std::vector<float> rew(4);
  StepResult r;
  // Drive until somebody carries a shelf (random legal actions, re-seeding on
  // end).
  int carrying_seen = 0;
  for (int t = 0; t < 20000 && carrying_seen == 0; ++t) {
    RandomActions(*env, rng, &act);
    env->Step(act, absl::MakeSpan(rew), &r);
    if (r.terminated || r.truncated) env->Reset();
    for (int i = 0; i < 4; ++i) carrying_seen += env->agent(i).carrying;
  }
  ASSERT_GT(carrying_seen, 0);
  const json scenario = env->ToJson();
  auto copy = RwareEnv::CreateFromJson(json::parse(scenario.dump()));
  ASSERT_THAT(copy.status(), IsOk());
  EXPECT_EQ((*copy)->ToJson(), scenario);
  auto loaded = RwareEnv::Create(c, 999, 1)
                    .value();  // different RNG, overwritten by "rng"
  ASSERT_THAT(loaded->FromJson(scenario), IsOk());
  Rng r1(5), r2(5);
  std::vector<float> rew2(4);
  for (int t = 0; t < 300; ++t) {
    ASSERT_EQ(Obs(*env, 0), Obs(*loaded, 0));
    ASSERT_EQ(Mask(*env, 1), Mask(*loaded, 1));
    RandomActions(*env, r1, &act);
    StepResult s1, s2;
    env->Step(act, absl::MakeSpan(rew), &s1);
    RandomActions(*loaded, r2, &act);
    loaded->Step(act, absl::MakeSpan(rew2), &s2);
    ASSERT_EQ(rew, rew2);
    ASSERT_EQ(s1.terminated, s2.terminated);
    if (s1.terminated || s1.truncated) {
      env->Reset();
      loaded->Reset();
    }
  }
  // Clone is an independent deep copy.
  auto clone = env->Clone();
  EXPECT_EQ(static_cast<RwareEnv&>(*clone).ToJson(), env->ToJson());
}

TEST(RwareJsonTest, BadInputIsInvalidArgumentNamingTheField) {
  auto env = GoldenEnv();
  const json before = env->ToJson();

  json s = GoldenScenario();
  s["state"]["agents"][1]["pos"] = {5, 3};
  EXPECT_THAT(env->FromJson(s),
              StatusIs(absl::StatusCode::kInvalidArgument,
                       AllOf(HasSubstr("state.agents[1].pos"),
                             HasSubstr("row in [0, 4]"),
                             HasSubstr("col in [0, 9]"), HasSubstr("[5,3]"))));

  s = GoldenScenario();
  s["state"]["agents"][0]["speed"] = 3;
  EXPECT_THAT(env->FromJson(s),
              StatusIs(absl::StatusCode::kInvalidArgument,
                       HasSubstr("unknown field 'state.agents[0].speed'")));
  s = GoldenScenario();
  s["colour"] = "red";
  EXPECT_THAT(env->FromJson(s), StatusIs(absl::StatusCode::kInvalidArgument,
                                         HasSubstr("unknown field 'colour'")));

  s = GoldenScenario();
  s["state"]["agents"][0]["carrying"] = "yes";
  EXPECT_THAT(env->FromJson(s),
              StatusIs(absl::StatusCode::kInvalidArgument,
                       AllOf(HasSubstr("state.agents[0].carrying"),
                             HasSubstr("expected boolean"))));

  s = GoldenScenario();
  s["state"]["agents"][0]["dir"] = 4;
  EXPECT_THAT(env->FromJson(s),
              StatusIs(absl::StatusCode::kInvalidArgument,
                       AllOf(HasSubstr("state.agents[0].dir"),
                             HasSubstr("integer in [0, 3]"))));

  s = GoldenScenario();
  s["state"]["request_queue"] = {1, 2, 2, 7};
  EXPECT_THAT(env->FromJson(s), StatusIs(absl::StatusCode::kInvalidArgument,
                                         HasSubstr("state.request_queue[2]")));
  s = GoldenScenario();
  s["state"]["request_queue"] = {1, 2, 6};
  EXPECT_THAT(env->FromJson(s),
              StatusIs(absl::StatusCode::kInvalidArgument,
                       HasSubstr("expected array of 4 elements")));

  s = GoldenScenario();
  s["state"]["step_count"] = 11;
  EXPECT_THAT(env->FromJson(s), StatusIs(absl::StatusCode::kInvalidArgument,
                                         HasSubstr("state.step_count")));

  s = WithAgents({Agent(0, 0, 0), Agent(0, 0, 1)});
  EXPECT_THAT(env->FromJson(s), StatusIs(absl::StatusCode::kInvalidArgument,
                                         HasSubstr("state.agents[1].pos")));
  s = WithAgents({Agent(0, 0, 0, true), Agent(1, 1, 1)});
  EXPECT_THAT(env->FromJson(s),
              StatusIs(absl::StatusCode::kInvalidArgument,
                       HasSubstr("state.agents[0].carrying")));

  s = GoldenScenario();
  s["config"]["num_agents"] = 3;
  EXPECT_THAT(env->FromJson(s), StatusIs(absl::StatusCode::kInvalidArgument,
                                         HasSubstr("field 'config'")));
  s = GoldenScenario();
  s["config"]["shelf_columns"] = 4;
  EXPECT_THAT(
      RwareEnv::CreateFromJson(s).status(),
      StatusIs(absl::StatusCode::kInvalidArgument,
               AllOf(HasSubstr("config.shelf_columns"), HasSubstr("odd"))));
  s = GoldenScenario();
  s["config"]["time_limit"] = "500";
  EXPECT_THAT(
      RwareEnv::CreateFromJson(s).status(),
      StatusIs(absl::StatusCode::kInvalidArgument,
               AllOf(HasSubstr("config.time_limit"), HasSubstr("integer"))));
  s = GoldenScenario();
  s["family"] = "lbf";
  EXPECT_THAT(env->FromJson(s), StatusIs(absl::StatusCode::kInvalidArgument,
                                         HasSubstr("field 'family'")));

  // Every failure left the env unchanged.
  EXPECT_EQ(env->ToJson(), before);
}

TEST(RwareJsonTest, MinimalHandWrittenScenarioOfTheDocs) {
  // docs/scenario-json-rware.md: shelves, deliveries, carrying and rng omitted.
  const json s = json::parse(R"({"family": "rware", "config": {"num_agents": 2},
      "state": {"step_count": 0,
                "agents": [{"pos": [0, 0], "dir": 1}, {"pos": [10, 4], "dir": 0}],
                "request_queue": [3, 17]}})");
  auto env = RwareEnv::CreateFromJson(s);
  ASSERT_THAT(env.status(), IsOk());
  EXPECT_EQ((*env)->num_shelves(), 32);
  EXPECT_EQ((*env)->shelf(3).requested, 1);
  EXPECT_EQ((*env)->shelf(17).requested, 1);
  EXPECT_EQ((*env)->ShelfAt((*env)->slot(17)[0], (*env)->slot(17)[1]), 17);
  EXPECT_TRUE((*env)->IsGoal(10, 4));
  EXPECT_EQ((*env)->AgentAt(10, 4), 1);
}

TEST(RwareRenderTest, ShowsAgentsShelvesAndGoals) {
  auto env = GoldenEnv();
  const std::string text = env->Render();
  std::vector<std::string> lines;
  size_t start = 0;
  for (size_t p = text.find('\n'); p != std::string::npos;
       p = text.find('\n', start)) {
    lines.push_back(text.substr(start, p - start));
    start = p + 1;
  }
  ASSERT_EQ(lines.size(), 7u);  // header + 5 rows + queue
  EXPECT_EQ(lines[4].size(), 20u);
  EXPECT_EQ(lines[4].substr(8, 2), "v.");    // A0 facing DOWN on highway (3,4)
  EXPECT_EQ(lines[5].substr(8, 4), " G G");  // the goals (4,4) and (4,5)
  EXPECT_THAT(lines[2], HasSubstr("<*"));    // A1 on requested shelf 2 at (1,7)
  EXPECT_THAT(lines[6], HasSubstr("queue: 1 2 6 7"));
}

// VecEnv (mixed tasks of the family, 1 and 3 threads, with and without
// buffers_persist) gives bit for bit the rows of raw envs stepped alone and
// padded by FamilyLayout: pins the env's PaddedObservationWriter and the
// direct mask/reward writes to the plain Env interface.
TEST(RwareVecEnvTest, VecEnvRowsEqualRawEnvsSteppedAlone) {
  vec_env_test::ExpectFamilyVecEnvMatchesRawEnvs(RwareTasks(), 520);
}

}  // namespace
}  // namespace mtmarl::envs

// Tests of the Connector expert (docs/envs-connector.md, 'Expert'): plans,
// legality, determinism, strength.
#include "envs/connector/connector_expert.h"

#include <set>
#include <vector>

#include "common/status_matchers.h"
#include "envs/connector/connector_env.h"
#include "envs/connector/connector_test_util.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"

namespace mtmarl::envs {
namespace {

using ::mtmarl::testing::IsOk;

std::unique_ptr<ConnectorEnv> MakeEnv(int g, int n, uint64_t seed) {
  ConnectorConfig config;
  config.grid_size = g;
  config.num_agents = n;
  auto env = ConnectorEnv::Create(config);
  EXPECT_THAT(env.status(), IsOk());
  (*env)->Seed(seed, 0);
  (*env)->Reset();
  return std::move(*env);
}

struct EpisodeStats {
  double team_return = 0;
  int connections = 0;
  int steps = 0;
};

// Runs one episode; `expert` null = uniform random legal actions. With
// `epsilon` > 0 each agent's expert action is replaced by a random legal one
// with that probability. Asserts that every action taken is legal.
EpisodeStats RunEpisode(ConnectorEnv& env, ConnectorExpert* expert, Rng& rng,
                        double epsilon = 0.0,
                        std::vector<int32_t>* trace = nullptr) {
  const int n = env.num_agents();
  std::vector<uint8_t> masks(n * kConnectorNumActions);
  std::vector<int32_t> actions(n), random(n);
  std::vector<float> rewards(n);
  EpisodeStats stats;
  if (expert != nullptr) expert->Reset(env);
  while (true) {
    env.WriteActionMasks(absl::MakeSpan(masks));
    testing::RandomLegalActions(masks, kConnectorNumActions, rng,
                                absl::MakeSpan(random));
    if (expert != nullptr) {
      expert->Act(env, rng, absl::MakeSpan(actions));
      for (int k = 0; k < n; ++k) {
        if (epsilon > 0 && rng.Bernoulli(epsilon)) actions[k] = random[k];
      }
    } else {
      actions = random;
    }
    for (int k = 0; k < n; ++k) {
      EXPECT_TRUE(masks[k * kConnectorNumActions + actions[k]])
          << "illegal action " << actions[k] << " for agent " << k
          << " at step " << env.step_count() << "\n"
          << env.Render();
    }
    if (trace != nullptr)
      trace->insert(trace->end(), actions.begin(), actions.end());
    StepResult result;
    env.Step(actions, absl::MakeSpan(rewards), &result);
    stats.team_return += result.team_reward;
    ++stats.steps;
    if (result.terminated || result.truncated) break;
  }
  stats.connections = env.num_connections();
  return stats;
}

TEST(ConnectorExpertTest, SolvesTheConftestStateOptimally) {
  auto env =
      std::move(*ConnectorEnv::CreateFromJson(testing::ConftestScenario()));
  ConnectorExpert expert;
  Rng rng(0, 0);
  const EpisodeStats stats = RunEpisode(*env, &expert, rng);
  EXPECT_EQ(stats.connections, 3);
  EXPECT_EQ(stats.steps, 2);  // A0 and A2 need 1 move, A1 needs 2
  // Agents: 0.97, (-0.03 + 0.97), 0.97 summed over time, mean over agents.
  EXPECT_NEAR(stats.team_return, (0.97 + 0.94 + 0.97) / 3.0, 1e-5);
}

TEST(ConnectorExpertTest, InitialPlansAreDisjointShortestAroundObstacles) {
  for (uint64_t seed = 0; seed < 20; ++seed) {
    auto env = MakeEnv(18, 4, seed);
    ConnectorExpert expert;
    expert.Reset(*env);
    EXPECT_EQ(expert.num_routed(), 4) << "seed " << seed;
    std::set<int> used;
    for (int k = 0; k < 4; ++k) {
      const std::vector<int> path = expert.PlannedPath(k);
      ASSERT_GE(path.size(), 2u);
      EXPECT_EQ(path.front(), env->head_index(k));
      EXPECT_EQ(path.back(), env->target_index(k));
      const ConnectorEnv::Cell h = env->position(k), t = env->target(k);
      EXPECT_GE(path.size() - 1, static_cast<size_t>(std::abs(h.row - t.row) +
                                                     std::abs(h.col - t.col)));
      for (int cell : path)
        EXPECT_TRUE(used.insert(cell).second) << "paths overlap";
    }
  }
}

TEST(ConnectorExpertTest, DeterministicAndIndependentOfTheActRng) {
  for (uint64_t seed = 0; seed < 5; ++seed) {
    auto a = MakeEnv(21, 5, seed);
    auto b = MakeEnv(21, 5, seed);
    ConnectorExpert ea, eb;
    Rng ra(1, 0), rb(999, 3);
    std::vector<int32_t> ta, tb;
    RunEpisode(*a, &ea, ra, 0.0, &ta);
    RunEpisode(*b, &eb, rb, 0.0, &tb);
    EXPECT_EQ(ta, tb);
  }
}

TEST(ConnectorExpertTest, StaysLegalAndRecoversUnderRandomDeviations) {
  for (double epsilon : {0.1, 0.5}) {
    int connections = 0;
    for (uint64_t seed = 0; seed < 20; ++seed) {
      auto env = MakeEnv(15, 3, 100 + seed);
      ConnectorExpert expert;
      Rng rng(seed, 7);
      connections += RunEpisode(*env, &expert, rng, epsilon).connections;
    }
    EXPECT_GT(connections, 0) << "epsilon " << epsilon;
  }
}

TEST(ConnectorExpertTest, BeatsRandomByAWideMargin) {
  struct Case {
    int g, n;
  };
  for (const Case c : {Case{12, 4}, Case{21, 5}, Case{30, 10}}) {
    double expert_return = 0, random_return = 0;
    int expert_connections = 0;
    const int kEpisodes = 30;
    for (int e = 0; e < kEpisodes; ++e) {
      auto env = MakeEnv(c.g, c.n, 500 + e);
      auto env2 = MakeEnv(c.g, c.n, 500 + e);
      ConnectorExpert expert;
      Rng rng(e, 1);
      const EpisodeStats s = RunEpisode(*env, &expert, rng);
      expert_return += s.team_return / kEpisodes;
      expert_connections += s.connections;
      random_return += RunEpisode(*env2, nullptr, rng).team_return / kEpisodes;
    }
    const double ratio =
        static_cast<double>(expert_connections) / (kEpisodes * c.n);
    EXPECT_GT(ratio, 0.95) << c.g << "x" << c.g << "x" << c.n << "a";
    EXPECT_GT(expert_return, 0.4) << c.g;
    EXPECT_LT(random_return, 0.0) << c.g;
    EXPECT_GT(expert_return, random_return + 0.5) << c.g;
  }
}

TEST(ConnectorExpertTest, UnroutableAgentTrapsItselfSoTheEpisodeEnds) {
  // A1's target (0,4) is walled off by A0's trail; A0 connects in one move.
  // A1 cannot be routed and must end up stuck instead of running to T = 25.
  nlohmann::json scenario = {
      {"family", "connector"},
      {"config", {{"grid_size", 5}, {"num_agents", 2}}},
      {"state",
       {{"grid",
         {{2, 3, 0, 1, 6},
          {0, 0, 0, 1, 1},
          {0, 0, 0, 0, 0},
          {0, 0, 5, 0, 0},
          {0, 0, 0, 0, 0}}},
        {"agents",
         {{{"position", {0, 0}}, {"target", {0, 1}}},
          {{"position", {3, 2}}, {"target", {0, 4}}}}}}}};
  auto env = std::move(*ConnectorEnv::CreateFromJson(scenario));
  ConnectorExpert expert;
  Rng rng(0, 0);
  const EpisodeStats stats = RunEpisode(*env, &expert, rng);
  EXPECT_TRUE(env->connected(0));
  EXPECT_FALSE(env->connected(1));
  EXPECT_TRUE(env->agent_done(1));
  EXPECT_LT(stats.steps, 25);
}

}  // namespace
}  // namespace mtmarl::envs

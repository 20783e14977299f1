// File: envs/rware/rware_expert_test.cc
//
// The RWARE expert (docs/envs-rware.md, 'Expert'): it only takes legal actions,
// never collides on its own, delivers far more than a random policy, is
// deterministic, and mixes with random actions through MakeQualityPolicy.
#include "envs/rware/rware_expert.h"

#include <memory>
#include <vector>

#include "common/rng.h"
#include "common/status_matchers.h"
#include "envs/core/policy.h"
#include "envs/rware/rware_env.h"
#include "envs/rware/rware_tasks.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"

namespace mtmarl::envs {
namespace {

struct EpisodeStats {
  double mean_return = 0;
  int collisions = 0;
  int illegal = 0;
  std::vector<double> returns;
};

EpisodeStats RunEpisodes(const RwareConfig& config, Policy& policy,
                         int episodes, uint64_t seed) {
  EpisodeStats stats;
  auto env = RwareEnv::Create(config, seed, 0).value();
  Rng rng(seed, 1);
  const int n = config.num_agents;
  std::vector<int32_t> actions(n);
  std::vector<float> rewards(n);
  for (int e = 0; e < episodes; ++e) {
    env->Reset();
    policy.Reset(*env);
    double ret = 0;
    StepResult r;
    do {
      policy.Act(*env, rng, absl::MakeSpan(actions));
      for (int i = 0; i < n; ++i) stats.illegal += !env->Legal(i, actions[i]);
      env->Step(actions, absl::MakeSpan(rewards), &r);
      ret += r.team_reward;
    } while (!r.terminated && !r.truncated);
    stats.collisions += r.terminated;
    stats.returns.push_back(ret);
    stats.mean_return += ret / episodes;
  }
  return stats;
}

TEST(RwareExpertTest, ExpertIsLegalCollisionFreeAndBeatsRandom) {
  for (auto [size, agents, min_return] :
       {std::tuple<const char*, int, double>{"tiny", 2, 15.0},
        {"small", 4, 20.0},
        {"tiny", 8, 20.0}}) {
    const RwareConfig config = RwarePaperConfig(size, agents);
    auto expert = MakeRwareExpert();
    const EpisodeStats ex = RunEpisodes(config, *expert, 3, 17);
    auto random = MakeRandomPolicy();
    const EpisodeStats rnd = RunEpisodes(config, *random, 3, 17);
    EXPECT_EQ(ex.illegal, 0) << size << agents;
    EXPECT_EQ(ex.collisions, 0) << size << agents;
    EXPECT_GT(ex.mean_return, min_return) << size << agents;
    EXPECT_LT(rnd.mean_return, 1.0) << size << agents;
    EXPECT_GT(rnd.collisions, 0) << size << agents;
  }
}

TEST(RwareExpertTest, DeterministicGivenTheSeed) {
  const RwareConfig config = RwarePaperConfig("small", 4);
  auto a = MakeRwareExpert();
  auto b = MakeRwareExpert();
  const EpisodeStats ra = RunEpisodes(config, *a, 2, 5);
  const EpisodeStats rb = RunEpisodes(config, *b, 2, 5);
  EXPECT_EQ(ra.returns, rb.returns);
}

TEST(RwareExpertTest, QualityPolicyInterpolates) {
  const RwareConfig config = RwarePaperConfig("tiny", 4);
  auto mixed = MakeQualityPolicy(MakeRwareExpert(), 0.9);
  const EpisodeStats m = RunEpisodes(config, *mixed, 4, 23);
  auto expert = MakeRwareExpert();
  const EpisodeStats ex = RunEpisodes(config, *expert, 4, 23);
  auto random = MakeRandomPolicy();
  const EpisodeStats rnd = RunEpisodes(config, *random, 4, 23);
  EXPECT_EQ(m.illegal, 0);
  EXPECT_GT(m.mean_return, rnd.mean_return);
  EXPECT_LE(m.mean_return, ex.mean_return);
}

TEST(RwareExpertTest, RecoversFromAStateLoadedMidEpisode) {
  // Start from a hand-made state in which agent 0 already carries a requested
  // shelf; the expert must pick up the plan from there.
  const RwareConfig config = RwarePaperConfig("tiny", 2);
  auto env = RwareEnv::Create(config, 1, 0).value();
  nlohmann::json s = env->ToJson();
  const int shelf = env->request_queue()[0];
  const auto slot = env->slot(shelf);
  s["state"]["agents"][0] = {
      {"pos", {slot[0], slot[1]}}, {"dir", 0}, {"carrying", true}};
  if (env->agent(1).x == slot[0] && env->agent(1).y == slot[1]) {
    s["state"]["agents"][1]["pos"] = {0, 0};
  }
  s["state"]["step_count"] = 100;
  ASSERT_THAT(env->FromJson(s), testing::IsOk());
  auto expert = MakeRwareExpert();
  expert->Reset(*env);
  Rng rng(3);
  std::vector<int32_t> actions(2);
  std::vector<float> rewards(2);
  StepResult r;
  double ret = 0;
  do {
    expert->Act(*env, rng, absl::MakeSpan(actions));
    env->Step(actions, absl::MakeSpan(rewards), &r);
    ret += r.team_reward;
  } while (!r.terminated && !r.truncated);
  EXPECT_FALSE(r.terminated);
  EXPECT_GT(ret, 5);
}

}  // namespace
}  // namespace mtmarl::envs

// Tests of the SMAX task table (docs/envs-smax.md, 'Tasks'), of the scripted
// heuristic expert (docs/envs-smax.md, 'Expert') and of the task's expert (the
// rollout planner over it; its own tests are in smax_planner_test.cc): legal,
// deterministic, and far better than random.
#include "envs/smax/smax_tasks.h"

#include <map>
#include <string>
#include <vector>

#include "common/rng.h"
#include "common/status_matchers.h"
#include "envs/core/toy_env_for_test.h"
#include "envs/smax/smax_env.h"
#include "envs/smax/smax_expert.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"

namespace mtmarl::envs {
namespace {

using ::mtmarl::testing::IsOk;

TEST(SmaxTasks, TableMatchesSpec) {
  struct Row {
    Split split;
    int n, m, obs, actions, world;
  };
  const std::map<std::string, Row> expected = {
      {"3m", {Split::kTrain, 3, 3, 75, 8, 72}},
      {"6m", {Split::kTrain, 6, 6, 153, 11, 144}},
      {"5m_vs_6m", {Split::kTrain, 5, 6, 140, 11, 132}},
      {"10m", {Split::kTrain, 10, 10, 257, 15, 240}},
      {"7m_vs_8m", {Split::kTrain, 7, 8, 192, 13, 180}},
      {"4m", {Split::kTest, 4, 4, 101, 9, 96}},
      {"5m", {Split::kTest, 5, 5, 127, 10, 120}},
      {"9m_vs_10m", {Split::kTest, 9, 10, 244, 15, 228}},
      {"8m_vs_9m", {Split::kTest, 8, 9, 218, 14, 204}},
      {"10m_vs_11m", {Split::kTest, 10, 11, 270, 16, 252}},
      {"10m_vs_12m", {Split::kTest, 10, 12, 283, 17, 264}},
      {"13m_vs_15m", {Split::kTest, 13, 15, 361, 20, 336}},
  };
  const std::vector<Task> tasks = SmaxTasks();
  ASSERT_EQ(tasks.size(), 12u);
  int train = 0;
  for (const Task& t : tasks) {
    SCOPED_TRACE(t.name);
    ASSERT_EQ(expected.count(t.scenario), 1u);
    const Row& r = expected.at(t.scenario);
    EXPECT_EQ(t.name, "smax/" + t.scenario);
    EXPECT_EQ(t.family, "smax");
    EXPECT_EQ(t.split, r.split);
    train += t.split == Split::kTrain;
    EXPECT_EQ(t.spec.num_agents, r.n);
    EXPECT_EQ(t.spec.obs_dim, r.obs);
    EXPECT_EQ(t.spec.num_actions, r.actions);
    EXPECT_EQ(t.spec.time_limit, 101);
    EXPECT_FLOAT_EQ(t.value_min, -0.5f);
    EXPECT_FLOAT_EQ(t.value_max, 2.5f);
    ASSERT_EQ(t.descriptor.size(), 2u);
    EXPECT_EQ(t.descriptor[0].first, "allies");
    EXPECT_EQ(t.descriptor[0].second, r.n);
    EXPECT_EQ(t.descriptor[1].first, "enemies");
    EXPECT_EQ(t.descriptor[1].second, r.m);
    EXPECT_EQ(t.config["head_semantics"], false);
    ASSERT_OK_AND_ASSIGN(SmaxConfig c, SmaxConfigFromJson(t.config));
    EXPECT_EQ(c.num_enemies, r.m);
    std::unique_ptr<Env> env = t.make_env(3, 4);
    ASSERT_NE(env, nullptr);
    EXPECT_EQ(env->spec().obs_dim, r.obs);
    EXPECT_EQ(static_cast<SmaxEnv&>(*env).world_state_dim(), r.world);
    EXPECT_EQ(env->step_count(), 0);
    EXPECT_NE(t.make_expert(), nullptr);
  }
  EXPECT_EQ(train, 5);
}

struct Score {
  double mean_return = 0.0;
  double win_rate = 0.0;
  std::vector<double> returns;
};

// policy == nullptr: uniform random legal actions. Checks every expert
// action against the mask.
Score Play(const Task& task, Policy* policy, int episodes) {
  std::unique_ptr<Env> env = task.make_env(77, 0);
  const int n = env->spec().num_agents, a = env->spec().num_actions;
  std::vector<int32_t> act(n);
  std::vector<float> rewards(n);
  std::vector<uint8_t> mask(n * a);
  Rng rng(5, 6);
  Score s;
  for (int ep = 0; ep < episodes; ++ep) {
    env->Seed(77, ep);
    env->Reset();
    if (policy) policy->Reset(*env);
    double ret = 0.0;
    StepResult r;
    do {
      env->WriteActionMasks(absl::MakeSpan(mask));
      if (policy) {
        policy->Act(*env, rng, absl::MakeSpan(act));
        for (int i = 0; i < n; ++i) {
          EXPECT_TRUE(act[i] >= 0 && act[i] < a && mask[i * a + act[i]])
              << task.name << " agent " << i << " action " << act[i];
        }
      } else {
        for (int i = 0; i < n; ++i) {
          int k;
          do {
            k = static_cast<int>(rng.Below(a));
          } while (!mask[i * a + k]);
          act[i] = k;
        }
      }
      env->Step(act, absl::MakeSpan(rewards), &r);
      ret += r.team_reward;
    } while (!r.terminated && !r.truncated);
    s.returns.push_back(ret);
    s.mean_return += ret / episodes;
    s.win_rate += env->episode_info().won ? 1.0 / episodes : 0.0;
  }
  return s;
}

const Task& Find(const std::string& scenario) {
  static const std::vector<Task>* tasks = new std::vector<Task>(SmaxTasks());
  for (const Task& t : *tasks) {
    if (t.scenario == scenario) return t;
  }
  ADD_FAILURE() << scenario;
  return tasks->front();
}

// The task's expert (the planner) and the plain heuristic both beat random
// by far on every task (12 episodes each: the planner costs ~1-10 ms a step).
TEST(SmaxExpert, BeatsRandomOnEveryTask) {
  for (const Task& t : SmaxTasks()) {
    auto expert = t.make_expert();
    auto heuristic = MakeSmaxExpert();
    const Score e = Play(t, expert.get(), 12);
    const Score h = Play(t, heuristic.get(), 12);
    const Score r = Play(t, nullptr, 12);
    EXPECT_GT(e.mean_return, r.mean_return + 0.3) << t.name;
    EXPECT_GT(h.mean_return, r.mean_return + 0.3) << t.name;
    EXPECT_EQ(r.win_rate, 0.0) << t.name;
  }
}

TEST(SmaxExpert, WinsMostSymmetricBattles) {
  for (const char* name : {"3m", "5m", "10m"}) {
    auto heuristic = MakeSmaxExpert();
    const Score h = Play(Find(name), heuristic.get(), 40);
    EXPECT_GE(h.win_rate, 0.7) << name;
    EXPECT_GE(h.mean_return, 1.6) << name;
    auto expert = Find(name).make_expert();
    const Score e = Play(Find(name), expert.get(), 16);
    EXPECT_GE(e.win_rate, 0.85) << name;
    EXPECT_GE(e.mean_return, 1.8) << name;
  }
}

TEST(SmaxExpert, WinsSomeOutnumberedBattles) {
  auto heuristic = MakeSmaxExpert();
  const Score h = Play(Find("10m_vs_11m"), heuristic.get(), 40);
  EXPECT_GE(h.win_rate, 0.3);
  EXPECT_GE(h.mean_return, 1.2);
  // The planner (docs/envs-smax.md, 'Expert': band for N vs N+1: about 40-80%).
  auto expert = Find("10m_vs_11m").make_expert();
  const Score e = Play(Find("10m_vs_11m"), expert.get(), 16);
  EXPECT_GE(e.win_rate, 0.5);
  EXPECT_GE(e.mean_return, 1.4);
}

TEST(SmaxExpert, Deterministic) {
  const Task& t = Find("7m_vs_8m");
  auto a = t.make_expert(), b = t.make_expert();
  EXPECT_EQ(Play(t, a.get(), 4).returns, Play(t, b.get(), 4).returns);
  auto c = MakeSmaxExpert(), d = MakeSmaxExpert();
  EXPECT_EQ(Play(t, c.get(), 8).returns, Play(t, d.get(), 8).returns);
}

// Any other Env: the expert cannot read it and answers stop (always legal).
TEST(SmaxExpert, StopsWhenNotSmax) {
  toy::ToyEnv env(/*n=*/2, /*a=*/6, /*time_limit=*/10);
  auto expert = MakeSmaxExpert();
  Rng rng(1, 1);
  std::vector<int32_t> act(2, -1);
  expert->Act(env, rng, absl::MakeSpan(act));
  EXPECT_THAT(act, ::testing::Each(kSmaxStopAction));
}

TEST(SmaxExpert, HoldsAndGathersBeforeContact) {
  // Teams start 16 apart (beyond sight 9): no ally of the heuristic attacks
  // or advances; an ally only moves toward the allies' centroid.
  const Task& t = Find("10m");
  for (uint64_t seed = 0; seed < 5; ++seed) {
    std::unique_ptr<Env> env = t.make_env(seed, 0);
    const auto& s = static_cast<const SmaxEnv&>(*env);
    auto expert = MakeSmaxExpert();
    Rng rng(1, 1);
    std::vector<int32_t> act(10);
    expert->Act(*env, rng, absl::MakeSpan(act));
    float cx = 0.f;
    for (int a = 0; a < 10; ++a) cx += s.x(a) / 10.f;
    for (int a = 0; a < 10; ++a) {
      EXPECT_LE(act[a], kSmaxStopAction);
      if (act[a] == 1) {
        EXPECT_LT(s.x(a), cx);  // +x only from the west side
      }
      if (act[a] == 3) {
        EXPECT_GT(s.x(a), cx);
      }
    }
  }
}

}  // namespace
}  // namespace mtmarl::envs

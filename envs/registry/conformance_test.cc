// The generic conformance suite: every registered task (whatever family has
// landed) must satisfy the Env contract of envs/core/env.h. Families get these
// checks for free by appearing in the registry.
#include <algorithm>
#include <cmath>
#include <string>
#include <vector>

#include "absl/strings/str_split.h"
#include "common/rng.h"
#include "common/status_matchers.h"
#include "envs/core/canvas.h"
#include "envs/core/family_layout.h"
#include "envs/core/vec_env.h"
#include "envs/registry/registry.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"

namespace mtmarl::envs {
namespace {

using ::mtmarl::testing::IsOk;

// One observed step of an env: everything a trajectory comparison needs.
struct Frame {
  std::vector<float> obs;
  std::vector<uint8_t> masks;
  std::vector<float> rewards;
  float team = 0.f;
  bool terminated = false, truncated = false;
  int step_count = 0;
  bool operator==(const Frame& o) const {
    // Bitwise on floats (memcmp semantics via ==, no NaNs allowed anyway).
    return obs == o.obs && masks == o.masks && rewards == o.rewards &&
           team == o.team && terminated == o.terminated &&
           truncated == o.truncated && step_count == o.step_count;
  }
};

class ConformanceTest : public ::testing::TestWithParam<std::string> {
 protected:
  void SetUp() override {
    auto t = FindTask(GetParam());
    ASSERT_TRUE(t.ok()) << t.status();
    task_ = *t;
    spec_ = task_->spec;
  }

  Frame Observe(const Env& env) const {
    Frame f;
    f.obs.resize(static_cast<size_t>(spec_.num_agents) * spec_.obs_dim);
    f.masks.resize(static_cast<size_t>(spec_.num_agents) * spec_.num_actions);
    env.WriteObservations(absl::MakeSpan(f.obs));
    env.WriteActionMasks(absl::MakeSpan(f.masks));
    f.step_count = env.step_count();
    return f;
  }

  // Steps env with `actions`, returns the observed frame after the step.
  Frame StepAndObserve(Env& env, const std::vector<int32_t>& actions) const {
    std::vector<float> rewards(spec_.num_agents, -12345.f);
    StepResult r;
    env.Step(actions, absl::MakeSpan(rewards), &r);
    Frame f = Observe(env);
    f.rewards = rewards;
    f.team = r.team_reward;
    f.terminated = r.terminated;
    f.truncated = r.truncated;
    return f;
  }

  // Random legal actions drawn from rng (uses the env's own mask).
  std::vector<int32_t> RandomActions(const Env& env, Rng& rng) const {
    Frame f = Observe(env);
    std::vector<int32_t> actions(spec_.num_agents);
    for (int i = 0; i < spec_.num_agents; ++i) {
      std::vector<int> legal;
      for (int a = 0; a < spec_.num_actions; ++a) {
        if (f.masks[i * spec_.num_actions + a]) legal.push_back(a);
      }
      actions[i] = legal.empty() ? 0 : legal[rng.Below(legal.size())];
    }
    return actions;
  }

  // Mean episode return of a policy over `episodes` episodes.
  double MeanReturn(Policy& policy, int episodes, uint64_t seed) const {
    auto env = task_->make_env(seed, 0);
    Rng rng(seed, 99);
    std::vector<int32_t> actions(spec_.num_agents);
    std::vector<float> rewards(spec_.num_agents);
    double total = 0.0;
    for (int e = 0; e < episodes; ++e) {
      if (e > 0) env->Reset();
      policy.Reset(*env);
      StepResult r;
      int steps = 0;
      do {
        policy.Act(*env, rng, absl::MakeSpan(actions));
        env->Step(actions, absl::MakeSpan(rewards), &r);
        total += r.team_reward;
        ++steps;
      } while (!r.terminated && !r.truncated && steps <= spec_.time_limit + 1);
      EXPECT_TRUE(r.terminated || r.truncated) << "episode did not end";
    }
    return total / episodes;
  }

  const Task* task_ = nullptr;
  EnvSpec spec_;
};

TEST_P(ConformanceTest, SpecMatchesTaskAndEnv) {
  auto env = task_->make_env(1, 0);
  ASSERT_NE(env, nullptr);
  const EnvSpec& s = env->spec();
  EXPECT_EQ(s.family, task_->family);
  EXPECT_EQ(s.num_agents, spec_.num_agents);
  EXPECT_EQ(s.obs_dim, spec_.obs_dim);
  EXPECT_EQ(s.num_actions, spec_.num_actions);
  EXPECT_EQ(s.time_limit, spec_.time_limit);
  EXPECT_GE(s.num_agents, 1);
  EXPECT_GE(s.num_actions, 1);
  EXPECT_GE(s.time_limit, 1);
  int covered = 0;
  for (const ObsBlock& b : s.blocks) {
    EXPECT_EQ(static_cast<int>(b.pad.size()), b.width) << b.name;
    covered += b.count * b.width;
  }
  EXPECT_EQ(covered, s.obs_dim) << "ObsBlocks must cover the observation";
  EXPECT_EQ(env->step_count(), 0);
  EXPECT_FALSE(env->Render().empty());
  Canvas canvas;
  if (env->DrawFrame(&canvas)) {
    EXPECT_GT(canvas.width(), 0);
    EXPECT_GT(canvas.height(), 0);
  }
  // The family's layout accepts the task.
  std::vector<const Task*> family = TasksOf(task_->family);
  EXPECT_THAT(FamilyLayout::Create(family, true), IsOk());
}

TEST_P(ConformanceTest, RolloutObservationsMasksRewardsAndEnds) {
  auto env = task_->make_env(2, 3);
  Rng rng(4);
  int episodes = 0, steps_in_episode = 0;
  for (int step = 0; step < 3 * (spec_.time_limit + 1) && episodes < 3;
       ++step) {
    Frame before = Observe(*env);
    for (float v : before.obs) ASSERT_TRUE(std::isfinite(v)) << "step " << step;
    for (int i = 0; i < spec_.num_agents; ++i) {
      int legal = 0;
      for (int a = 0; a < spec_.num_actions; ++a) {
        const uint8_t m = before.masks[i * spec_.num_actions + a];
        ASSERT_TRUE(m == 0 || m == 1);
        legal += m;
      }
      ASSERT_GE(legal, 1) << "agent " << i << " has no legal action at step "
                          << step;
    }
    Frame after = StepAndObserve(*env, RandomActions(*env, rng));
    ++steps_in_episode;
    float sum = 0.f;
    for (float r : after.rewards) {
      ASSERT_TRUE(std::isfinite(r));
      ASSERT_NE(r, -12345.f) << "reward not written";
      sum += r;
    }
    ASSERT_TRUE(std::isfinite(after.team));
    ASSERT_FALSE(after.terminated && after.truncated);
    if (after.truncated) {
      ASSERT_GE(env->step_count(), spec_.time_limit);
    }
    ASSERT_LE(steps_in_episode, spec_.time_limit + 1)
        << "episode outlived the time limit";
    if (after.terminated || after.truncated) {
      // Stays terminal until Reset.
      Frame again = StepAndObserve(*env, RandomActions(*env, rng));
      EXPECT_TRUE(again.terminated || again.truncated);
      env->Reset();
      EXPECT_EQ(env->step_count(), 0);
      ++episodes;
      steps_in_episode = 0;
    }
  }
  EXPECT_GE(episodes, 1) << "no episode ended within 3 time limits";
}

TEST_P(ConformanceTest, SameSeedAndActionsGiveIdenticalTrajectories) {
  auto a = task_->make_env(11, 5);
  auto b = task_->make_env(11, 5);
  Rng ra(3), rb(3);
  ASSERT_TRUE(Observe(*a) == Observe(*b));
  for (int step = 0; step < 2 * spec_.time_limit + 2; ++step) {
    const std::vector<int32_t> act = RandomActions(*a, ra);
    ASSERT_EQ(act, RandomActions(*b, rb));
    Frame fa = StepAndObserve(*a, act), fb = StepAndObserve(*b, act);
    ASSERT_TRUE(fa == fb) << "diverged at step " << step;
    if (fa.terminated || fa.truncated) {
      a->Reset();
      b->Reset();
      ASSERT_TRUE(Observe(*a) == Observe(*b))
          << "reset diverged at step " << step;
    }
  }
  // Seeds matter: some other seed gives a different first state.
  bool differs = false;
  const Frame first = Observe(*task_->make_env(11, 5));
  for (uint64_t s = 100; s < 108 && !differs; ++s) {
    differs = !(Observe(*task_->make_env(s, 5)) == first);
  }
  EXPECT_TRUE(differs) << "8 other seeds all gave the same initial state";
}

TEST_P(ConformanceTest, CloneIsEquivalentAndIndependent) {
  auto env = task_->make_env(21, 0);
  Rng rng(22);
  for (int k = 0; k < 7; ++k) {
    Frame f = StepAndObserve(*env, RandomActions(*env, rng));
    if (f.terminated || f.truncated) env->Reset();
  }
  std::unique_ptr<Env> clone = env->Clone();
  ASSERT_TRUE(Observe(*clone) == Observe(*env));
  const nlohmann::json snapshot = env->ToJson();
  // Stepping the clone leaves the original untouched.
  {
    Rng other(5);
    for (int k = 0; k < 5; ++k) {
      Frame f = StepAndObserve(*clone, RandomActions(*clone, other));
      if (f.terminated || f.truncated) clone->Reset();
    }
  }
  EXPECT_EQ(env->ToJson(), snapshot);
  clone = env->Clone();
  for (int k = 0; k < spec_.time_limit + 2; ++k) {
    const std::vector<int32_t> act = RandomActions(*env, rng);
    Frame a = StepAndObserve(*env, act), b = StepAndObserve(*clone, act);
    ASSERT_TRUE(a == b) << "clone diverged at step " << k;
    if (a.terminated || a.truncated) {
      env->Reset();
      clone->Reset();
      ASSERT_TRUE(Observe(*env) == Observe(*clone)) << "clone reset diverged";
    }
  }
}

TEST_P(ConformanceTest, ScenarioJsonRoundTrip) {
  auto env = task_->make_env(31, 0);
  Rng rng(32);
  for (int probe = 0; probe < 4; ++probe) {
    for (int k = 0; k < 3 + probe * 4; ++k) {
      Frame f = StepAndObserve(*env, RandomActions(*env, rng));
      if (f.terminated || f.truncated) env->Reset();
    }
    const nlohmann::json j = env->ToJson();
    ASSERT_TRUE(j.is_object());
    EXPECT_EQ(j.value("family", ""), task_->family);
    EXPECT_TRUE(j.contains("config") && j.contains("state"))
        << "scenario JSON must have family/config/state "
           "(docs/scenario-json.md)";
    auto loaded = task_->make_env(999, 7);  // a different state, overwritten
    ASSERT_THAT(loaded->FromJson(j), IsOk());
    ASSERT_EQ(loaded->ToJson(), j)
        << "ToJson -> FromJson -> ToJson changed the scenario";
    ASSERT_TRUE(Observe(*loaded) == Observe(*env));
    // Both copies step identically to the end of the episode.
    std::unique_ptr<Env> twin = env->Clone();
    Rng r2 = rng;
    for (int k = 0; k < spec_.time_limit + 1; ++k) {
      const std::vector<int32_t> act = RandomActions(*twin, r2);
      Frame a = StepAndObserve(*twin, act), b = StepAndObserve(*loaded, act);
      ASSERT_TRUE(a == b) << "loaded scenario diverged at step " << k;
      if (a.terminated || a.truncated) break;
    }
  }
  // Malformed input is rejected without changing the env.
  const nlohmann::json before = env->ToJson();
  EXPECT_FALSE(env->FromJson(nlohmann::json::array()).ok());
  nlohmann::json wrong = before;
  wrong["family"] = "no-such-family";
  EXPECT_FALSE(env->FromJson(wrong).ok());
  nlohmann::json extra = before;
  extra["state"]["no_such_field"] = 1;
  EXPECT_FALSE(env->FromJson(extra).ok());
  EXPECT_EQ(env->ToJson(), before);
}

TEST_P(ConformanceTest, AutoResetThroughVecEnv) {
  std::vector<const Task*> family = TasksOf(task_->family);
  ASSERT_OK_AND_ASSIGN(FamilyLayout layout, FamilyLayout::Create(family, true));
  const int batch = 3;
  VecEnvConfig config;
  config.seed = 41;
  config.num_threads = 2;
  ASSERT_OK_AND_ASSIGN(auto vec,
                       VecEnv::Create(layout, {task_, task_, task_}, config));
  const int n = layout.max_agents(), w = layout.obs_width(),
            a_max = layout.max_actions();
  std::vector<float> obs(batch * n * w), rewards(batch * n), team(batch);
  std::vector<uint8_t> masks(batch * n * a_max), term(batch), trunc(batch);
  VecStepBuffers out{absl::MakeSpan(obs),     absl::MakeSpan(masks),
                     absl::MakeSpan(rewards), absl::MakeSpan(team),
                     absl::MakeSpan(term),    absl::MakeSpan(trunc)};
  vec->ResetAll(out);
  Rng rng(42);
  std::vector<int32_t> actions(batch * n);
  std::vector<int> length(batch, 0);
  for (int step = 0; step < 2 * (spec_.time_limit + 1); ++step) {
    for (int k = 0; k < batch * n; ++k) {
      std::vector<int> legal;
      for (int a = 0; a < a_max; ++a) {
        if (masks[k * a_max + a]) legal.push_back(a);
      }
      ASSERT_FALSE(legal.empty());
      actions[k] = legal[rng.Below(legal.size())];
    }
    vec->Step(actions, out);
    for (int b = 0; b < batch; ++b) {
      ++length[b];
      ASSERT_TRUE(std::isfinite(team[b]));
      if (term[b] || trunc[b]) {
        EXPECT_EQ(vec->env(b).step_count(), 0) << "not auto-reset";
        EXPECT_EQ(vec->last_episode_length(b), length[b]);
        length[b] = 0;
      }
      ASSERT_LE(length[b], spec_.time_limit + 1);
    }
  }
  for (int b = 0; b < batch; ++b) EXPECT_GE(vec->episodes_finished(b), 1);
}

TEST_P(ConformanceTest, ExpertBeatsRandom) {
  auto expert = task_->make_expert();
  ASSERT_NE(expert, nullptr);
  auto random = MakeRandomPolicy();
  // Expert actions are legal.
  {
    auto env = task_->make_env(51, 0);
    expert->Reset(*env);
    Rng rng(52);
    std::vector<int32_t> actions(spec_.num_agents);
    for (int step = 0; step < 50; ++step) {
      Frame f = Observe(*env);
      expert->Act(*env, rng, absl::MakeSpan(actions));
      for (int i = 0; i < spec_.num_agents; ++i) {
        ASSERT_TRUE(actions[i] >= 0 && actions[i] < spec_.num_actions);
        ASSERT_TRUE(f.masks[i * spec_.num_actions + actions[i]])
            << "expert chose illegal action " << actions[i] << " for agent "
            << i;
      }
      Frame after = StepAndObserve(*env, actions);
      if (after.terminated || after.truncated) {
        env->Reset();
        expert->Reset(*env);
      }
    }
  }
  // A modest number of episodes: 8, fewer for long, many-agent tasks (about
  // 20k agent-steps per policy), at least 3.
  const int episodes = std::clamp(
      20000 / std::max(1, spec_.time_limit * spec_.num_agents), 3, 8);
  const double e = MeanReturn(*expert, episodes, 61);
  const double r = MeanReturn(*random, episodes, 61);
  RecordProperty("expert_mean_return", std::to_string(e));
  RecordProperty("random_mean_return", std::to_string(r));
  EXPECT_GE(e, r) << "expert " << e << " vs random " << r;
}

std::vector<std::string> TaskNames() {
  std::vector<std::string> names;
  for (const Task& t : AllTasks()) names.push_back(t.name);
  return names;
}

std::string TestName(const ::testing::TestParamInfo<std::string>& info) {
  std::string s = info.param;
  for (char& c : s) {
    if (!std::isalnum(static_cast<unsigned char>(c))) c = '_';
  }
  return s;
}

// The suite is instantiated over the registry; a build without any family
// (MTMARL_BUILT_FAMILIES, from CMake) has no cases, but a build with families
// whose registry lacks them fails here instead of passing with fewer cases.
TEST(ConformanceCoverage, EveryBuiltFamilyHasCases) {
  const std::vector<std::string> built =
      absl::StrSplit(MTMARL_BUILT_FAMILIES, ',', absl::SkipEmpty());
  for (const std::string& f : built) {
    EXPECT_FALSE(TasksOf(f).empty())
        << "this build has the " << f << " family but the conformance suite "
        << "has no task of it";
  }
  EXPECT_EQ(TaskNames().empty(), built.empty());
}

GTEST_ALLOW_UNINSTANTIATED_PARAMETERIZED_TEST(ConformanceTest);
INSTANTIATE_TEST_SUITE_P(AllTasks, ConformanceTest,
                         ::testing::ValuesIn(TaskNames()), TestName);

}  // namespace
}  // namespace mtmarl::envs

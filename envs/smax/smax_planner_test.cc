// Tests of the SMAX rollout planner (smax_planner.h): legal, deterministic,
// leaves the env untouched, never loses value with the exact model, and
// beats the plain heuristic expert on a fixed set of 5m_vs_6m episodes.
#include "envs/smax/smax_planner.h"

#include <memory>
#include <string>
#include <vector>

#include "common/rng.h"
#include "common/status_matchers.h"
#include "envs/core/alloc_counter_for_test.h"
#include "envs/core/policy.h"
#include "envs/core/toy_env_for_test.h"
#include "envs/smax/smax_env.h"
#include "envs/smax/smax_expert.h"
#include "envs/smax/smax_tasks.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"

namespace mtmarl::envs {
namespace {

using ::mtmarl::testing::StatusIs;

const Task& Find(const std::string& scenario) {
  static const std::vector<Task>* tasks = new std::vector<Task>(SmaxTasks());
  for (const Task& t : *tasks) {
    if (t.scenario == scenario) return t;
  }
  ADD_FAILURE() << scenario;
  return tasks->front();
}

std::unique_ptr<SmaxPlanner> Planner(const SmaxPlannerConfig& config = {}) {
  auto made = SmaxPlanner::Create(config);
  EXPECT_TRUE(made.ok()) << made.status();
  return std::move(made).value();
}

struct Episode {
  double ret = 0.0;
  bool won = false;
  std::vector<int32_t> actions;  // every step's joint action, concatenated
};

// Plays one episode (env seeded (seed, ep)); checks every action against the
// mask.
Episode Play(const Task& task, Policy& policy, uint64_t seed, uint64_t ep,
             uint64_t rng_stream = 9) {
  std::unique_ptr<Env> env = task.make_env(seed, ep);
  policy.Reset(*env);
  const int n = env->spec().num_agents, a = env->spec().num_actions;
  std::vector<int32_t> act(n);
  std::vector<float> rewards(n);
  std::vector<uint8_t> mask(n * a);
  Rng rng(seed, rng_stream);
  Episode out;
  StepResult r;
  do {
    env->WriteActionMasks(absl::MakeSpan(mask));
    policy.Act(*env, rng, absl::MakeSpan(act));
    for (int i = 0; i < n; ++i) {
      EXPECT_TRUE(act[i] >= 0 && act[i] < a && mask[i * a + act[i]])
          << task.name << " step " << env->step_count() << " agent " << i
          << " action " << act[i];
    }
    out.actions.insert(out.actions.end(), act.begin(), act.end());
    env->Step(act, absl::MakeSpan(rewards), &r);
    out.ret += r.team_reward;
  } while (!r.terminated && !r.truncated);
  out.won = env->episode_info().won;
  return out;
}

TEST(SmaxPlanner, RejectsBadConfig) {
  SmaxPlannerConfig c;
  c.num_candidates = 0;
  EXPECT_THAT(SmaxPlanner::Create(c).status(),
              StatusIs(absl::StatusCode::kInvalidArgument,
                       ::testing::HasSubstr("num_candidates")));
  c = {};
  c.horizon = -1;
  EXPECT_THAT(SmaxPlanner::Create(c).status(),
              StatusIs(absl::StatusCode::kInvalidArgument,
                       ::testing::HasSubstr("horizon")));
  c = {};
  c.exact_model = false;
  c.samples = 0;
  EXPECT_THAT(SmaxPlanner::Create(c).status(),
              StatusIs(absl::StatusCode::kInvalidArgument,
                       ::testing::HasSubstr("samples")));
  c = {};
  c.sample_budget = -1;
  EXPECT_THAT(SmaxPlanner::Create(c).status(),
              StatusIs(absl::StatusCode::kInvalidArgument,
                       ::testing::HasSubstr("sample_budget")));
  c = {};
  c.num_candidates = 3;
  auto p = Planner(c);
  EXPECT_EQ(p->num_candidates(), 3);
  EXPECT_EQ(Planner()->num_candidates(),
            static_cast<int>(SmaxPlannerCandidates({}).size()));
}

TEST(SmaxPlanner, SamplesFollowTheBudget) {
  auto p = Planner();  // samples 3, sample_budget 40
  EXPECT_EQ(p->SamplesFor(5), 8);
  EXPECT_EQ(p->SamplesFor(10), 4);
  EXPECT_EQ(p->SamplesFor(13), 3);
  SmaxPlannerConfig c;
  c.sample_budget = 0;
  c.samples = 2;
  EXPECT_EQ(Planner(c)->SamplesFor(5), 2);
  c.exact_model = true;
  EXPECT_EQ(Planner(c)->SamplesFor(5), 1);
}

TEST(SmaxPlanner, CandidateZeroIsTheBaseExpert) {
  SmaxExpertConfig base;
  base.retreat_health = 18.f;
  const std::vector<SmaxExpertConfig> c = SmaxPlannerCandidates(base);
  ASSERT_GE(c.size(), 2u);
  EXPECT_EQ(c[0].retreat_health, 18.f);
  EXPECT_EQ(c[0].advance, base.advance);
  EXPECT_EQ(c[0].target_rule, base.target_rule);
}

// With one candidate and no refinement there is nothing to choose: the
// planner plays exactly the heuristic's actions.
TEST(SmaxPlanner, SingleCandidateWithoutRefinementIsTheHeuristic) {
  SmaxPlannerConfig c;
  c.num_candidates = 1;
  c.refine_agents = false;
  const Task& t = Find("5m_vs_6m");
  for (uint64_t ep = 0; ep < 3; ++ep) {
    auto planner = Planner(c);
    auto heuristic = MakeSmaxExpert();
    EXPECT_EQ(Play(t, *planner, 21, ep).actions,
              Play(t, *heuristic, 21, ep).actions)
        << "episode " << ep;
  }
}

SmaxPlannerConfig Exact() {
  SmaxPlannerConfig c;
  c.exact_model = true;
  c.horizon = 0;
  c.discount = 1.0;
  return c;
}

TEST(SmaxPlanner, DeterministicGivenTheSeed) {
  const Task& t = Find("5m_vs_6m");
  for (const SmaxPlannerConfig& c : {SmaxPlannerConfig{}, Exact()}) {
    for (uint64_t ep = 0; ep < 2; ++ep) {
      auto a = Planner(c), b = Planner(c);
      const Episode ea = Play(t, *a, 5, ep), eb = Play(t, *b, 5, ep);
      EXPECT_EQ(ea.actions, eb.actions) << "episode " << ep;
      EXPECT_EQ(ea.ret, eb.ret);
    }
  }
  // The exact model draws nothing from the policy Rng: another stream gives
  // the same actions.
  auto a = Planner(Exact()), b = Planner(Exact());
  EXPECT_EQ(Play(t, *a, 5, 0, /*rng_stream=*/1).actions,
            Play(t, *b, 5, 0, /*rng_stream=*/2).actions);
}

TEST(SmaxPlanner, LeavesTheEnvUntouched) {
  const Task& t = Find("7m_vs_8m");
  std::unique_ptr<Env> env = t.make_env(3, 1);
  auto planner = Planner();
  std::vector<int32_t> act(7), rewards_act(7);
  std::vector<float> rewards(7);
  Rng rng(1, 2);
  StepResult r;
  do {
    const nlohmann::json before = env->ToJson();
    auto twin = env->Clone();
    planner->Act(*env, rng, absl::MakeSpan(act));
    EXPECT_EQ(env->ToJson(), before);
    // The RNG state too: the twin (cloned before planning) steps identically.
    std::vector<float> twin_rewards(7);
    StepResult tr;
    twin->Step(act, absl::MakeSpan(twin_rewards), &tr);
    env->Step(act, absl::MakeSpan(rewards), &r);
    EXPECT_EQ(env->ToJson(), twin->ToJson());
    EXPECT_EQ(rewards, twin_rewards);
  } while (!r.terminated && !r.truncated);
}

TEST(SmaxPlanner, LegalUnderTheMaskOnEveryConfiguration) {
  std::vector<SmaxPlannerConfig> configs(4);
  configs[1] = Exact();
  configs[2] = Exact();
  configs[2].horizon = 4;
  configs[2].refine_radius = 8.f;
  configs[2].refine_attacks = -1;
  configs[3].refine_agents = false;
  configs[3].num_candidates = 2;
  for (const char* name : {"3m", "5m_vs_6m", "10m_vs_12m"}) {
    for (size_t k = 0; k < configs.size(); ++k) {
      SCOPED_TRACE(std::string(name) + " config " + std::to_string(k));
      auto planner = Planner(configs[k]);
      Play(Find(name), *planner, 13, 0);  // EXPECTs every action's legality
    }
  }
  // Head semantics (dead units frozen) too.
  SmaxConfig head;
  head.num_allies = 5;
  head.num_enemies = 6;
  head.head_semantics = true;
  const Task t = MakeSmaxTask("5m_vs_6m_head", Split::kTrain, head);
  auto planner = Planner();
  Play(t, *planner, 13, 1);
}

// With the exact model and rollouts to the episode's end, the score of the
// plan played at step t is what the env then delivers if the continuation is
// followed; re-planning can only find better, so the score never drops:
// score_t <= r_t + score_{t+1}, and the realised return is at least the
// first score, which is at least the base heuristic's own return.
TEST(SmaxPlanner, ExactModelScoresNeverDrop) {
  const Task& t = Find("5m_vs_6m");
  for (uint64_t ep = 0; ep < 3; ++ep) {
    std::unique_ptr<Env> env = t.make_env(8, ep);
    auto planner = Planner(Exact());
    std::vector<int32_t> act(5);
    std::vector<float> rewards(5);
    Rng rng(1, 2);
    StepResult r;
    double realised = 0.0, first_score = 0.0, prev_score = 0.0, prev_r = 0.0;
    bool first = true;
    do {
      planner->Act(*env, rng, absl::MakeSpan(act));
      if (first) {
        first_score = planner->last_score();
        first = false;
      } else {
        EXPECT_LE(prev_score, prev_r + planner->last_score() + 1e-9)
            << "episode " << ep << " step " << env->step_count();
      }
      prev_score = planner->last_score();
      env->Step(act, absl::MakeSpan(rewards), &r);
      prev_r = r.team_reward;
      realised += r.team_reward;
    } while (!r.terminated && !r.truncated);
    // The last plan ended with the episode: its score was exactly its reward.
    EXPECT_NEAR(prev_score, prev_r, 1e-9);
    EXPECT_GE(realised + 1e-9, first_score);
    auto heuristic = MakeSmaxExpert();
    EXPECT_GE(realised + 1e-9, Play(t, *heuristic, 8, ep).ret);
  }
}

// The planner must win clearly more often than the plain heuristic on a
// fixed set of 5m_vs_6m episodes (env seeds (101, 0..23), the same for
// both). Measured with smax_expert_eval at 320 episodes: about 80% against
// 12% (docs/envs-smax.md); the margin asked here (8 of 24 episodes) is well
// below that, but far beyond what a planner no better than its base expert
// could reach by chance.
TEST(SmaxPlanner, WinsMoreThanTheHeuristicOn5mVs6m) {
  const Task& t = Find("5m_vs_6m");
  int planner_wins = 0, heuristic_wins = 0;
  double planner_return = 0.0, heuristic_return = 0.0;
  for (uint64_t ep = 0; ep < 24; ++ep) {
    auto planner = Planner();
    auto heuristic = MakeSmaxExpert();
    const Episode p = Play(t, *planner, 101, ep);
    const Episode h = Play(t, *heuristic, 101, ep);
    planner_wins += p.won;
    heuristic_wins += h.won;
    planner_return += p.ret;
    heuristic_return += h.ret;
  }
  RecordProperty("planner_wins", planner_wins);
  RecordProperty("heuristic_wins", heuristic_wins);
  EXPECT_GE(planner_wins, heuristic_wins);
  EXPECT_GE(planner_wins, heuristic_wins + 8);
  EXPECT_GT(planner_return, heuristic_return);
}

TEST(SmaxPlanner, QualityKnobStillWorks) {
  const Task& t = Find("5m_vs_6m");
  // q = 1 is the planner itself.
  auto q1 = MakeQualityPolicy(Planner(), 1.0);
  auto plain = Planner();
  EXPECT_EQ(Play(t, *q1, 4, 0).actions, Play(t, *plain, 4, 0).actions);
  // 0 < q < 1: legal, deterministic given the seed, and not the planner.
  auto a = MakeQualityPolicy(Planner(), 0.5);
  auto b = MakeQualityPolicy(Planner(), 0.5);
  const Episode ea = Play(t, *a, 4, 0), eb = Play(t, *b, 4, 0);
  EXPECT_EQ(ea.actions, eb.actions);
  EXPECT_NE(ea.actions, Play(t, *plain, 4, 0).actions);
}

// The planner's buffers (scratch env, actions, masks, seeds) are sized on
// the first Act of a task; later Acts, over whole episodes and resets,
// allocate nothing.
TEST(SmaxPlanner, NoHeapAllocationPerStepAfterTheFirst) {
  const Task& t = Find("10m_vs_11m");
  std::unique_ptr<Env> env = t.make_env(6, 0);
  auto planner = Planner();
  std::vector<int32_t> act(10);
  std::vector<float> rewards(10);
  Rng rng(3, 4);
  planner->Act(*env, rng, absl::MakeSpan(act));  // sizes the buffers
  alloc_test::AllocationCounter counter;
  for (int step = 0; step < 40; ++step) {
    planner->Act(*env, rng, absl::MakeSpan(act));
    StepResult r;
    env->Step(act, absl::MakeSpan(rewards), &r);
    if (r.terminated || r.truncated) env->Reset();
  }
  EXPECT_EQ(counter.count(), 0);
}

// Any other Env: the planner cannot read it and answers stop.
TEST(SmaxPlanner, StopsWhenNotSmax) {
  toy::ToyEnv env(/*n=*/2, /*a=*/6, /*time_limit=*/10);
  auto planner = Planner();
  Rng rng(1, 1);
  std::vector<int32_t> act(2, -1);
  planner->Act(env, rng, absl::MakeSpan(act));
  EXPECT_THAT(act, ::testing::Each(kSmaxStopAction));
}

}  // namespace
}  // namespace mtmarl::envs

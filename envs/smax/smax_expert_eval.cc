// smax_expert_eval: mean return and win rate of the SMAX expert (and of a
// uniform random legal policy) over every SMAX task, and the expert's speed
// (env steps per second of wall time, policy and env step together). Used
// for the numbers in docs/envs-smax.md.
//
//   smax_expert_eval [--episodes 320] [--seed 1] [--task 10m_vs_11m]
//                    [--no-retreat] [--no-advance] [--wall-margin 2]
//                    [--retreat-health 27] [--no-allocate]
//                    [--gather-radius 1] [--advance-slack 0.75] [--head]
//                    [--render] [--no-random]
//                    [--planner] [--heuristic] [--candidates K]
//                    [--horizon H] [--no-refine] [--refine-radius R]
//                    [--refine-attacks K] [--sampled S | --exact]
//                    [--discount G] [--leaf-sharpness K]
//                    [--sample-budget B]
//
// --sampled S fixes S samples (sample budget off); --sample-budget B keeps
// max(3, B / N).
//
// --planner (the default expert) plays SmaxPlanner over the heuristic given
// by the other flags; --heuristic plays the plain heuristic (smax_expert.h).
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <string>
#include <vector>

#include "common/rng.h"
#include "envs/smax/smax_env.h"
#include "envs/smax/smax_expert.h"
#include "envs/smax/smax_planner.h"
#include "envs/smax/smax_tasks.h"

namespace mtmarl::envs {
namespace {

struct Result {
  double mean_return = 0.0;
  double win_rate = 0.0;
  double mean_length = 0.0;
  double steps_per_second = 0.0;  // env steps / wall s, policy included
};

// policy == nullptr: uniform random legal actions.
Result Evaluate(const SmaxConfig& config, Policy* policy, int episodes,
                uint64_t seed, bool render = false) {
  auto made = SmaxEnv::Create(config);
  if (!made.ok()) {
    std::fprintf(stderr, "%s\n", std::string(made.status().message()).c_str());
    std::exit(2);
  }
  SmaxEnv& env = **made;
  const int n = env.spec().num_agents, a = env.spec().num_actions;
  std::vector<int32_t> actions(n);
  std::vector<float> rewards(n);
  std::vector<uint8_t> masks(n * a);
  Rng rng(seed, 1'000'000);
  Result r;
  const auto start = std::chrono::steady_clock::now();
  for (int ep = 0; ep < episodes; ++ep) {
    env.Seed(seed, ep);
    env.Reset();
    if (policy) policy->Reset(env);
    double ret = 0.0;
    for (;;) {
      if (policy) {
        policy->Act(env, rng, absl::MakeSpan(actions));
      } else {
        env.WriteActionMasks(absl::MakeSpan(masks));
        for (int i = 0; i < n; ++i) {
          int legal[64], k = 0;
          for (int j = 0; j < a; ++j) {
            if (masks[i * a + j]) legal[k++] = j;
          }
          actions[i] = legal[rng.Below(k)];
        }
      }
      if (render && ep == 0) std::printf("%s\n", env.Render().c_str());
      StepResult sr;
      env.Step(actions, absl::MakeSpan(rewards), &sr);
      ret += sr.team_reward;
      if (sr.terminated || sr.truncated) break;
    }
    r.mean_return += ret;
    r.win_rate += env.episode_info().won ? 1.0 : 0.0;
    r.mean_length += env.step_count();
  }
  const double seconds =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - start)
          .count();
  r.steps_per_second = r.mean_length / std::max(seconds, 1e-9);
  r.mean_return /= episodes;
  r.win_rate /= episodes;
  r.mean_length /= episodes;
  return r;
}

int Main(int argc, char** argv) {
  int episodes = 320;
  uint64_t seed = 1;
  std::string only;
  bool head = false;
  bool render = false;
  bool run_random = true;
  bool planner = true;
  SmaxPlannerConfig pc;
  SmaxExpertConfig& ec = pc.base;
  for (int i = 1; i < argc; ++i) {
    const std::string arg = argv[i];
    auto next = [&]() -> const char* {
      if (i + 1 >= argc) {
        std::fprintf(stderr, "%s needs a value\n", arg.c_str());
        std::exit(2);
      }
      return argv[++i];
    };
    if (arg == "--episodes") {
      episodes = std::atoi(next());
    } else if (arg == "--seed") {
      seed = std::strtoull(next(), nullptr, 10);
    } else if (arg == "--task") {
      only = next();
    } else if (arg == "--no-retreat") {
      ec.retreat_hurt = false;
    } else if (arg == "--no-advance") {
      ec.advance = false;
    } else if (arg == "--wall-margin") {
      ec.wall_margin = std::atof(next());
    } else if (arg == "--retreat-health") {
      ec.retreat_health = std::atof(next());
    } else if (arg == "--no-allocate") {
      ec.allocate = false;
    } else if (arg == "--gather-radius") {
      ec.gather_radius = std::atof(next());
    } else if (arg == "--advance-slack") {
      ec.advance_slack = std::atof(next());
    } else if (arg == "--render") {
      render = true;
    } else if (arg == "--head") {
      head = true;
    } else if (arg == "--no-random") {
      run_random = false;
    } else if (arg == "--planner") {
      planner = true;
    } else if (arg == "--heuristic") {
      planner = false;
    } else if (arg == "--candidates") {
      pc.num_candidates = std::atoi(next());
    } else if (arg == "--horizon") {
      pc.horizon = std::atoi(next());
    } else if (arg == "--discount") {
      pc.discount = std::atof(next());
    } else if (arg == "--leaf-sharpness") {
      pc.leaf_sharpness = std::atof(next());
    } else if (arg == "--exact") {
      pc.exact_model = true;
    } else if (arg == "--refine-attacks") {
      pc.refine_attacks = std::atoi(next());
    } else if (arg == "--refine-radius") {
      pc.refine_radius = std::atof(next());
    } else if (arg == "--no-refine") {
      pc.refine_agents = false;
    } else if (arg == "--sampled") {
      pc.exact_model = false;
      pc.samples = std::atoi(next());
      pc.sample_budget = 0;
    } else if (arg == "--sample-budget") {
      pc.sample_budget = std::atoi(next());
    } else {
      std::fprintf(
          stderr,
          "unknown argument '%s'\nusage: smax_expert_eval [--episodes N] "
          "[--seed S] "
          "[--task SCENARIO] [--no-retreat] [--no-advance] [--wall-margin X] "
          "[--retreat-health H] [--no-allocate] [--gather-radius R] [--head] "
          "[--render] [--no-random] [--planner | --heuristic] [--candidates "
          "K] [--horizon H] [--no-refine] [--refine-radius R] "
          "[--refine-attacks K] "
          "[--sampled S | --exact] [--discount G] [--leaf-sharpness K] "
          "[--sample-budget B]\n",
          arg.c_str());
      return 2;
    }
  }
  if (episodes < 1) {
    std::fprintf(stderr, "--episodes must be >= 1\n");
    return 2;
  }
  if (absl::Status st = ValidateSmaxPlannerConfig(pc); !st.ok()) {
    std::fprintf(stderr, "%s\n", std::string(st.message()).c_str());
    return 2;
  }
  std::printf(
      "| task | split | expert return | expert win rate | expert length | "
      "expert steps/s | random return "
      "| random win rate |\n|---|---|---|---|---|---|---|---|\n");
  bool found = false;
  for (const Task& task : SmaxTasks()) {
    if (!only.empty() && task.scenario != only) continue;
    found = true;
    SmaxConfig config = SmaxConfigFromJson(task.config).value();
    config.head_semantics = head;
    std::unique_ptr<Policy> expert;
    if (planner) {
      expert = std::move(SmaxPlanner::Create(pc)).value();
    } else {
      expert = MakeSmaxExpert(ec);
    }
    const Result e = Evaluate(config, expert.get(), episodes, seed, render);
    const Result r =
        run_random ? Evaluate(config, nullptr, episodes, seed) : Result{};
    char random_return[32] = "-", random_win[32] = "-";
    if (run_random) {
      std::snprintf(random_return, sizeof(random_return), "%.3f",
                    r.mean_return);
      std::snprintf(random_win, sizeof(random_win), "%.1f%%",
                    100.0 * r.win_rate);
    }
    std::printf("| %s | %s | %.3f | %.1f%% | %.1f | %.0f | %s | %s |\n",
                task.scenario.c_str(),
                task.split == Split::kTrain ? "train" : "test", e.mean_return,
                100.0 * e.win_rate, e.mean_length, e.steps_per_second,
                random_return, random_win);
    std::fflush(stdout);
  }
  if (!found) {
    std::fprintf(stderr, "no SMAX task named '%s'\n", only.c_str());
    return 2;
  }
  return 0;
}

}  // namespace
}  // namespace mtmarl::envs

int main(int argc, char** argv) { return mtmarl::envs::Main(argc, argv); }

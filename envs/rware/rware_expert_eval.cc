// File: envs/rware/rware_expert_eval.cc
//
// rware_expert_eval: mean episode return of the RWARE expert (or of a quality
// mix / the random policy) on paper tasks, e.g.
//   rware_expert_eval --tasks tiny-2ag,small-4ag --episodes 320 --quality 1
// Prints one line per task: return mean, std, min, max, collision rate, and
// expert decisions per second.
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <string>
#include <vector>

#include "common/rng.h"
#include "envs/core/policy.h"
#include "envs/rware/rware_env.h"
#include "envs/rware/rware_expert.h"
#include "envs/rware/rware_tasks.h"

using namespace mtmarl;
using namespace mtmarl::envs;

int main(int argc, char** argv) {
  std::string tasks_arg = "tiny-2ag,small-4ag,medium-6ag";
  int episodes = 320;
  double quality = 1.0;
  uint64_t seed = 0;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    auto next = [&]() -> const char* {
      if (i + 1 >= argc) {
        std::fprintf(stderr, "error: %s needs a value\n", a.c_str());
        std::exit(2);
      }
      return argv[++i];
    };
    if (a == "--tasks")
      tasks_arg = next();
    else if (a == "--episodes")
      episodes = std::atoi(next());
    else if (a == "--quality")
      quality = std::atof(next());
    else if (a == "--seed")
      seed = std::strtoull(next(), nullptr, 10);
    else {
      std::fprintf(
          stderr,
          "usage: rware_expert_eval [--tasks a,b] [--episodes N] [--quality Q] "
          "[--seed S]\n  task names: <size>-<N>ag, size in tiny small medium "
          "large "
          "xlarge giant colossal titanic\n");
      return 2;
    }
  }
  if (episodes < 1 || quality < 0 || quality > 1) {
    std::fprintf(stderr,
                 "error: --episodes must be >= 1 and --quality in [0, 1]\n");
    return 2;
  }
  size_t start = 0;
  while (start <= tasks_arg.size()) {
    size_t comma = tasks_arg.find(',', start);
    if (comma == std::string::npos) comma = tasks_arg.size();
    const std::string name = tasks_arg.substr(start, comma - start);
    start = comma + 1;
    if (name.empty()) continue;
    const size_t dash = name.find('-');
    const std::string size = name.substr(0, dash);
    const int agents =
        dash == std::string::npos ? 0 : std::atoi(name.c_str() + dash + 1);
    const char* sizes[] = {"tiny",   "small", "medium",   "large",
                           "xlarge", "giant", "colossal", "titanic"};
    bool known = false;
    for (const char* s : sizes) known = known || size == s;
    if (!known || agents < 1) {
      std::fprintf(stderr,
                   "error: bad task name '%s' (expected e.g. tiny-2ag)\n",
                   name.c_str());
      return 2;
    }
    const RwareConfig config = RwarePaperConfig(size.c_str(), agents);
    auto env = RwareEnv::Create(config, seed, 0);
    if (!env.ok()) {
      std::fprintf(stderr, "error: %s\n", env.status().ToString().c_str());
      return 2;
    }
    std::unique_ptr<Policy> policy =
        quality >= 1.0   ? MakeRwareExpert()
        : quality <= 0.0 ? MakeRandomPolicy()
                         : MakeQualityPolicy(MakeRwareExpert(), quality);
    Rng rng(seed, 12345);
    std::vector<int32_t> actions(agents);
    std::vector<float> rewards(agents);
    std::vector<double> returns;
    int collisions = 0;
    long steps = 0;
    const auto t0 = std::chrono::steady_clock::now();
    for (int e = 0; e < episodes; ++e) {
      (*env)->Seed(seed, e);
      (*env)->Reset();
      policy->Reset(**env);
      double ret = 0;
      StepResult r;
      do {
        policy->Act(**env, rng, absl::MakeSpan(actions));
        (*env)->Step(actions, absl::MakeSpan(rewards), &r);
        ret += r.team_reward;
        ++steps;
      } while (!r.terminated && !r.truncated);
      collisions += r.terminated;
      returns.push_back(ret);
    }
    const double secs =
        std::chrono::duration<double>(std::chrono::steady_clock::now() - t0)
            .count();
    double mean = 0, var = 0, lo = 1e9, hi = -1e9;
    for (double v : returns) mean += v / returns.size();
    for (double v : returns) {
      var += (v - mean) * (v - mean) / returns.size();
      lo = std::min(lo, v);
      hi = std::max(hi, v);
    }
    std::printf(
        "rware/%-14s q=%.2f episodes=%d return mean=%.2f std=%.2f min=%.0f "
        "max=%.0f "
        "collision_rate=%.3f env_steps/s=%.0f\n",
        name.c_str(), quality, episodes, mean, std::sqrt(var), lo, hi,
        static_cast<double>(collisions) / episodes, steps / secs);
    std::fflush(stdout);
  }
  return 0;
}

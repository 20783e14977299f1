// connector_eval: mean team return of the Connector expert and of the random
// policy over many episodes per task (numbers in docs/envs-connector.md).
//
//   connector_eval --tasks 12x12x4a,30x30x10a --episodes 320 --seed 0
//
// Episode e of a task uses env seed (seed, e); both policies see the same
// instances. Prints one line per task and policy.
#include <chrono>
#include <cmath>
#include <cstdio>
#include <string>
#include <vector>

#include "CLI/CLI.hpp"
#include "absl/strings/str_split.h"
#include "envs/connector/connector_env.h"
#include "envs/connector/connector_tasks.h"
#include "envs/core/policy.h"

namespace mtmarl::envs {
namespace {

struct Summary {
  double mean = 0, sem = 0, connected = 0, length = 0, seconds = 0;
};

Summary Evaluate(const Task& task, Policy& policy, int episodes,
                 uint64_t seed) {
  const int n = task.spec.num_agents;
  std::vector<int32_t> actions(n);
  std::vector<float> rewards(n);
  double sum = 0, sum2 = 0, connected = 0, length = 0;
  const auto start = std::chrono::steady_clock::now();
  for (int e = 0; e < episodes; ++e) {
    auto env = task.make_env(seed, e);
    Rng rng(seed ^ 0x9e3779b97f4a7c15ull, e);
    policy.Reset(*env);
    double ret = 0;
    while (true) {
      policy.Act(*env, rng, absl::MakeSpan(actions));
      StepResult result;
      env->Step(actions, absl::MakeSpan(rewards), &result);
      ret += result.team_reward;
      if (result.terminated || result.truncated) break;
    }
    sum += ret;
    sum2 += ret * ret;
    connected += static_cast<double>(env->episode_info().connections) / n;
    length += env->step_count();
  }
  Summary s;
  s.seconds =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - start)
          .count();
  s.mean = sum / episodes;
  const double var = std::max(0.0, sum2 / episodes - s.mean * s.mean);
  s.sem = std::sqrt(var / std::max(1, episodes - 1));
  s.connected = connected / episodes;
  s.length = length / episodes;
  return s;
}

}  // namespace
}  // namespace mtmarl::envs

int main(int argc, char** argv) {
  using namespace mtmarl::envs;
  CLI::App app{"Connector expert / random evaluation"};
  std::string tasks_flag = "all";
  int episodes = 320;
  uint64_t seed = 0;
  bool with_random = true;
  double quality = 1.0;
  app.add_option("--tasks", tasks_flag,
                 "comma-separated scenarios (e.g. 12x12x4a) or 'all'");
  app.add_option("--episodes", episodes, "episodes per task and policy")
      ->check(CLI::PositiveNumber);
  app.add_option("--seed", seed, "env seed");
  app.add_flag("!--no-random", with_random, "skip the random policy");
  app.add_option(
         "--quality", quality,
         "evaluate MakeQualityPolicy(expert, q) instead of the pure expert")
      ->check(CLI::Range(0.0, 1.0));
  CLI11_PARSE(app, argc, argv);

  const std::vector<Task> all = ConnectorTasks();
  std::vector<const Task*> selected;
  if (tasks_flag == "all") {
    for (const Task& t : all) selected.push_back(&t);
  } else {
    for (absl::string_view name : absl::StrSplit(tasks_flag, ',')) {
      const Task* found = nullptr;
      for (const Task& t : all) {
        if (t.scenario == name || t.name == name) found = &t;
      }
      if (found == nullptr) {
        std::fprintf(
            stderr,
            "unknown connector task '%s'; known: 12x12x4a ... 72x72x45a\n",
            std::string(name).c_str());
        return 2;
      }
      selected.push_back(found);
    }
  }
  std::printf("%-22s %-6s %-7s %9s %7s %10s %9s %8s\n", "task", "split",
              "policy", "return", "sem", "connected", "length", "secs");
  for (const Task* task : selected) {
    std::unique_ptr<Policy> expert = task->make_expert();
    std::string label = "expert";
    if (quality < 1.0) {
      expert = MakeQualityPolicy(std::move(expert), quality);
      label = "q=" + std::to_string(quality).substr(0, 4);
    }
    const auto e = Evaluate(*task, *expert, episodes, seed);
    std::printf("%-22s %-6s %-7s %9.4f %7.4f %10.4f %9.1f %8.2f\n",
                task->name.c_str(), SplitName(task->split), label.c_str(),
                e.mean, e.sem, e.connected, e.length, e.seconds);
    if (with_random) {
      auto random = MakeRandomPolicy();
      const auto r = Evaluate(*task, *random, episodes, seed);
      std::printf("%-22s %-6s %-7s %9.4f %7.4f %10.4f %9.1f %8.2f\n",
                  task->name.c_str(), SplitName(task->split), "random", r.mean,
                  r.sem, r.connected, r.length, r.seconds);
    }
    std::fflush(stdout);
  }
  return 0;
}

// File: worker/data/test_tasks_for_test.h
//
// Test-only task set for the data tests: toy tasks (envs/core's ToyEnv) with
// a scripted "expert" (each agent takes its highest legal action, which
// earns the most reward), of different team sizes and action counts, plus
// one task of another family. Resolved by name through ToyResolver().
#ifndef MTMARL_WORKER_DATA_TEST_TASKS_FOR_TEST_H_
#define MTMARL_WORKER_DATA_TEST_TASKS_FOR_TEST_H_

#include <map>
#include <memory>
#include <string>
#include <vector>

#include "absl/strings/str_cat.h"
#include "envs/core/toy_env_for_test.h"
#include "worker/data/collect.h"

namespace mtmarl::data::testing {

class HighestLegalPolicy : public envs::Policy {
 public:
  void Act(const envs::Env& env, Rng& rng,
           absl::Span<int32_t> actions) override {
    const envs::EnvSpec& spec = env.spec();
    mask_.resize(static_cast<size_t>(spec.num_agents) * spec.num_actions);
    env.WriteActionMasks(absl::MakeSpan(mask_));
    for (int i = 0; i < spec.num_agents; ++i) {
      int best = 0;
      for (int a = 0; a < spec.num_actions; ++a) {
        if (mask_[static_cast<size_t>(i) * spec.num_actions + a]) best = a;
      }
      actions[i] = best;
    }
  }

 private:
  std::vector<uint8_t> mask_;
};

inline envs::Task ToyTaskWithExpert(const std::string& scenario, int n, int a,
                                    int time_limit,
                                    const std::string& family = "toy") {
  envs::Task t = envs::toy::MakeToyTask(scenario, n, a, time_limit);
  t.make_expert = [] { return std::make_unique<HighestLegalPolicy>(); };
  t.family = family;
  t.spec.family = family;
  t.name = absl::StrCat(family, "/", scenario);
  return t;
}

// toy/a N=2 A=3, toy/b N=3 A=4, toy/c N=1 A=2, toy/d N=3 A=3 (time limit 4,
// so some episodes truncate), other/x N=2 A=3 (a different env family),
// toy/noexpert (no expert).
inline const std::map<std::string, envs::Task>& ToyTasks() {
  static const auto* tasks = [] {
    auto* m = new std::map<std::string, envs::Task>();
    for (envs::Task t :
         {ToyTaskWithExpert("a", 2, 3, 100), ToyTaskWithExpert("b", 3, 4, 100),
          ToyTaskWithExpert("c", 1, 2, 100), ToyTaskWithExpert("d", 3, 3, 4),
          ToyTaskWithExpert("x", 2, 3, 100, "other")}) {
      (*m)[t.name] = t;
    }
    envs::Task none = envs::toy::MakeToyTask("noexpert", 2, 3, 100);
    (*m)[none.name] = none;
    return m;
  }();
  return *tasks;
}

inline TaskResolver ToyResolver() {
  return [](const std::string& name) -> absl::StatusOr<const envs::Task*> {
    auto it = ToyTasks().find(name);
    if (it == ToyTasks().end())
      return absl::NotFoundError(absl::StrCat("no task ", name));
    return &it->second;
  };
}

}  // namespace mtmarl::data::testing

#endif  // MTMARL_WORKER_DATA_TEST_TASKS_FOR_TEST_H_

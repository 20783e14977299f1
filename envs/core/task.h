// File: envs/core/task.h
//
// A Task is one named, fully parameterised scenario of the paper
// ("lbf/8x8-2p-2f"): its config, split, descriptor (for proxy coverage), spec,
// and factories for envs and experts. Each env family provides its table of
// tasks (e.g. envs/lbf/lbf_tasks.h: LbfTasks()); envs/registry joins them.
// Tasks are immutable after registration and safe to share across threads.
#ifndef MTMARL_ENVS_CORE_TASK_H_
#define MTMARL_ENVS_CORE_TASK_H_

#include <cstdint>
#include <functional>
#include <memory>
#include <string>
#include <utility>
#include <vector>

#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"
#include "envs/core/env.h"
#include "envs/core/policy.h"
#include "nlohmann/json.hpp"

namespace mtmarl::envs {

enum class Split { kTrain, kTest };
const char* SplitName(Split split);  // "train" | "test"

struct Task {
  std::string name;      // "<family>/<scenario>", e.g. "lbf/8x8-2p-2f"
  std::string family;    // "lbf"
  std::string scenario;  // "8x8-2p-2f"
  Split split = Split::kTrain;
  // "" for the paper's tasks; otherwise the observation variant of a
  // registered task ("grid": LBF's grid observation, named
  // "lbf/<scenario>-grid"). A model trains on one variant: its FamilyLayout
  // spans the family's tasks of that variant (envs/registry, LayoutTasksFor).
  std::string variant;
  nlohmann::json config;  // every env parameter, as the family's Config in JSON
  EnvSpec spec;
  // Proxy-coverage descriptor (paper §"Proxy coverage"): named features, e.g.
  // LBF {"max_level", 2}, {"agents", 3}.
  std::vector<std::pair<std::string, double>> descriptor;
  // HL-Gauss value support of the family (paper): LBF/Connector [-1, 1], ...
  float value_min = -1.f;
  float value_max = 1.f;

  // Creates an env seeded with (seed, instance), already Reset().
  std::function<std::unique_ptr<Env>(uint64_t seed, uint64_t instance)>
      make_env;
  // Creates the family's scripted expert for this task.
  std::function<std::unique_ptr<Policy>()> make_expert;
};

// Builds a policy for `task` from a short spec: "expert", "random", or
// "quality=Q" with Q in [0, 1] (MakeQualityPolicy over the task's expert).
// INVALID_ARGUMENT names the accepted forms.
absl::StatusOr<std::unique_ptr<Policy>> MakePolicyFromSpec(
    const Task& task, absl::string_view spec);

}  // namespace mtmarl::envs

#endif  // MTMARL_ENVS_CORE_TASK_H_

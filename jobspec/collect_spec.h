// File: jobspec/collect_spec.h
//
// The collect job in the job vocabulary: one task's dataset, as a sweep file
// writes its `dataset` and `collect` sections (docs/sweep-file.md, 'Keys').
// The sweep expander takes these defaults and builds the payload
//   {env, task, split, dataset: {rollouts, quality}, collect: {...}};
// mtworker parses it with CollectSpecFromPayload. Plain data;
// thread-compatible.
#ifndef MTMARL_JOBSPEC_COLLECT_SPEC_H_
#define MTMARL_JOBSPEC_COLLECT_SPEC_H_

#include <cstdint>
#include <string>

#include "absl/status/statusor.h"
#include "nlohmann/json.hpp"

namespace mtmarl::jobspec {

struct CollectSpec {
  std::string env;   // family
  std::string task;  // as written in the sweep (short or env/task)
  // `dataset.rollouts`: dataset size in rollouts (required, >= 1).
  int rollouts = 0;
  // `dataset.quality`: all | low | high. Every subset is cut from the same
  // full schedule by the sampler at training time; collection ignores it.
  std::string quality = "all";
  // `collect.episodes_per_rollout`: one evaluation of the emulated learner
  // (the paper: 128 episodes); with a step budget, the wave size.
  int episodes_per_rollout = 128;
  // `collect.steps_per_rollout`: timestep budget per rollout; 0 = off.
  int64_t steps_per_rollout = 0;
  int seed = 0;  // `collect.seed`: dataset seed (shared by training seeds)
};

// Errors are jobspec::KeyError ("dataset.rollouts", "collect.seed", ...).
absl::StatusOr<CollectSpec> CollectSpecFromPayload(const nlohmann::json& p);

}  // namespace mtmarl::jobspec

#endif  // MTMARL_JOBSPEC_COLLECT_SPEC_H_

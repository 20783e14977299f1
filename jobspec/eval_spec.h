// File: jobspec/eval_spec.h
//
// The eval job in the job vocabulary: a sweep file's `eval` section
// (docs/sweep-file.md, 'Keys') and the payload the sweep expander builds
//   {env, train_job, tasks: [{task, split}], episodes, checkpoint,
//    eval_seed, ...the cell's algorithm, seed, model, ablations};
// mtworker parses it with EvalSpecFromPayload. Plain data;
// thread-compatible.
#ifndef MTMARL_JOBSPEC_EVAL_SPEC_H_
#define MTMARL_JOBSPEC_EVAL_SPEC_H_

#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "nlohmann/json.hpp"

namespace mtmarl::jobspec {

struct EvalTask {
  std::string task;            // as written in the sweep
  std::string split = "test";  // train | test
};

struct EvalSpec {
  std::string env;
  std::vector<EvalTask> tasks;
  int episodes = 320;               // `eval.episodes` (the paper)
  std::string checkpoint = "best";  // `eval.checkpoint`: best | latest
  int eval_seed = 0;                // `eval.seed`
};

// Errors are jobspec::KeyError ("tasks", "eval.episodes", ...).
absl::StatusOr<EvalSpec> EvalSpecFromPayload(const nlohmann::json& p);

}  // namespace mtmarl::jobspec

#endif  // MTMARL_JOBSPEC_EVAL_SPEC_H_

#include "jobspec/eval_spec.h"

#include "absl/strings/str_cat.h"
#include "jobspec/key_error.h"

namespace mtmarl::jobspec {

absl::StatusOr<EvalSpec> EvalSpecFromPayload(const nlohmann::json& p) {
  EvalSpec e;
  std::string at = "tasks";
  try {
    e.env = p.value("env", "");
    for (const auto& t : p.at("tasks")) {
      EvalTask task;
      task.task = t.at("task").get<std::string>();
      task.split = t.value("split", task.split);
      e.tasks.push_back(std::move(task));
    }
    at = "eval.episodes";
    e.episodes = p.value("episodes", e.episodes);
    at = "eval.checkpoint";
    e.checkpoint = p.value("checkpoint", e.checkpoint);
    at = "eval.seed";
    e.eval_seed = p.value("eval_seed", e.eval_seed);
  } catch (const nlohmann::json::exception& ex) {
    return KeyError(at, absl::StrCat("missing or wrong type: ", ex.what()));
  }
  if (e.tasks.empty()) return KeyError("tasks", "no task to evaluate");
  for (const EvalTask& t : e.tasks) {
    if (t.split != "train" && t.split != "test") {
      return KeyError(
          "tasks", absl::StrCat("split of ", t.task, " must be train or test"));
    }
  }
  if (e.episodes < 1) return KeyError("eval.episodes", "must be >= 1");
  if (e.checkpoint != "best" && e.checkpoint != "latest") {
    return KeyError("eval.checkpoint", "must be best or latest");
  }
  if (e.eval_seed < 0) return KeyError("eval.seed", "must be >= 0");
  return e;
}

}  // namespace mtmarl::jobspec

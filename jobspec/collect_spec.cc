#include "jobspec/collect_spec.h"

#include "absl/strings/str_cat.h"
#include "jobspec/key_error.h"

namespace mtmarl::jobspec {

absl::StatusOr<CollectSpec> CollectSpecFromPayload(const nlohmann::json& p) {
  CollectSpec c;
  std::string at = "task";
  try {
    c.env = p.value("env", "");
    c.task = p.at("task").get<std::string>();
    at = "dataset.rollouts";
    const nlohmann::json& ds = p.at("dataset");
    c.rollouts = ds.at("rollouts").get<int>();
    at = "dataset.quality";
    c.quality = ds.value("quality", c.quality);
    const nlohmann::json collect = p.value("collect", nlohmann::json::object());
    at = "collect.episodes_per_rollout";
    c.episodes_per_rollout =
        collect.value("episodes_per_rollout", c.episodes_per_rollout);
    at = "collect.steps_per_rollout";
    c.steps_per_rollout =
        collect.value("steps_per_rollout", c.steps_per_rollout);
    at = "collect.seed";
    c.seed = collect.value("seed", c.seed);
  } catch (const nlohmann::json::exception& e) {
    return KeyError(at, absl::StrCat("missing or wrong type: ", e.what()));
  }
  if (c.rollouts < 1) return KeyError("dataset.rollouts", "must be >= 1");
  if (c.quality != "all" && c.quality != "low" && c.quality != "high") {
    return KeyError("dataset.quality", "must be all, low or high");
  }
  if (c.episodes_per_rollout < 1) {
    return KeyError("collect.episodes_per_rollout", "must be >= 1");
  }
  if (c.steps_per_rollout < 0) {
    return KeyError("collect.steps_per_rollout", "must be >= 0 (0 = off)");
  }
  if (c.seed < 0) return KeyError("collect.seed", "must be >= 0");
  return c;
}

}  // namespace mtmarl::jobspec

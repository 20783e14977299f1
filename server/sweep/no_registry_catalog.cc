// RegistryTaskCatalog() for builds without the task registry (mtmarl_envs).
#include "absl/status/status.h"
#include "server/sweep/task_catalog.h"

namespace mtmarl::sweep {

absl::StatusOr<const TaskCatalog*> RegistryTaskCatalog() {
  return absl::FailedPreconditionError(
      "this build has no task registry (target mtmarl_envs was missing at "
      "configure time); "
      "sweep files cannot be validated: reconfigure once envs/registry is "
      "built");
}

}  // namespace mtmarl::sweep

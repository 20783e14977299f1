// File: envs/registry/registry.h
//
// The registry of all 62 paper tasks (28 train, 34 test), joined from each
// family's table. Built once on first use; immutable and thread-safe after.
#ifndef MTMARL_ENVS_REGISTRY_REGISTRY_H_
#define MTMARL_ENVS_REGISTRY_REGISTRY_H_

#include <optional>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"
#include "envs/core/task.h"

namespace mtmarl::envs {

// Every registered task, grouped by family in the order lbf, rware,
// connector, smax, each in its scenario table's order.
const std::vector<Task>& AllTasks();

// Looks a task up by full name ("lbf/8x8-2p-2f"). NOT_FOUND names the closest
// registered names ("did you mean ...").
absl::StatusOr<const Task*> FindTask(absl::string_view name);

// Tasks of one family, optionally of one split. Empty for an unknown family.
std::vector<const Task*> TasksOf(absl::string_view family,
                                 std::optional<Split> split = std::nullopt);

// The family names: {"lbf", "rware", "connector", "smax"}.
const std::vector<std::string>& Families();

}  // namespace mtmarl::envs

#endif  // MTMARL_ENVS_REGISTRY_REGISTRY_H_

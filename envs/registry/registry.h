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

// Observation variants of registered tasks (Task::variant): every LBF task
// with the grid observation, "lbf/<scenario>-grid", same split. Found by
// FindTask and usable wherever a task name is (datasets, training,
// evaluation), but not listed by AllTasks or TasksOf.
const std::vector<Task>& VariantTasks();

// Looks a task up by full name ("lbf/8x8-2p-2f", "lbf/8x8-2p-2f-grid").
// NOT_FOUND names the closest registered names ("did you mean ...").
absl::StatusOr<const Task*> FindTask(absl::string_view name);

// The tasks a FamilyLayout spans for a model of `task`: the family's
// registered tasks, or, for a variant, the family's tasks of that variant (a
// model sees one kind of observation).
std::vector<const Task*> LayoutTasksFor(const Task& task);

// Tasks of one family, optionally of one split. Empty for an unknown family.
std::vector<const Task*> TasksOf(absl::string_view family,
                                 std::optional<Split> split = std::nullopt);

// The family names: {"lbf", "rware", "connector", "smax"}.
const std::vector<std::string>& Families();

}  // namespace mtmarl::envs

#endif  // MTMARL_ENVS_REGISTRY_REGISTRY_H_

// RegistryTaskCatalog() over envs/registry (compiled when mtmarl_envs exists).
#include "envs/registry/registry.h"
#include "server/sweep/task_catalog.h"

namespace mtmarl::sweep {

absl::StatusOr<const TaskCatalog*> RegistryTaskCatalog() {
  static const TaskCatalog* catalog = [] {
    std::vector<CatalogTask> tasks;
    for (const auto* list : {&envs::AllTasks(), &envs::VariantTasks()}) {
      for (const auto& task : *list) {
        std::vector<double> descriptor;
        for (const auto& [feature, value] : task.descriptor) {
          descriptor.push_back(value);
        }
        tasks.push_back({task.name, envs::SplitName(task.split), descriptor,
                         task.spec.time_limit, task.variant});
      }
    }
    return new StaticTaskCatalog(std::move(tasks));
  }();
  return catalog;
}

}  // namespace mtmarl::sweep

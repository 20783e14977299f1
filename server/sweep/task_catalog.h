// File: server/sweep/task_catalog.h
//
// TaskCatalog: the names and splits of the tasks a sweep may use, so that the
// sweep parser can validate task names without linking the env
// implementations' heavy parts. StaticTaskCatalog is built from a list (tests,
// or the registry adapter RegistryTaskCatalog()). Immutable after
// construction; thread-safe for concurrent reads.
#ifndef MTMARL_SERVER_SWEEP_TASK_CATALOG_H_
#define MTMARL_SERVER_SWEEP_TASK_CATALOG_H_

#include <map>
#include <string>
#include <vector>

#include "absl/status/statusor.h"

namespace mtmarl::sweep {

struct CatalogTask {
  std::string name;   // full name, "lbf/8x8-2p-2f"
  std::string split;  // "train" | "test"
  // Proxy-coverage descriptor (envs Task::descriptor values); may be empty.
  std::vector<double> descriptor;
  // Most env steps of an episode (EnvSpec::time_limit); 0 = unknown. Bounds
  // the dataset size estimates of PlanDatasets.
  int time_limit = 0;
  // "" for the paper's tasks; else the observation variant of the task named
  // without its "-<variant>" suffix (envs Task::variant). Variants are found
  // by name but not listed by TasksOf (defaults stay the paper's tasks).
  std::string variant;
};

class TaskCatalog {
 public:
  virtual ~TaskCatalog() = default;
  // Env families ("lbf", ...).
  virtual std::vector<std::string> Envs() const = 0;
  // The task with this full name, or nullptr.
  virtual const CatalogTask* Find(const std::string& full_name) const = 0;
  // Tasks of an env in registry order (optionally one split: "train"/"test").
  virtual std::vector<const CatalogTask*> TasksOf(
      const std::string& env, const std::string& split = "") const = 0;
};

// A catalog over an explicit task list.
class StaticTaskCatalog : public TaskCatalog {
 public:
  explicit StaticTaskCatalog(std::vector<CatalogTask> tasks);
  std::vector<std::string> Envs() const override;
  const CatalogTask* Find(const std::string& full_name) const override;
  std::vector<const CatalogTask*> TasksOf(
      const std::string& env, const std::string& split = "") const override;

 private:
  std::vector<CatalogTask> tasks_;
  std::map<std::string, size_t> by_name_;
};

// The catalog of envs/registry (all 62 paper tasks). When the build has no
// task registry (target mtmarl_envs absent) it returns FAILED_PRECONDITION.
absl::StatusOr<const TaskCatalog*> RegistryTaskCatalog();

// Levenshtein distance (for "did you mean").
int EditDistance(const std::string& a, const std::string& b);

// The closest candidates to `word` (distance <= max(2, |word|/3)), best
// first, at most `max_results`.
std::vector<std::string> ClosestMatches(
    const std::string& word, const std::vector<std::string>& candidates,
    int max_results = 3);

}  // namespace mtmarl::sweep

#endif  // MTMARL_SERVER_SWEEP_TASK_CATALOG_H_

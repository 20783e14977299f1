#include "envs/registry/registry.h"

#include <algorithm>
#include <utility>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_join.h"

#ifdef MTMARL_HAVE_LBF
#include "envs/lbf/lbf_tasks.h"
#endif
#ifdef MTMARL_HAVE_RWARE
#include "envs/rware/rware_tasks.h"
#endif
#ifdef MTMARL_HAVE_CONNECTOR
#include "envs/connector/connector_tasks.h"
#endif
#ifdef MTMARL_HAVE_SMAX
#include "envs/smax/smax_tasks.h"
#endif

namespace mtmarl::envs {
namespace {

std::vector<Task> BuildAll() {
  std::vector<Task> all;
  auto append = [&all](std::vector<Task> tasks) {
    for (Task& t : tasks) all.push_back(std::move(t));
  };
#ifdef MTMARL_HAVE_LBF
  append(LbfTasks());
#endif
#ifdef MTMARL_HAVE_RWARE
  append(RwareTasks());
#endif
#ifdef MTMARL_HAVE_CONNECTOR
  append(ConnectorTasks());
#endif
#ifdef MTMARL_HAVE_SMAX
  append(SmaxTasks());
#endif
  (void)append;
  return all;
}

// Levenshtein distance, case-insensitive.
int EditDistance(absl::string_view a, absl::string_view b) {
  std::vector<int> prev(b.size() + 1), cur(b.size() + 1);
  for (size_t j = 0; j <= b.size(); ++j) prev[j] = static_cast<int>(j);
  for (size_t i = 1; i <= a.size(); ++i) {
    cur[0] = static_cast<int>(i);
    for (size_t j = 1; j <= b.size(); ++j) {
      const bool same = std::tolower(static_cast<unsigned char>(a[i - 1])) ==
                        std::tolower(static_cast<unsigned char>(b[j - 1]));
      cur[j] =
          std::min({prev[j] + 1, cur[j - 1] + 1, prev[j - 1] + (same ? 0 : 1)});
    }
    std::swap(prev, cur);
  }
  return prev[b.size()];
}

}  // namespace

const std::vector<Task>& AllTasks() {
  static const std::vector<Task>* const kTasks =
      new std::vector<Task>(BuildAll());
  return *kTasks;
}

const std::vector<std::string>& Families() {
  static const std::vector<std::string>* const kFamilies =
      new std::vector<std::string>{"lbf", "rware", "connector", "smax"};
  return *kFamilies;
}

const std::vector<Task>& VariantTasks() {
  static const std::vector<Task>* const kVariants = [] {
    auto* variants = new std::vector<Task>();
#ifdef MTMARL_HAVE_LBF
    for (const Task& t : AllTasks()) {
      if (t.family == "lbf") variants->push_back(lbf::GridObservationTask(t));
    }
#endif
    return variants;
  }();
  return *kVariants;
}

absl::StatusOr<const Task*> FindTask(absl::string_view name) {
  const std::vector<Task>& all = AllTasks();
  for (const Task& t : all) {
    if (t.name == name) return &t;
  }
  for (const Task& t : VariantTasks()) {
    if (t.name == name) return &t;
  }
  // Suggestions: closest full names, also matching a bare scenario name.
  std::vector<std::pair<int, const Task*>> scored;
  for (const Task& t : all) {
    const int d =
        std::min(EditDistance(name, t.name), EditDistance(name, t.scenario));
    scored.emplace_back(d, &t);
  }
  std::stable_sort(
      scored.begin(), scored.end(),
      [](const auto& a, const auto& b) { return a.first < b.first; });
  std::vector<std::string> close;
  const int limit = std::max<int>(3, static_cast<int>(name.size()) / 3);
  for (const auto& [d, t] : scored) {
    if (close.size() >= 3 || d > limit) break;
    close.push_back(t->name);
  }
  std::string msg = absl::StrCat("unknown task '", std::string(name), "'");
  if (!close.empty()) {
    absl::StrAppend(&msg, "; did you mean ", absl::StrJoin(close, ", "), "?");
  }
  absl::StrAppend(&msg, " (`mtenv list` shows all ", all.size(),
                  " registered tasks)");
  return absl::NotFoundError(msg);
}

std::vector<const Task*> LayoutTasksFor(const Task& task) {
  if (task.variant.empty()) return TasksOf(task.family);
  std::vector<const Task*> out;
  for (const Task& t : VariantTasks()) {
    if (t.family == task.family && t.variant == task.variant) out.push_back(&t);
  }
  return out;
}

std::vector<const Task*> TasksOf(absl::string_view family,
                                 std::optional<Split> split) {
  std::vector<const Task*> out;
  for (const Task& t : AllTasks()) {
    if (t.family == family && (!split.has_value() || t.split == *split))
      out.push_back(&t);
  }
  return out;
}

}  // namespace mtmarl::envs

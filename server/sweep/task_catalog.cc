#include "server/sweep/task_catalog.h"

#include <algorithm>

namespace mtmarl::sweep {

StaticTaskCatalog::StaticTaskCatalog(std::vector<CatalogTask> tasks)
    : tasks_(std::move(tasks)) {
  for (size_t i = 0; i < tasks_.size(); ++i) by_name_[tasks_[i].name] = i;
}

std::vector<std::string> StaticTaskCatalog::Envs() const {
  std::vector<std::string> envs;
  for (const auto& t : tasks_) {
    std::string env = t.name.substr(0, t.name.find('/'));
    if (std::find(envs.begin(), envs.end(), env) == envs.end())
      envs.push_back(env);
  }
  return envs;
}

const CatalogTask* StaticTaskCatalog::Find(const std::string& full_name) const {
  auto it = by_name_.find(full_name);
  return it == by_name_.end() ? nullptr : &tasks_[it->second];
}

std::vector<const CatalogTask*> StaticTaskCatalog::TasksOf(
    const std::string& env, const std::string& split) const {
  std::vector<const CatalogTask*> out;
  const std::string prefix = env + "/";
  for (const auto& t : tasks_) {
    if (t.name.compare(0, prefix.size(), prefix) == 0 && t.variant.empty() &&
        (split.empty() || t.split == split)) {
      out.push_back(&t);
    }
  }
  return out;
}

int EditDistance(const std::string& a, const std::string& b) {
  std::vector<int> prev(b.size() + 1), cur(b.size() + 1);
  for (size_t j = 0; j <= b.size(); ++j) prev[j] = static_cast<int>(j);
  for (size_t i = 1; i <= a.size(); ++i) {
    cur[0] = static_cast<int>(i);
    for (size_t j = 1; j <= b.size(); ++j) {
      int sub = prev[j - 1] + (a[i - 1] == b[j - 1] ? 0 : 1);
      cur[j] = std::min({prev[j] + 1, cur[j - 1] + 1, sub});
    }
    std::swap(prev, cur);
  }
  return prev[b.size()];
}

std::vector<std::string> ClosestMatches(
    const std::string& word, const std::vector<std::string>& candidates,
    int max_results) {
  const int limit = std::max<int>(2, static_cast<int>(word.size()) / 3);
  std::vector<std::pair<int, std::string>> scored;
  for (const auto& c : candidates) {
    int d = EditDistance(word, c);
    if (d <= limit) scored.emplace_back(d, c);
  }
  std::stable_sort(
      scored.begin(), scored.end(),
      [](const auto& x, const auto& y) { return x.first < y.first; });
  std::vector<std::string> out;
  for (const auto& s : scored) {
    if (static_cast<int>(out.size()) >= max_results) break;
    out.push_back(s.second);
  }
  return out;
}

}  // namespace mtmarl::sweep

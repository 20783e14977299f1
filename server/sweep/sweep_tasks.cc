#include <algorithm>
#include <set>
#include <string>
#include <vector>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_join.h"
#include "envs/coverage/coverage.h"
#include "jobspec/yaml_json.h"
#include "server/sweep/sweep_parser.h"

// The task lists of a sweep file: `train_tasks` (a list, a pool with counts,
// subsets, or a coverage plan) and `test_tasks` (default: the env's test
// split), each task resolved against the catalog.
namespace mtmarl::sweep::internal {

using jobspec::YamlToJson;

std::string SweepParser::ResolveTask(const YAML::Node& node,
                                     const std::string& what) {
  if (!node.IsScalar()) {
    Error(node, what + ": expected a task name");
    return "";
  }
  std::string name = node.Scalar();
  std::string full =
      name.find('/') == std::string::npos ? out_.env + "/" + name : name;
  std::string family = full.substr(0, full.find('/'));
  if (!out_.env.empty() && family != out_.env) {
    Error(node, what + ": task '" + name + "' belongs to env '" + family +
                    "', but the sweep's env is '" + out_.env +
                    "'; train and eval tasks must come from one env");
    return "";
  }
  const CatalogTask* found = catalog_.Find(full);
  if (found == nullptr) {
    std::vector<std::string> names;
    for (const auto* t : catalog_.TasksOf(family)) {
      names.push_back(t->name.substr(t->name.find('/') + 1));
    }
    std::string scenario = full.substr(full.find('/') + 1);
    std::string hint = DidYouMean(scenario, names);
    if (hint.empty() && !names.empty()) {
      hint = "; " + family + " tasks are: " + absl::StrJoin(names, ", ");
    }
    Error(node, what + ": unknown task '" + name + "'" + hint);
    return "";
  }
  if (variant_task_.empty()) {
    variant_ = found->variant;
    variant_task_ = full;
  } else if (found->variant != variant_) {
    auto describe = [](const std::string& v) {
      return v.empty() ? std::string("the paper's observation")
                       : "the '" + v + "' observation";
    };
    Error(node, what + ": task '" + name + "' has " + describe(found->variant) +
                    " but " + variant_task_ + " has " + describe(variant_) +
                    "; one model sees one kind of observation, so every task "
                    "of a sweep names the same variant (e.g. '<task>-grid')");
    return "";
  }
  return full;
}

void SweepParser::DefaultTestTasksToVariant(const YAML::Node& root) {
  if (variant_.empty() || root["test_tasks"]) return;
  // The env's test split, as twins of the train tasks' observation variant.
  std::vector<std::string> twins;
  for (const std::string& t : out_.test_tasks) {
    const std::string twin = t + "-" + variant_;
    if (catalog_.Find(twin) == nullptr) {
      Error(LocOf(root), "test_tasks: the default test task " + t +
                             " has no '" + variant_ +
                             "' variant; list test_tasks explicitly");
      return;
    }
    twins.push_back(twin);
  }
  out_.test_tasks = twins;
  out_.base["test_tasks"] = out_.test_tasks;
}

void SweepParser::ParseTasks(const YAML::Node& root) {
  // test_tasks: an explicit list, default the env's test split.
  const YAML::Node tt = root["test_tasks"];
  if (tt) {
    std::vector<YAML::Node> items;
    if (tt.IsSequence()) {
      for (const auto& i : tt) items.push_back(i);
    } else {
      items.push_back(tt);
    }
    if (items.empty())
      Error(tt, "test_tasks is empty: list tasks or remove the key");
    for (const auto& i : items) {
      std::string t = ResolveTask(i, "test_tasks");
      if (!t.empty()) out_.test_tasks.push_back(t);
    }
  } else {
    for (const auto* t : catalog_.TasksOf(out_.env, "test"))
      out_.test_tasks.push_back(t->name);
  }
  out_.base["test_tasks"] = out_.test_tasks;
  const std::set<std::string> test_set(out_.test_tasks.begin(),
                                       out_.test_tasks.end());

  auto parse_list = [&](const YAML::Node& list, const std::string& what) {
    std::vector<std::string> tasks;
    if (!list.IsSequence()) {
      Error(list, what + ": expected a list of task names");
      return tasks;
    }
    if (list.size() == 0)
      Error(list, what + " is empty: list at least one task");
    for (size_t i = 0; i < list.size(); ++i) {
      std::string t = ResolveTask(list[i], what);
      if (t.empty()) continue;
      if (std::find(tasks.begin(), tasks.end(), t) != tasks.end()) {
        Error(list[i],
              what + ": task '" + list[i].Scalar() + "' is listed twice");
        continue;
      }
      if (test_set.count(t)) {
        Error(list[i], what + ": task '" + list[i].Scalar() +
                           "' is also a test task; held-out evaluation needs "
                           "disjoint sets");
      }
      tasks.push_back(t);
    }
    return tasks;
  };
  auto short_name = [](const std::string& full) {
    return full.substr(full.find('/') + 1);
  };

  const YAML::Node tr = root["train_tasks"];
  if (!tr && !variant_.empty()) {
    Error(tt, "test_tasks: " + variant_task_ + " has the '" + variant_ +
                  "' observation, but train_tasks defaults to the env's "
                  "paper tasks; list train_tasks of the same variant");
    return;
  }
  if (!tr) {
    std::vector<std::string> all;
    for (const auto* t : catalog_.TasksOf(out_.env, "train"))
      all.push_back(t->name);
    out_.base["train_tasks"] = all;
    return;
  }
  if (tr.IsSequence()) {
    out_.base["train_tasks"] = parse_list(tr, "train_tasks");
    return;
  }
  if (!tr.IsMap()) {
    Error(
        tr,
        "train_tasks: expected a list of tasks or {pool, counts} or {subsets}");
    return;
  }
  for (const auto& kv : tr) {
    std::string k = kv.first.Scalar();
    if (k != "pool" && k != "counts" && k != "subsets" && k != "plan") {
      Error(kv.first, "unknown key 'train_tasks." + k + "'" +
                          DidYouMean(k, {"pool", "counts", "subsets", "plan"}));
    }
  }
  AxisGroup group;
  group.names = {"train_tasks"};
  group.loc = LocOf(tr);
  if (tr["subsets"]) {
    if (tr["pool"] || tr["counts"]) {
      Error(tr,
            "train_tasks: give either {pool, counts} or {subsets}, not both");
    }
    const YAML::Node subsets = tr["subsets"];
    if (!subsets.IsSequence() || subsets.size() == 0) {
      Error(
          subsets,
          "empty axis 'train_tasks.subsets': give at least one list of tasks");
      return;
    }
    std::vector<json> labels;
    for (size_t i = 0; i < subsets.size(); ++i) {
      auto tasks = parse_list(subsets[i],
                              "train_tasks.subsets[" + std::to_string(i) + "]");
      std::vector<std::string> shorts;
      for (const auto& t : tasks) shorts.push_back(short_name(t));
      Point p;
      p.assigns.push_back({{"train_tasks"}, tasks, LocOf(subsets[i])});
      p.labels["train_tasks"] = absl::StrJoin(shorts, "+");
      labels.push_back(p.labels["train_tasks"]);
      group.points.push_back(std::move(p));
    }
    CheckDuplicates(labels, subsets, "train_tasks.subsets");
    AddAxis(std::move(group));
    return;
  }
  const YAML::Node pool_node = tr["pool"];
  const YAML::Node plan = tr["plan"];
  if (!pool_node && !plan) {
    Error(tr, "train_tasks: 'pool' is required with 'counts'");
    return;
  }
  std::vector<std::string> pool;
  if (pool_node) {
    pool = parse_list(pool_node, "train_tasks.pool");
  } else {
    if (!variant_.empty()) {
      Error(plan, "train_tasks.plan: " + variant_task_ + " has the '" +
                      variant_ +
                      "' observation, but the plan's pool defaults to the "
                      "env's paper tasks; give a pool of the same variant");
      return;
    }
    for (const auto* t : catalog_.TasksOf(out_.env, "train"))
      pool.push_back(t->name);
  }
  if (plan) {
    // `plan: coverage`: order the pool so that each prefix maximises the
    // proxy coverage of the test tasks (greedy; envs/coverage).
    if (!plan.IsScalar() || plan.Scalar() != "coverage") {
      Error(plan, "train_tasks.plan: expected 'coverage'");
      return;
    }
    std::vector<coverage::Descriptor> candidates, tests;
    for (const auto& t : pool)
      candidates.push_back(catalog_.Find(t)->descriptor);
    for (const auto& t : out_.test_tasks)
      tests.push_back(catalog_.Find(t)->descriptor);
    auto planned = coverage::PlanCoverage(candidates, tests,
                                          {.budget = 0, .exact_max_pool = 0});
    if (!planned.ok()) {
      Error(plan,
            "train_tasks.plan: " + std::string(planned.status().message()));
      return;
    }
    std::vector<std::string> ordered;
    for (int i : planned->greedy_order) ordered.push_back(pool[i]);
    pool = ordered;
  }
  const size_t pool_size = pool.size();
  // A planned pool defaults to every prefix size 1..M.
  YAML::Node counts(YAML::NodeType::Sequence);
  const bool have_counts = static_cast<bool>(tr["counts"]);
  if (have_counts) {
    counts = tr["counts"];
  } else if (plan) {
    for (size_t k = 1; k <= pool_size; ++k) counts.push_back(k);
  }
  if (!have_counts && !plan) {
    out_.base["train_tasks"] = pool;
    return;
  }
  std::vector<YAML::Node> items;
  if (counts.IsSequence()) {
    for (const auto& c : counts) items.push_back(c);
    if (items.empty()) {
      Error(counts, "empty axis 'train_tasks.counts': give at least one count");
      return;
    }
  } else {
    items.push_back(counts);
  }
  std::vector<json> values;
  KeySpec count_spec{"counts", VType::kInt, nullptr, 1};
  for (const auto& c : items) {
    json k = Convert(c, count_spec, "train_tasks.counts");
    values.push_back(k);
    if (k.is_null()) continue;
    if (k.get<long long>() > static_cast<long long>(pool_size)) {
      Error(c, "train_tasks.counts: " + c.Scalar() +
                   " is larger than the pool (" + std::to_string(pool_size) +
                   " tasks)");
      continue;
    }
    std::vector<std::string> first(
        pool.begin(),
        pool.begin() + std::min<size_t>(pool.size(), k.get<long long>()));
    Point p;
    p.assigns.push_back({{"train_tasks"}, first, LocOf(c)});
    p.labels["train_tasks"] = k;
    group.points.push_back(std::move(p));
  }
  if (counts.IsSequence())
    CheckDuplicates(values, counts, "train_tasks.counts");
  if (group.points.empty()) return;
  AddAxis(std::move(group));
}

}  // namespace mtmarl::sweep::internal

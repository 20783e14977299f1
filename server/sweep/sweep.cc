#include "server/sweep/sweep.h"

#include <algorithm>
#include <cmath>
#include <map>
#include <set>
#include <sstream>

#include "absl/status/status.h"
#include "absl/strings/escaping.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_join.h"
#include "envs/coverage/coverage.h"
#include "server/sweep/digest.h"
#include "yaml-cpp/yaml.h"

namespace mtmarl::sweep {

const char* JobKindName(JobKind kind) {
  switch (kind) {
    case JobKind::kCollect:
      return "collect";
    case JobKind::kTrain:
      return "train";
    case JobKind::kEval:
      return "eval";
  }
  return "unknown";
}

std::vector<DatasetPlan> PlanDatasets(const ExpandedSweep& sweep,
                                      const TaskCatalog& catalog) {
  std::vector<DatasetPlan> out;
  for (const ExpandedJob& job : sweep.jobs) {
    if (job.kind != JobKind::kCollect) continue;
    const nlohmann::json& p = job.payload;
    const nlohmann::json collect = p.value("collect", nlohmann::json::object());
    DatasetPlan d;
    d.job_id = job.id;
    d.task = p.value("task", "");
    d.rollouts =
        p.value("dataset", nlohmann::json::object()).value("rollouts", 0);
    d.episodes_per_rollout = collect.value("episodes_per_rollout", 128);
    d.steps_per_rollout = collect.value("steps_per_rollout", int64_t{0});
    const CatalogTask* t = catalog.Find(d.task);
    const int64_t limit = t != nullptr ? t->time_limit : 0;
    if (d.steps_per_rollout > 0) {
      d.transitions = d.rollouts * d.steps_per_rollout;
      if (limit > 0) {
        d.min_episodes =
            d.rollouts * ((d.steps_per_rollout + limit - 1) / limit);
      }
    } else {
      d.episodes = static_cast<int64_t>(d.rollouts) * d.episodes_per_rollout;
      d.transitions = d.episodes * limit;
      d.transitions_upper_bound = true;
    }
    out.push_back(std::move(d));
  }
  return out;
}

std::string SweepIdForName(const std::string& name) {
  return "sw-" + ShortHash(name, 12);
}

namespace {

using json = nlohmann::json;

constexpr int kSchemaVersion = 1;
// Sweep names appear in ids, paths and table columns; 128 is plenty.
constexpr size_t kMaxSweepNameBytes = 128;

struct Loc {
  int line = 0;
  int col = 0;
};

Loc LocOf(const YAML::Node& node) {
  YAML::Mark m = node.Mark();
  if (m.line < 0) return {};
  return {m.line + 1, m.column + 1};
}

enum class VType { kInt, kNumber, kBool, kString };

struct KeySpec {
  const char* key;
  VType type;
  json default_value;   // null = no default (optional, or required)
  double min = -1e300;  // inclusive lower bound for numbers
  std::vector<std::string> choices = {};  // for strings
  bool required = false;
  bool exclusive_min = false;
};

const std::vector<KeySpec>& SectionSpec(const std::string& section) {
  static const std::map<std::string, std::vector<KeySpec>> specs = {
      {"dataset",
       {{"rollouts", VType::kInt, nullptr, 1, {}, true},
        {"quality", VType::kString, "all", 0, {"all", "low", "high"}}}},
      {"collect",
       {{"episodes_per_rollout", VType::kInt, 128, 1},
        // Optional step budget per rollout (0 = off); no default, so files
        // without it keep their job ids.
        {"steps_per_rollout", VType::kInt, nullptr, 0},
        {"seed", VType::kInt, 0, 0}}},
      {"model",
       {{"embed_dim", VType::kInt, 512, 1},
        {"heads", VType::kInt, 4, 1},
        {"blocks", VType::kInt, 1, 1},
        {"decay_scaling", VType::kNumber, 0.8, 0, {}, false, true}}},
      {"train",
       {{"updates", VType::kInt, 60000, 1},
        {"batch_size", VType::kInt, 480, 1},
        {"seq_len", VType::kInt, 20, 1},
        {"eval_every", VType::kInt, 100, 1},
        {"eval_episodes", VType::kInt, 32, 1},
        {"checkpoint_every", VType::kInt, 1000, 1},
        {"lr", VType::kNumber, 1e-3, 0, {}, false, true},
        {"gamma", VType::kNumber, 0.99, 0},
        {"tau", VType::kNumber, 0.005, 0},
        {"max_grad_norm", VType::kNumber, 10.0, 0, {}, false, true},
        {"value_temp", VType::kNumber, 1000.0, 0, {}, false, true},
        {"policy_temp", VType::kNumber, 0.1, 0, {}, false, true},
        {"critic_coef", VType::kNumber, 1.0, 0},
        {"cql_alpha", VType::kNumber, 10.0, 0}}},
      {"ablations",
       {{"hl_gauss", VType::kBool, true},
        {"shuffle_agents", VType::kBool, true},
        {"balanced_batching", VType::kBool, true},
        // Optional (no default, so files without them keep their job ids).
        {"agent_id", VType::kBool, nullptr},
        {"obs_standardisation", VType::kBool, nullptr},
        {"zero_token_after_pad", VType::kBool, nullptr},
        {"task_sampling",
         VType::kString,
         nullptr,
         0,
         {"balanced", "one_task", "proportional"}}}},
      {"eval",
       {{"episodes", VType::kInt, 320, 1},
        {"checkpoint", VType::kString, "best", 0, {"best", "latest"}},
        {"seed", VType::kInt, 0, 0},
        // `on` and `env` are handled specially (a list that is not an axis;
        // a consistency check).
        {"on", VType::kString, nullptr},
        {"env", VType::kString, nullptr}}},
      {"resources",
       {{"train", VType::kString, "gpu", 0, {"gpu", "cpu"}},
        {"eval", VType::kString, "cpu", 0, {"gpu", "cpu"}},
        {"collect", VType::kString, "cpu", 0, {"gpu", "cpu"}}}},
      {"retries", {{"errors", VType::kInt, 3, 0}, {"lost", VType::kInt, 5, 0}}},
  };
  static const std::vector<KeySpec> empty;
  auto it = specs.find(section);
  return it == specs.end() ? empty : it->second;
}

// Sections whose list values are grid axes.
const std::vector<std::string>& AxisSections() {
  static const std::vector<std::string> s = {"dataset", "collect",   "model",
                                             "train",   "ablations", "eval"};
  return s;
}

const std::vector<std::string>& TopLevelKeys() {
  static const std::vector<std::string> k = {
      "name",        "description", "env",       "algorithms", "seeds",
      "train_tasks", "test_tasks",  "dataset",   "collect",    "model",
      "train",       "eval",        "grid",      "zip",        "list",
      "exclude",     "ablations",   "resources", "retries",    "priority",
      "extra",       "scales"};
  return k;
}

std::string DidYouMean(const std::string& word,
                       const std::vector<std::string>& candidates) {
  auto close = ClosestMatches(word, candidates, 1);
  if (close.empty()) return "";
  return " (did you mean '" + close[0] + "'?)";
}

// Converts a YAML scalar without a declared type: int, number, bool, string.
json GuessScalar(const YAML::Node& node) {
  const std::string& s = node.Scalar();
  if (node.Tag() != "!") {  // unquoted
    try {
      size_t pos = 0;
      long long v = std::stoll(s, &pos, 10);
      if (pos == s.size()) return v;
    } catch (...) {
    }
    try {
      size_t pos = 0;
      double v = std::stod(s, &pos);
      if (pos == s.size() && std::isfinite(v)) return v;
    } catch (...) {
    }
    if (s == "true" || s == "True" || s == "yes") return true;
    if (s == "false" || s == "False" || s == "no") return false;
    if (s == "null" || s == "~") return nullptr;
  }
  return s;
}

json YamlToJson(const YAML::Node& node) {
  switch (node.Type()) {
    case YAML::NodeType::Scalar:
      return GuessScalar(node);
    case YAML::NodeType::Sequence: {
      json arr = json::array();
      for (const auto& item : node) arr.push_back(YamlToJson(item));
      return arr;
    }
    case YAML::NodeType::Map: {
      json obj = json::object();
      for (const auto& kv : node)
        obj[kv.first.Scalar()] = YamlToJson(kv.second);
      return obj;
    }
    default:
      return nullptr;
  }
}

std::string Repr(const json& v) {
  return v.is_string() ? v.get<std::string>() : v.dump();
}

struct Assign {
  std::vector<std::string> path;  // e.g. {"train", "lr"}
  json value;
  Loc loc;
};

struct Point {
  std::vector<Assign> assigns;
  json labels = json::object();  // axis name -> label value
};

struct AxisGroup {
  std::vector<std::string> names;
  std::vector<Point> points;
  Loc loc;
};

class SweepParser {
 public:
  SweepParser(const std::string& file, const TaskCatalog& catalog,
              const ExpandOptions& options)
      : file_(file), catalog_(catalog), options_(options) {}

  absl::StatusOr<ExpandedSweep> Run(const std::string& text,
                                    std::vector<SweepProblem>* out_problems);

 private:
  void Error(Loc loc, const std::string& message) {
    problems_.push_back({loc.line, loc.col, message});
  }
  void Error(const YAML::Node& node, const std::string& message) {
    Error(LocOf(node), message);
  }

  // Typed conversion of one scalar; reports a problem and returns null.
  json Convert(const YAML::Node& node, const KeySpec& spec,
               const std::string& what);
  void ParseSection(const YAML::Node& node, const std::string& section);
  void ParseTopLevel(const YAML::Node& root);
  void ParseValueOrAxis(const YAML::Node& node, const std::string& key,
                        const std::string& what, const KeySpec& spec,
                        const std::string& empty_message);
  void ParseTasks(const YAML::Node& root);
  std::string ResolveTask(const YAML::Node& node, const std::string& what);
  void ParseGrid(const YAML::Node& node);
  void ParseZip(const YAML::Node& node);
  void ParseList(const YAML::Node& node);
  // Validates a "section.key" path; returns its SectionSpec or nullptr (problem
  // reported). `extra.*` paths return a generic spec.
  const KeySpec* ResolvePath(const YAML::Node& key_node,
                             std::vector<std::string>* path);
  void AddAxis(AxisGroup group) {
    for (const auto& n : group.names) {
      if (std::find(axis_names_.begin(), axis_names_.end(), n) !=
          axis_names_.end()) {
        Error(group.loc,
              "axis '" + n + "' is given twice; give each parameter one axis");
        return;
      }
      axis_names_.push_back(n);
    }
    groups_.push_back(std::move(group));
  }
  void CheckDuplicates(const std::vector<json>& values, const YAML::Node& node,
                       const std::string& axis);
  absl::StatusOr<ExpandedSweep> Expand();

  std::string file_;
  const TaskCatalog& catalog_;
  ExpandOptions options_;
  std::vector<SweepProblem> problems_;

  std::string name_;
  std::string env_;
  json base_ = json::object();
  std::map<std::string, Loc> base_locs_;  // "train.batch_size" -> loc
  std::vector<AxisGroup> groups_;
  std::vector<std::string> axis_names_;
  std::vector<std::string> test_tasks_;
  std::vector<std::string> eval_on_ = {"train", "test"};
  std::vector<std::pair<YAML::Node, json>> excludes_;
  int priority_ = 0;
  YAML::Node root_;
};

json SweepParser::Convert(const YAML::Node& node, const KeySpec& spec,
                          const std::string& what) {
  if (!node.IsScalar()) {
    Error(node, what + ": expected a single value");
    return nullptr;
  }
  json v;
  const std::string& s = node.Scalar();
  switch (spec.type) {
    case VType::kInt: {
      json g = GuessScalar(node);
      if (g.is_number_float() &&
          std::floor(g.get<double>()) == g.get<double>() &&
          std::fabs(g.get<double>()) < 9e15) {
        g = static_cast<long long>(g.get<double>());
      }
      if (!g.is_number_integer()) {
        Error(node, what + ": expected an integer, got '" + s + "'");
        return nullptr;
      }
      v = g;
      break;
    }
    case VType::kNumber: {
      json g = GuessScalar(node);
      if (!g.is_number()) {
        Error(node, what + ": expected a number, got '" + s + "'");
        return nullptr;
      }
      v = g.get<double>();
      break;
    }
    case VType::kBool: {
      json g = GuessScalar(node);
      if (!g.is_boolean()) {
        Error(node, what + ": expected true or false, got '" + s + "'");
        return nullptr;
      }
      v = g;
      break;
    }
    case VType::kString:
      v = s;
      if (!spec.choices.empty() &&
          std::find(spec.choices.begin(), spec.choices.end(), s) ==
              spec.choices.end()) {
        Error(node, what + ": '" + s + "' is not one of " +
                        absl::StrJoin(spec.choices, ", ") +
                        DidYouMean(s, spec.choices));
        return nullptr;
      }
      return v;
  }
  if (!v.is_number()) return v;
  const double d = v.get<double>();
  if (d < spec.min || (spec.exclusive_min && d == spec.min)) {
    std::ostringstream os;
    os << what << ": " << s << " must be "
       << (spec.exclusive_min ? "> " : ">= ") << spec.min;
    Error(node, os.str());
    return nullptr;
  }
  return v;
}

void SweepParser::CheckDuplicates(const std::vector<json>& values,
                                  const YAML::Node& node,
                                  const std::string& axis) {
  for (size_t i = 0; i < values.size(); ++i) {
    for (size_t j = 0; j < i; ++j) {
      if (!values[i].is_null() && values[i] == values[j]) {
        Error(node[i], "axis '" + axis + "' lists " + Repr(values[i]) +
                           " twice; each value once");
      }
    }
  }
}

void SweepParser::ParseSection(const YAML::Node& node,
                               const std::string& section) {
  const auto& specs = SectionSpec(section);
  json& obj = base_[section];
  if (!obj.is_object()) obj = json::object();
  // Defaults first.
  for (const auto& spec : specs) {
    if (!spec.default_value.is_null()) obj[spec.key] = spec.default_value;
  }
  if (!node) {
    for (const auto& spec : specs) {
      if (spec.required) {
        Error(Loc{1, 1}, "'" + section + "." + spec.key +
                             "' is required (add '" + section + ": {" +
                             spec.key + ": ...}')");
      }
    }
    return;
  }
  if (!node.IsMap()) {
    Error(node, "'" + section + "' must be a mapping of keys to values");
    return;
  }
  std::vector<std::string> known;
  for (const auto& spec : specs) known.push_back(spec.key);
  const bool axes_allowed =
      std::find(AxisSections().begin(), AxisSections().end(), section) !=
      AxisSections().end();
  for (const auto& kv : node) {
    const std::string key = kv.first.Scalar();
    const std::string path = section + "." + key;
    auto it = std::find_if(specs.begin(), specs.end(),
                           [&](const KeySpec& s) { return key == s.key; });
    if (it == specs.end()) {
      Error(kv.first, "unknown key '" + path + "'" + DidYouMean(key, known) +
                          "; free-form worker parameters go under 'extra:'");
      continue;
    }
    if (section == "eval" && key == "on") {
      eval_on_.clear();
      std::vector<YAML::Node> items;
      if (kv.second.IsSequence()) {
        for (const auto& item : kv.second) items.push_back(item);
      } else {
        items.push_back(kv.second);
      }
      if (items.empty())
        Error(kv.second, "eval.on is empty: give train, test or both");
      for (const auto& item : items) {
        std::string v = item.IsScalar() ? item.Scalar() : "";
        if (v != "train" && v != "test") {
          Error(item, "eval.on: '" + v + "' is not one of train, test" +
                          DidYouMean(v, {"train", "test"}));
        } else if (std::find(eval_on_.begin(), eval_on_.end(), v) ==
                   eval_on_.end()) {
          eval_on_.push_back(v);
        }
      }
      continue;
    }
    if (section == "eval" && key == "env") {
      if (kv.second.IsScalar() && !env_.empty() && kv.second.Scalar() != env_) {
        Error(kv.second, "eval.env '" + kv.second.Scalar() +
                             "' differs from env '" + env_ +
                             "': a policy trained on " + env_ +
                             " can only be evaluated on " + env_ + " tasks");
      }
      continue;
    }
    if (kv.second.IsSequence()) {
      if (!axes_allowed) {
        Error(
            kv.second,
            "'" + path + "' takes a single value (it cannot be a sweep axis)");
        continue;
      }
      AxisGroup group;
      group.names = {path};
      group.loc = LocOf(kv.second);
      std::vector<json> values;
      for (const auto& item : kv.second) {
        json v = Convert(item, *it, path);
        values.push_back(v);
        Point p;
        p.assigns.push_back({{section, key}, v, LocOf(item)});
        p.labels[path] = v;
        group.points.push_back(std::move(p));
      }
      if (values.empty()) {
        Error(kv.second, "empty axis '" + path + "': give at least one value");
        continue;
      }
      CheckDuplicates(values, kv.second, path);
      AddAxis(std::move(group));
      obj.erase(key);
    } else {
      json v = Convert(kv.second, *it, path);
      if (!v.is_null()) {
        obj[key] = v;
        base_locs_[path] = LocOf(kv.second);
      }
    }
  }
  // Required keys must be present as a value or an axis.
  for (const auto& spec : specs) {
    if (!spec.required) continue;
    const std::string path = section + "." + spec.key;
    bool as_axis = std::find(axis_names_.begin(), axis_names_.end(), path) !=
                   axis_names_.end();
    if (!obj.contains(spec.key) && !as_axis) {
      Error(node, "'" + path + "' is required");
    }
  }
}

std::string SweepParser::ResolveTask(const YAML::Node& node,
                                     const std::string& what) {
  if (!node.IsScalar()) {
    Error(node, what + ": expected a task name");
    return "";
  }
  std::string name = node.Scalar();
  std::string full =
      name.find('/') == std::string::npos ? env_ + "/" + name : name;
  std::string family = full.substr(0, full.find('/'));
  if (!env_.empty() && family != env_) {
    Error(node, what + ": task '" + name + "' belongs to env '" + family +
                    "', but the sweep's env is '" + env_ +
                    "'; train and eval tasks must come from one env");
    return "";
  }
  if (catalog_.Find(full) == nullptr) {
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
  return full;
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
      if (!t.empty()) test_tasks_.push_back(t);
    }
  } else {
    for (const auto* t : catalog_.TasksOf(env_, "test"))
      test_tasks_.push_back(t->name);
  }
  base_["test_tasks"] = test_tasks_;
  const std::set<std::string> test_set(test_tasks_.begin(), test_tasks_.end());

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
  if (!tr) {
    std::vector<std::string> all;
    for (const auto* t : catalog_.TasksOf(env_, "train"))
      all.push_back(t->name);
    base_["train_tasks"] = all;
    return;
  }
  if (tr.IsSequence()) {
    base_["train_tasks"] = parse_list(tr, "train_tasks");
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
    for (const auto* t : catalog_.TasksOf(env_, "train"))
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
    for (const auto& t : test_tasks_)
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
    base_["train_tasks"] = pool;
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

const KeySpec* SweepParser::ResolvePath(const YAML::Node& key_node,
                                        std::vector<std::string>* path) {
  static const KeySpec kFree{"extra", VType::kString, nullptr};
  const std::string key = key_node.Scalar();
  auto dot = key.find('.');
  std::string section = key.substr(0, dot);
  std::string sub = dot == std::string::npos ? "" : key.substr(dot + 1);
  std::vector<std::string> sections = AxisSections();
  sections.push_back("extra");
  if (std::find(sections.begin(), sections.end(), section) == sections.end() ||
      sub.empty()) {
    std::vector<std::string> all;
    for (const auto& s : AxisSections()) {
      for (const auto& spec : SectionSpec(s)) {
        if (std::string(spec.key) != "on" && std::string(spec.key) != "env") {
          all.push_back(s + "." + spec.key);
        }
      }
    }
    Error(key_node,
          "unknown parameter '" + key + "'" + DidYouMean(key, all) +
              "; axis parameters are <section>.<key> with section one of " +
              absl::StrJoin(sections, ", "));
    return nullptr;
  }
  *path = {section, sub};
  if (section == "extra") return &kFree;
  const auto& specs = SectionSpec(section);
  for (const auto& spec : specs) {
    if (sub == spec.key && sub != "on" && sub != "env") return &spec;
  }
  std::vector<std::string> known;
  for (const auto& spec : specs) known.push_back(spec.key);
  Error(key_node, "unknown parameter '" + key + "'" + DidYouMean(sub, known));
  return nullptr;
}

void SweepParser::ParseGrid(const YAML::Node& node) {
  if (!node.IsMap()) {
    Error(node,
          "grid: expected a mapping of <section>.<key> to a list of values");
    return;
  }
  for (const auto& kv : node) {
    std::vector<std::string> path;
    const KeySpec* spec = ResolvePath(kv.first, &path);
    if (!spec) continue;
    const std::string name = path[0] + "." + path[1];
    if (!kv.second.IsSequence() || kv.second.size() == 0) {
      Error(kv.second,
            "empty axis 'grid." + name + "': give a non-empty list of values");
      continue;
    }
    AxisGroup group;
    group.names = {name};
    group.loc = LocOf(kv.first);
    std::vector<json> values;
    for (const auto& item : kv.second) {
      json v = spec == nullptr || path[0] == "extra"
                   ? YamlToJson(item)
                   : Convert(item, *spec, "grid." + name);
      values.push_back(v);
      Point p;
      p.assigns.push_back({path, v, LocOf(item)});
      p.labels[name] = v;
      group.points.push_back(std::move(p));
    }
    CheckDuplicates(values, kv.second, "grid." + name);
    AddAxis(std::move(group));
  }
}

void SweepParser::ParseZip(const YAML::Node& node) {
  std::vector<YAML::Node> groups;
  if (node.IsMap()) {
    groups.push_back(node);
  } else if (node.IsSequence()) {
    for (const auto& g : node) groups.push_back(g);
  } else {
    Error(node,
          "zip: expected a mapping of <section>.<key> to equally long lists");
    return;
  }
  for (const auto& g : groups) {
    if (!g.IsMap() || g.size() == 0) {
      Error(
          g,
          "zip: each group is a non-empty mapping of <section>.<key> to lists");
      continue;
    }
    AxisGroup group;
    group.loc = LocOf(g);
    size_t len = 0;
    bool ok = true;
    for (const auto& kv : g) {
      std::vector<std::string> path;
      const KeySpec* spec = ResolvePath(kv.first, &path);
      if (!spec) {
        ok = false;
        continue;
      }
      const std::string name = path[0] + "." + path[1];
      if (!kv.second.IsSequence() || kv.second.size() == 0) {
        Error(kv.second,
              "empty axis 'zip." + name + "': give a non-empty list");
        ok = false;
        continue;
      }
      if (group.names.empty()) {
        len = kv.second.size();
        group.points.resize(len);
      } else if (kv.second.size() != len) {
        Error(kv.second,
              "zip: '" + name + "' has " + std::to_string(kv.second.size()) +
                  " values but '" + group.names[0] + "' has " +
                  std::to_string(len) + "; zipped lists must be equally long");
        ok = false;
        continue;
      }
      group.names.push_back(name);
      for (size_t i = 0; i < len; ++i) {
        json v = path[0] == "extra"
                     ? YamlToJson(kv.second[i])
                     : Convert(kv.second[i], *spec, "zip." + name);
        group.points[i].assigns.push_back({path, v, LocOf(kv.second[i])});
        group.points[i].labels[name] = v;
      }
    }
    if (ok) AddAxis(std::move(group));
  }
}

void SweepParser::ParseList(const YAML::Node& node) {
  if (!node.IsSequence() || node.size() == 0) {
    Error(node,
          "empty axis 'list': give a non-empty list of {<section>.<key>: "
          "value} points");
    return;
  }
  AxisGroup group;
  group.loc = LocOf(node);
  std::vector<std::string> keys;
  bool ok = true;
  for (size_t i = 0; i < node.size(); ++i) {
    const YAML::Node item = node[i];
    if (!item.IsMap() || item.size() == 0) {
      Error(item,
            "list: each point is a non-empty mapping of <section>.<key> to a "
            "value");
      ok = false;
      continue;
    }
    Point p;
    std::vector<std::string> these;
    for (const auto& kv : item) {
      std::vector<std::string> path;
      const KeySpec* spec = ResolvePath(kv.first, &path);
      if (!spec) {
        ok = false;
        continue;
      }
      const std::string name = path[0] + "." + path[1];
      json v = path[0] == "extra" ? YamlToJson(kv.second)
                                  : Convert(kv.second, *spec, "list." + name);
      p.assigns.push_back({path, v, LocOf(kv.second)});
      p.labels[name] = v;
      these.push_back(name);
    }
    std::sort(these.begin(), these.end());
    if (i == 0) {
      keys = these;
    } else if (these != keys) {
      Error(item, "list: every point must set the same parameters (" +
                      absl::StrJoin(keys, ", ") + ")");
      ok = false;
    }
    group.points.push_back(std::move(p));
  }
  group.names = keys;
  if (ok) AddAxis(std::move(group));
}

// yaml-cpp keeps the last of two equal keys silently; a sweep file with a
// repeated key is ambiguous, so every mapping is checked.
void CheckDuplicateKeys(const YAML::Node& node,
                        std::vector<SweepProblem>* problems) {
  if (node.IsMap()) {
    std::map<std::string, Loc> seen;
    for (const auto& kv : node) {
      if (kv.first.IsScalar()) {
        const Loc loc = LocOf(kv.first);
        auto [it, inserted] = seen.emplace(kv.first.Scalar(), loc);
        if (!inserted) {
          problems->push_back(
              {loc.line, loc.col,
               "duplicate key '" + kv.first.Scalar() + "' (first at line " +
                   std::to_string(it->second.line) + "); remove one of them"});
        }
      }
      CheckDuplicateKeys(kv.second, problems);
    }
  } else if (node.IsSequence()) {
    for (const auto& item : node) CheckDuplicateKeys(item, problems);
  }
}

// A top-level value that is either one value (base parameter `key`) or a
// list (a one-name axis `key`), e.g. `algorithms` and `seeds`.
void SweepParser::ParseValueOrAxis(const YAML::Node& node,
                                   const std::string& key,
                                   const std::string& what, const KeySpec& spec,
                                   const std::string& empty_message) {
  if (!node.IsSequence()) {
    base_[key] = Convert(node, spec, what);
    return;
  }
  AxisGroup g;
  g.names = {key};
  g.loc = LocOf(node);
  std::vector<json> values;
  for (const auto& item : node) {
    json v = Convert(item, spec, what);
    values.push_back(v);
    Point p;
    p.assigns.push_back({{key}, v, LocOf(item)});
    p.labels[key] = v;
    g.points.push_back(std::move(p));
  }
  if (values.empty()) {
    Error(node, empty_message);
    return;
  }
  CheckDuplicates(values, node, what);
  AddAxis(std::move(g));
}

void SweepParser::ParseTopLevel(const YAML::Node& root) {
  CheckDuplicateKeys(root, &problems_);
  if (const YAML::Node scales = root["scales"]) {
    if (!scales.IsMap()) {
      Error(scales,
            "scales: expected a mapping of scale name -> {dotted.key: value}");
    } else {
      for (const auto& kv : scales) {
        if (!kv.second.IsMap()) {
          Error(kv.second, "scales." + kv.first.Scalar() +
                               ": expected a mapping of dotted.key: value");
        }
      }
    }
  }
  for (const auto& kv : root) {
    const std::string key = kv.first.Scalar();
    if (std::find(TopLevelKeys().begin(), TopLevelKeys().end(), key) ==
        TopLevelKeys().end()) {
      Error(kv.first,
            "unknown key '" + key + "'" + DidYouMean(key, TopLevelKeys()));
    }
  }
  // name
  const YAML::Node name = root["name"];
  if (!name || !name.IsScalar() || name.Scalar().empty()) {
    Error(name ? LocOf(name) : Loc{1, 1},
          "'name' is required (a short identifier)");
  } else if (name.Scalar().size() > kMaxSweepNameBytes) {
    Error(name, absl::StrCat("name is ", name.Scalar().size(),
                             " characters; the limit is ", kMaxSweepNameBytes));
  } else {
    name_ = name.Scalar();
    for (char c : name_) {
      if (!(std::isalnum(static_cast<unsigned char>(c)) || c == '-' ||
            c == '_' || c == '.')) {
        // Escaped: the name may hold control bytes the terminal would run.
        Error(name, "name '" + absl::CHexEscape(name_) +
                        "': use letters, digits, '-', '_' and '.' only");
        break;
      }
    }
  }
  // env
  const YAML::Node env = root["env"];
  std::vector<std::string> envs = catalog_.Envs();
  if (!env || !env.IsScalar()) {
    Error(env ? LocOf(env) : Loc{1, 1},
          "'env' is required (one of " + absl::StrJoin(envs, ", ") + ")");
    return;
  }
  if (std::find(envs.begin(), envs.end(), env.Scalar()) == envs.end()) {
    Error(env, "unknown env '" + env.Scalar() + "'" +
                   DidYouMean(env.Scalar(), envs) +
                   "; known: " + absl::StrJoin(envs, ", "));
    return;
  }
  env_ = env.Scalar();
  base_["env"] = env_;

  // algorithms
  static const std::vector<std::string> kAlgos = {"oryx", "cql", "bc"};
  const YAML::Node algos = root["algorithms"];
  KeySpec algo_spec{"algorithm", VType::kString, nullptr, 0, kAlgos};
  if (!algos) {
    Error(Loc{1, 1}, "'algorithms' is required (a list of: oryx, cql, bc)");
  } else {
    ParseValueOrAxis(
        algos, "algorithm", "algorithms", algo_spec,
        "empty axis 'algorithms': give at least one of oryx, cql, bc");
  }
  // seeds
  const YAML::Node seeds = root["seeds"];
  KeySpec seed_spec{"seed", VType::kInt, nullptr, 0};
  if (!seeds) {
    base_["seed"] = 0;
  } else {
    ParseValueOrAxis(seeds, "seed", "seeds", seed_spec,
                     "empty axis 'seeds': give at least one seed");
  }

  ParseTasks(root);
  for (const char* section : {"dataset", "collect", "model", "train",
                              "ablations", "eval", "resources", "retries"}) {
    ParseSection(root[section], section);
  }
  if (root["grid"]) ParseGrid(root["grid"]);
  if (root["zip"]) ParseZip(root["zip"]);
  if (root["list"]) ParseList(root["list"]);
  if (const YAML::Node extra = root["extra"]) {
    if (!extra.IsMap()) {
      Error(
          extra,
          "extra: expected a mapping (free-form parameters passed to workers)");
    } else {
      base_["extra"] = YamlToJson(extra);
    }
  }
  if (const YAML::Node pr = root["priority"]) {
    json v = Convert(pr, KeySpec{"priority", VType::kInt, nullptr}, "priority");
    if (v.is_number_integer()) priority_ = v.get<int>();
  }
  if (const YAML::Node ex = root["exclude"]) {
    if (!ex.IsSequence()) {
      Error(ex, "exclude: expected a list of {axis: value} rules");
    } else {
      for (const auto& rule : ex) {
        if (!rule.IsMap() || rule.size() == 0) {
          Error(rule,
                "exclude: each rule is a mapping of axis names to values");
          continue;
        }
        json r = json::object();
        bool ok = true;
        for (const auto& kv : rule) {
          std::string axis = kv.first.Scalar();
          if (std::find(axis_names_.begin(), axis_names_.end(), axis) ==
              axis_names_.end()) {
            Error(kv.first, "exclude: '" + axis +
                                "' is not an axis of this sweep" +
                                DidYouMean(axis, axis_names_) +
                                "; axes: " + absl::StrJoin(axis_names_, ", "));
            ok = false;
            continue;
          }
          json v = YamlToJson(kv.second);
          r[axis] = v.is_array() ? v : json::array({v});
        }
        if (ok) excludes_.emplace_back(rule, r);
      }
    }
  }
}

// Sets config[path...] = value.
void ApplyAssign(json& config, const Assign& a) {
  json* cur = &config;
  for (size_t i = 0; i + 1 < a.path.size(); ++i) {
    json& next = (*cur)[a.path[i]];
    if (!next.is_object()) next = json::object();
    cur = &next;
  }
  (*cur)[a.path.back()] = a.value;
}

bool LabelMatches(const json& label, const json& candidates) {
  for (const auto& c : candidates) {
    if (c == label) return true;
    if (c.is_number() && label.is_number() &&
        c.get<double>() == label.get<double>())
      return true;
    if (c.is_string() && !label.is_string() &&
        c.get<std::string>() == label.dump())
      return true;
  }
  return false;
}

absl::StatusOr<ExpandedSweep> SweepParser::Expand() {
  ExpandedSweep out;
  out.name = name_;
  out.id = SweepIdForName(name_);
  out.env = env_;
  out.axes = axis_names_;

  // Count first (before materialising).
  double total = 1;
  for (const auto& g : groups_) total *= static_cast<double>(g.points.size());
  const double jobs_per_cell = 2;  // train + eval
  if (total * jobs_per_cell > static_cast<double>(options_.max_jobs)) {
    Error(Loc{1, 1}, "the sweep expands to " +
                         std::to_string(static_cast<long long>(total)) +
                         " cells (" +
                         std::to_string(static_cast<long long>(total * 2)) +
                         "+ jobs), more than the limit of " +
                         std::to_string(options_.max_jobs) +
                         " jobs; split it or shrink an axis");
    return absl::InvalidArgumentError("too large");
  }
  const json& res = base_["resources"];
  const std::string train_queue = res.value("train", "gpu");
  const std::string eval_queue = res.value("eval", "cpu");
  const std::string collect_queue = res.value("collect", "cpu");
  const int max_errors = base_["retries"].value("errors", 3);
  const int max_lost = base_["retries"].value("lost", 5);

  std::map<std::string, size_t> job_index;  // id -> index in out.jobs (collect)
  std::map<std::string, size_t> cell_index;  // id -> index in out.cells
  std::vector<ExpandedJob> collects, trains, evals;
  std::vector<size_t> exclude_hits(excludes_.size(), 0);
  std::set<std::pair<int, int>> batch_errors_reported;

  const size_t n_groups = groups_.size();
  std::vector<size_t> idx(n_groups, 0);
  const long long n_total = static_cast<long long>(total);
  // At most one train and one eval job per combination (capped: excludes may
  // drop most of a huge product).
  const size_t expected = static_cast<size_t>(std::min(n_total, 1LL << 16));
  trains.reserve(expected);
  evals.reserve(expected);
  out.cells.reserve(expected);
  for (long long c = 0; c < n_total; ++c) {
    // Decode combination c (last axis fastest).
    long long rem = c;
    for (size_t g = n_groups; g-- > 0;) {
      idx[g] = rem % groups_[g].points.size();
      rem /= groups_[g].points.size();
    }
    json config = base_;
    json labels = json::object();
    std::map<std::string, Loc> locs;
    for (size_t g = 0; g < n_groups; ++g) {
      const Point& p = groups_[g].points[idx[g]];
      for (const auto& a : p.assigns) {
        ApplyAssign(config, a);
        std::string path = a.path[0];
        for (size_t i = 1; i < a.path.size(); ++i) path += "." + a.path[i];
        locs[path] = a.loc;
      }
      for (auto it = p.labels.begin(); it != p.labels.end(); ++it)
        labels[it.key()] = it.value();
    }
    bool excluded = false;
    for (size_t e = 0; e < excludes_.size(); ++e) {
      const json& rule = excludes_[e].second;
      bool all = true;
      for (auto it = rule.begin(); it != rule.end(); ++it) {
        if (!labels.contains(it.key()) ||
            !LabelMatches(labels[it.key()], it.value())) {
          all = false;
          break;
        }
      }
      if (all) {
        ++exclude_hits[e];
        excluded = true;
      }
    }
    if (excluded) continue;

    // Per-cell checks.
    const auto& train_tasks = config["train_tasks"];
    const long long batch = config["train"].value("batch_size", 0LL);
    if (batch < static_cast<long long>(train_tasks.size())) {
      Loc loc = locs.count("train.batch_size") ? locs["train.batch_size"]
                : base_locs_.count("train.batch_size")
                    ? base_locs_["train.batch_size"]
                    : Loc{};
      if (batch_errors_reported
              .insert({static_cast<int>(batch),
                       static_cast<int>(train_tasks.size())})
              .second) {
        Error(loc, "train.batch_size " + std::to_string(batch) +
                       " is smaller than the " +
                       std::to_string(train_tasks.size()) +
                       " train tasks of a cell; every task needs at least one "
                       "sequence per "
                       "batch (raise batch_size or use fewer tasks)");
      }
      continue;
    }

    json eval_cfg = config["eval"];
    config.erase("eval");
    config.erase("resources");
    config.erase("retries");
    config["schema"] = kSchemaVersion;
    const std::string cell_id = ShortHash(config.dump());
    json cell_axes = json::object();
    json eval_axes = json::object();
    for (auto it = labels.begin(); it != labels.end(); ++it) {
      (it.key().rfind("eval.", 0) == 0 ? eval_axes : cell_axes)[it.key()] =
          it.value();
    }

    auto cit = cell_index.find(cell_id);
    if (cit == cell_index.end()) {
      ExpandedCell cell;
      cell.id = cell_id;
      cell.axes = cell_axes;
      cell.params = config;
      cell.train_job_id = "t-" + cell_id;
      // Collect jobs, one per train task x dataset variant.
      json datasets = json::array();
      std::vector<std::string> deps;
      for (const auto& task_json : train_tasks) {
        const std::string task = task_json.get<std::string>();
        json payload = {{"schema", kSchemaVersion},
                        {"kind", "collect"},
                        {"env", env_},
                        {"task", task},
                        {"split", "train"},
                        {"dataset", config["dataset"]},
                        {"collect", config["collect"]}};
        std::string id = "c-" + ShortHash(payload.dump());
        if (!job_index.count(id)) {
          ExpandedJob job;
          job.id = id;
          job.kind = JobKind::kCollect;
          job.queue = collect_queue;
          job.axes = json::object();
          job.payload = std::move(payload);  // not used below
          job.payload["job_id"] = id;
          job.priority = priority_;
          job.max_error_retries = max_errors;
          job.max_lost_retries = max_lost;
          job_index[id] = collects.size();
          collects.push_back(std::move(job));
        }
        deps.push_back(id);
        datasets.push_back({{"task", task},
                            {"collect_job", id},
                            {"input", "dataset/" + task}});
      }
      ExpandedJob train;
      train.id = cell.train_job_id;
      train.kind = JobKind::kTrain;
      train.queue = train_queue;
      train.depends_on = deps;
      train.cell_id = cell_id;
      train.axes = cell_axes;
      train.payload = config;
      train.payload["kind"] = "train";
      train.payload["cell_id"] = cell_id;
      train.payload["job_id"] = train.id;
      train.payload["datasets"] = datasets;
      train.priority = priority_;
      train.max_error_retries = max_errors;
      train.max_lost_retries = max_lost;
      trains.push_back(std::move(train));
      cell_index[cell_id] = out.cells.size();
      out.cells.push_back(std::move(cell));
      cit = cell_index.find(cell_id);
    }
    ExpandedCell& cell = out.cells[cit->second];
    // The eval job of this (cell, eval config).
    json tasks = json::array();
    for (const auto& split : eval_on_) {
      const json& list =
          split == "train" ? config["train_tasks"] : config["test_tasks"];
      for (const auto& t : list)
        tasks.push_back({{"task", t}, {"split", split}});
    }
    eval_cfg.erase("env");
    json eval_payload = {{"schema", kSchemaVersion},
                         {"kind", "eval"},
                         {"env", env_},
                         {"cell_id", cell_id},
                         {"train_job", cell.train_job_id},
                         {"algorithm", config["algorithm"]},
                         {"seed", config["seed"]},
                         {"model", config["model"]},
                         {"ablations", config["ablations"]},
                         {"train_tasks", config["train_tasks"]},
                         {"tasks", tasks},
                         {"episodes", eval_cfg["episodes"]},
                         {"checkpoint", eval_cfg["checkpoint"]},
                         {"eval_seed", eval_cfg["seed"]}};
    if (config.contains("extra")) eval_payload["extra"] = config["extra"];
    const std::string eval_id = "e-" + ShortHash(eval_payload.dump());
    if (std::find(cell.eval_job_ids.begin(), cell.eval_job_ids.end(),
                  eval_id) == cell.eval_job_ids.end()) {
      cell.eval_job_ids.push_back(eval_id);
      ExpandedJob ev;
      ev.id = eval_id;
      ev.kind = JobKind::kEval;
      ev.queue = eval_queue;
      ev.depends_on = {cell.train_job_id};
      ev.cell_id = cell_id;
      ev.axes = cell_axes;
      for (auto it = eval_axes.begin(); it != eval_axes.end(); ++it)
        ev.axes[it.key()] = it.value();
      ev.payload = std::move(eval_payload);  // not used below
      ev.payload["job_id"] = eval_id;
      ev.priority = priority_;
      ev.max_error_retries = max_errors;
      ev.max_lost_retries = max_lost;
      evals.push_back(std::move(ev));
    }
  }
  for (size_t e = 0; e < excludes_.size(); ++e) {
    if (exclude_hits[e] == 0) {
      Error(excludes_[e].first,
            "exclude: this rule matches no cell (check the values)");
    }
  }
  if (!problems_.empty()) return absl::InvalidArgumentError("problems");
  if (out.cells.empty()) {
    Error(Loc{1, 1}, "the sweep expands to no cells (every cell was excluded)");
    return absl::InvalidArgumentError("problems");
  }
  out.num_collect = static_cast<int>(collects.size());
  out.num_train = static_cast<int>(trains.size());
  out.num_eval = static_cast<int>(evals.size());
  out.jobs.reserve(collects.size() + trains.size() + evals.size());
  for (auto* v : {&collects, &trains, &evals}) {
    for (auto& j : *v) out.jobs.push_back(std::move(j));
  }
  std::vector<std::string> ids;
  ids.reserve(out.jobs.size());
  for (const auto& j : out.jobs) ids.push_back(j.id);
  std::sort(ids.begin(), ids.end());
  out.spec_hash = Sha256Hex(name_ + "\n" + absl::StrJoin(ids, "\n"));
  return out;
}

absl::StatusOr<ExpandedSweep> SweepParser::Run(
    const std::string& text, std::vector<SweepProblem>* out_problems) {
  absl::StatusOr<ExpandedSweep> result = absl::InvalidArgumentError("problems");
  // Bounded before any node tree is built (an alias bomb is ~1 KB of text).
  const auto limit = FindYamlLimitProblem(text, options_.yaml_limits);
  try {
    if (limit) {
      problems_.push_back({limit->line, limit->column, limit->message});
    } else if (root_ = YAML::Load(text); !root_ || root_.IsNull()) {
      Error(Loc{1, 1}, "the sweep file is empty");
    } else if (!root_.IsMap()) {
      Error(root_,
            "the sweep file must be a mapping (name:, env:, algorithms:, ...)");
    } else {
      ParseTopLevel(root_);
      if (problems_.empty()) result = Expand();
    }
  } catch (const YAML::Exception& e) {
    problems_.push_back(
        {e.mark.line + 1, e.mark.column + 1, "YAML syntax error: " + e.msg});
  } catch (const std::exception& e) {
    problems_.push_back(
        {0, 0, std::string("internal error while parsing: ") + e.what()});
  }
  std::stable_sort(
      problems_.begin(), problems_.end(), [](const auto& a, const auto& b) {
        return std::tie(a.line, a.column) < std::tie(b.line, b.column);
      });
  if (out_problems) *out_problems = problems_;
  if (problems_.empty() && result.ok()) return result;
  std::vector<std::string> lines;
  for (const auto& p : problems_) {
    lines.push_back(file_ + ":" + std::to_string(p.line) + ":" +
                    std::to_string(p.column) + ": " + p.message);
  }
  return absl::InvalidArgumentError(
      "sweep file rejected (" + std::to_string(problems_.size()) + " problem" +
      (problems_.size() == 1 ? "" : "s") + "; nothing was created):\n" +
      absl::StrJoin(lines, "\n"));
}

}  // namespace

absl::StatusOr<std::string> ApplySweepScale(const std::string& yaml_text,
                                            const std::string& scale,
                                            const std::string& file_name) {
  const std::string where = file_name.empty() ? "<sweep>" : file_name;
  if (absl::Status s = CheckYamlLimits(yaml_text, where); !s.ok()) return s;
  try {
    YAML::Node root = YAML::Load(yaml_text);
    if (!root.IsMap()) {
      return absl::InvalidArgumentError(where + ": not a sweep mapping");
    }
    const YAML::Node scales = root["scales"];
    std::vector<std::string> names;
    if (scales && scales.IsMap()) {
      for (const auto& kv : scales) names.push_back(kv.first.Scalar());
    }
    if (std::find(names.begin(), names.end(), scale) == names.end()) {
      return absl::InvalidArgumentError(
          where + ": no scale '" + scale + "' (the file defines: " +
          (names.empty() ? std::string("none") : absl::StrJoin(names, ", ")) +
          "; add it under 'scales:')");
    }
    for (const auto& kv : scales[scale]) {
      const std::string key = kv.first.Scalar();
      const auto dot = key.find('.');
      if (dot == std::string::npos || dot == 0 || dot + 1 == key.size()) {
        const Loc loc = LocOf(kv.first);
        return absl::InvalidArgumentError(
            where + ":" + std::to_string(loc.line) + ":" +
            std::to_string(loc.col) + ": scales." + scale + ": key '" + key +
            "' must be section.key, e.g. train.updates");
      }
      const std::string section = key.substr(0, dot);
      if (!root[section] || !root[section].IsMap())
        root[section] = YAML::Node(YAML::NodeType::Map);
      root[section][key.substr(dot + 1)] = YAML::Clone(kv.second);
    }
    root.remove("scales");
    YAML::Emitter out;
    out << root;
    return std::string("# ") + where + " with scale '" + scale + "'\n" +
           out.c_str() + "\n";
  } catch (const YAML::Exception& e) {
    return absl::InvalidArgumentError(
        where + ":" + std::to_string(e.mark.line + 1) + ":" +
        std::to_string(e.mark.column + 1) + ": YAML syntax error: " + e.msg);
  }
}

absl::StatusOr<ExpandedSweep> ParseAndExpandSweep(
    const std::string& yaml_text, const std::string& file_name,
    const TaskCatalog& catalog, const ExpandOptions& options,
    std::vector<SweepProblem>* problems) {
  SweepParser parser(file_name.empty() ? "<sweep>" : file_name, catalog,
                     options);
  return parser.Run(yaml_text, problems);
}

}  // namespace mtmarl::sweep

#include <algorithm>
#include <cmath>
#include <map>
#include <set>
#include <sstream>

#include "absl/status/status.h"
#include "absl/strings/escaping.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_join.h"
#include "common/sha256.h"
#include "envs/coverage/coverage.h"
#include "jobspec/collect_spec.h"
#include "jobspec/eval_spec.h"
#include "jobspec/key_error.h"
#include "jobspec/sweep_keys.h"
#include "jobspec/train_config.h"
#include "jobspec/yaml_json.h"
#include "server/sweep/sweep_parser.h"
#include "yaml-cpp/yaml.h"

namespace mtmarl::sweep::internal {

Loc LocOf(const YAML::Node& node) {
  YAML::Mark m = node.Mark();
  if (m.line < 0) return {};
  return {m.line + 1, m.column + 1};
}

std::string Repr(const json& v) {
  return v.is_string() ? v.get<std::string>() : v.dump();
}

using jobspec::YamlToJson;

namespace {
// Sweep names appear in ids, paths and table columns; 128 is plenty.
constexpr size_t kMaxSweepNameBytes = 128;
}  // namespace

// The sections of the jobs come from jobspec/sweep_keys.h (with the job
// structs' defaults); these two belong to the sweep file alone.
const std::vector<KeySpec>& SectionSpec(const std::string& section) {
  static const std::map<std::string, std::vector<KeySpec>> specs = {
      {"resources",
       {{"train", VType::kString, "gpu", 0, {"gpu", "cpu"}},
        {"eval", VType::kString, "cpu", 0, {"gpu", "cpu"}},
        {"collect", VType::kString, "cpu", 0, {"gpu", "cpu"}}}},
      {"retries", {{"errors", VType::kInt, 3, 0}, {"lost", VType::kInt, 5, 0}}},
  };
  const std::vector<KeySpec>& job = jobspec::JobSweepKeys(section);
  if (!job.empty()) return job;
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

// One typing rule for YAML scalars (jobspec/yaml_json.h).
json GuessScalar(const YAML::Node& node) {
  return jobspec::YamlScalarToJson(node);
}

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
  json& obj = out_.base[section];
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
      out_.eval_on.clear();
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
        } else if (std::find(out_.eval_on.begin(), out_.eval_on.end(), v) ==
                   out_.eval_on.end()) {
          out_.eval_on.push_back(v);
        }
      }
      continue;
    }
    if (section == "dataset" && key == "import") {
      ParseDatasetImport(kv.second);
      continue;
    }
    if (section == "eval" && key == "env") {
      if (kv.second.IsScalar() && !out_.env.empty() &&
          kv.second.Scalar() != out_.env) {
        Error(kv.second,
              "eval.env '" + kv.second.Scalar() + "' differs from env '" +
                  out_.env + "': a policy trained on " + out_.env +
                  " can only be evaluated on " + out_.env + " tasks");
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
        out_.base_locs[path] = LocOf(kv.second);
      }
    }
  }
  // Required keys must be present as a value or an axis. With imports,
  // `dataset.rollouts` is needed only by the tasks that are collected: the
  // expander checks it per cell.
  if (section == "dataset") out_.dataset_loc = LocOf(node);
  const bool defer_rollouts = section == "dataset" && node["import"];
  for (const auto& spec : specs) {
    if (!spec.required) continue;
    if (defer_rollouts && std::string(spec.key) == "rollouts") continue;
    const std::string path = section + "." + spec.key;
    bool as_axis = std::find(out_.axis_names.begin(), out_.axis_names.end(),
                             path) != out_.axis_names.end();
    if (!obj.contains(spec.key) && !as_axis) {
      Error(node, "'" + path + "' is required");
    }
  }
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
        if (std::string(spec.key) != "on" && std::string(spec.key) != "env" &&
            std::string(spec.key) != "import") {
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
  if (section == "dataset" && sub == "import") {
    Error(key_node,
          "dataset.import cannot be a sweep axis: give one mapping "
          "task: PATH under 'dataset:'");
    return nullptr;
  }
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
    out_.base[key] = Convert(node, spec, what);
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
  CheckDuplicateKeys(root, &problems_.items());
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
    out_.name = name.Scalar();
    for (char c : out_.name) {
      if (!(std::isalnum(static_cast<unsigned char>(c)) || c == '-' ||
            c == '_' || c == '.')) {
        // Escaped: the name may hold control bytes the terminal would run.
        Error(name, "name '" + absl::CHexEscape(out_.name) +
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
  out_.env = env.Scalar();
  out_.base["env"] = out_.env;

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
    out_.base["seed"] = 0;
  } else {
    ParseValueOrAxis(seeds, "seed", "seeds", seed_spec,
                     "empty axis 'seeds': give at least one seed");
  }

  ParseTasks(root);
  DefaultTestTasksToVariant(root);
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
      out_.base["extra"] = YamlToJson(extra);
    }
  }
  if (const YAML::Node pr = root["priority"]) {
    json v = Convert(pr, KeySpec{"priority", VType::kInt, nullptr}, "priority");
    if (v.is_number_integer()) out_.priority = v.get<int>();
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
          if (std::find(out_.axis_names.begin(), out_.axis_names.end(), axis) ==
              out_.axis_names.end()) {
            Error(kv.first,
                  "exclude: '" + axis + "' is not an axis of this sweep" +
                      DidYouMean(axis, out_.axis_names) +
                      "; axes: " + absl::StrJoin(out_.axis_names, ", "));
            ok = false;
            continue;
          }
          json v = YamlToJson(kv.second);
          r[axis] = v.is_array() ? v : json::array({v});
        }
        if (ok) out_.excludes.emplace_back(LocOf(rule), r);
      }
    }
  }
}

void ParseSweepRoot(const YAML::Node& root, const TaskCatalog& catalog,
                    ParsedSweep* out, Problems* problems) {
  SweepParser(catalog, *out, *problems).ParseTopLevel(root);
}

}  // namespace mtmarl::sweep::internal

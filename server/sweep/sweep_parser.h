// File: server/sweep/sweep_parser.h
//
// Internal to mtmarl_sweep: the parser class behind ParseSweepRoot
// (sweep_parse.h), whose methods live in sweep_parse.cc (top level,
// sections, axes) and sweep_tasks.cc (train_tasks and test_tasks), and the
// helpers they share. One parser per file being parsed; not thread-safe.
#ifndef MTMARL_SERVER_SWEEP_SWEEP_PARSER_H_
#define MTMARL_SERVER_SWEEP_SWEEP_PARSER_H_

#include <algorithm>
#include <string>
#include <vector>

#include "jobspec/sweep_keys.h"
#include "server/sweep/sweep_parse.h"

namespace mtmarl::sweep::internal {

using jobspec::KeySpec;
using VType = jobspec::ValueType;

// The keys of a section: the jobs' from jobspec/sweep_keys.h, plus
// `resources` and `retries`.
const std::vector<KeySpec>& SectionSpec(const std::string& section);
// Sections whose list values are grid axes.
const std::vector<std::string>& AxisSections();
const std::vector<std::string>& TopLevelKeys();
// " (did you mean 'x'?)" for the closest candidate, or "".
std::string DidYouMean(const std::string& word,
                       const std::vector<std::string>& candidates);
// One typing rule for YAML scalars (jobspec/yaml_json.h).
json GuessScalar(const YAML::Node& node);

class SweepParser {
 public:
  SweepParser(const TaskCatalog& catalog, ParsedSweep& out, Problems& problems)
      : catalog_(catalog), out_(out), problems_(problems) {}

  void ParseTopLevel(const YAML::Node& root);

 private:
  void Error(Loc loc, const std::string& message) {
    problems_.Error(loc, message);
  }
  void Error(const YAML::Node& node, const std::string& message) {
    problems_.Error(node, message);
  }

  // Typed conversion of one scalar; reports a problem and returns null.
  json Convert(const YAML::Node& node, const KeySpec& spec,
               const std::string& what);
  void ParseSection(const YAML::Node& node, const std::string& section);
  void ParseValueOrAxis(const YAML::Node& node, const std::string& key,
                        const std::string& what, const KeySpec& spec,
                        const std::string& empty_message);
  void ParseTasks(const YAML::Node& root);
  // Without a `test_tasks` key, the default test split of a sweep whose
  // tasks are an observation variant (LBF "-grid") is that variant's twins.
  void DefaultTestTasksToVariant(const YAML::Node& root);
  // `dataset.import` (sweep_import.cc).
  void ParseDatasetImport(const YAML::Node& node);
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
      if (std::find(out_.axis_names.begin(), out_.axis_names.end(), n) !=
          out_.axis_names.end()) {
        Error(group.loc,
              "axis '" + n + "' is given twice; give each parameter one axis");
        return;
      }
      out_.axis_names.push_back(n);
    }
    out_.groups.push_back(std::move(group));
  }
  void CheckDuplicates(const std::vector<json>& values, const YAML::Node& node,
                       const std::string& axis);

  const TaskCatalog& catalog_;
  ParsedSweep& out_;
  Problems& problems_;
  // The observation variant of the first task named (CatalogTask::variant)
  // and that task: every task of a sweep must share it.
  std::string variant_;
  std::string variant_task_;
};

}  // namespace mtmarl::sweep::internal

#endif  // MTMARL_SERVER_SWEEP_SWEEP_PARSER_H_

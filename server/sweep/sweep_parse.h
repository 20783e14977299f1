// File: server/sweep/sweep_parse.h
//
// Internal to mtmarl_sweep (not for other libraries): the parsed form of a
// sweep file that the parser (sweep_parse.cc) hands to the expander
// (sweep_expand.cc), and the problem list both report into. The public API
// is server/sweep/sweep.h. Plain data; thread-compatible.
#ifndef MTMARL_SERVER_SWEEP_SWEEP_PARSE_H_
#define MTMARL_SERVER_SWEEP_SWEEP_PARSE_H_

#include <map>
#include <string>
#include <utility>
#include <vector>

#include "absl/status/statusor.h"
#include "nlohmann/json.hpp"
#include "server/sweep/sweep.h"
#include "server/sweep/task_catalog.h"
#include "yaml-cpp/yaml.h"

namespace mtmarl::sweep::internal {

using json = nlohmann::json;

// Version of the payloads' layout, written into every payload.
inline constexpr int kSchemaVersion = 1;

// 1-based line and column in the sweep file; 0 = unknown.
struct Loc {
  int line = 0;
  int col = 0;
};
Loc LocOf(const YAML::Node& node);

// A value for messages: strings bare, everything else as JSON.
std::string Repr(const json& v);

// One parameter set by an axis point: config[path...] = value.
struct Assign {
  std::vector<std::string> path;  // e.g. {"train", "lr"}
  json value;
  Loc loc;
};

struct Point {
  std::vector<Assign> assigns;
  json labels = json::object();  // axis name -> label value
};

// One axis (or several zipped ones) and its points.
struct AxisGroup {
  std::vector<std::string> names;
  std::vector<Point> points;
  Loc loc;
};

class Problems {
 public:
  void Error(Loc loc, const std::string& message) {
    items_.push_back({loc.line, loc.col, message});
  }
  void Error(const YAML::Node& node, const std::string& message) {
    Error(LocOf(node), message);
  }
  bool empty() const { return items_.empty(); }
  std::vector<SweepProblem>& items() { return items_; }

 private:
  std::vector<SweepProblem> items_;
};

// One entry of `dataset.import` (docs/sweep-file.md, 'Imported datasets').
struct DatasetImport {
  std::string task;  // full name, "lbf/8x8-2p-2f"; empty for the scalar form
  std::string ref;   // "sha256:<64 hex>" or a path (refused at expansion)
  Loc loc;           // of the value
  Loc key_loc;       // of the task key (the value's, for the scalar form)
};

// What the parser found: the base configuration (defaults and scalars, in
// the job vocabulary) and the axes to expand over it.
struct ParsedSweep {
  std::string name;
  std::string env;
  json base = json::object();
  std::map<std::string, Loc> base_locs;  // "train.batch_size" -> loc
  std::vector<AxisGroup> groups;
  std::vector<std::string> axis_names;
  std::vector<std::string> test_tasks;
  std::vector<std::string> eval_on = {"train", "test"};
  std::vector<std::pair<Loc, json>> excludes;  // rule location, rule
  int priority = 0;
  // `dataset.import`: per task (mapping form), or one entry with an empty
  // task (scalar form: the one train task of every cell). Not in `base`:
  // the expander writes each cell's own imports into its `dataset`.
  std::vector<DatasetImport> imports;
  // Where `dataset` is, for "dataset.rollouts is required" when a collected
  // task needs it (the parser defers that check when there are imports).
  Loc dataset_loc;
};

// Parses the root mapping of a sweep file into `out`, reporting every
// problem (the file is read as a whole).
void ParseSweepRoot(const YAML::Node& root, const TaskCatalog& catalog,
                    ParsedSweep* out, Problems* problems);

// Expands a parse without problems into cells and jobs, validating every
// cell with the job parsers (jobspec/). INVALID_ARGUMENT when it reported a
// problem.
absl::StatusOr<ExpandedSweep> ExpandSweep(const ParsedSweep& sweep,
                                          const ExpandOptions& options,
                                          Problems* problems);

}  // namespace mtmarl::sweep::internal

#endif  // MTMARL_SERVER_SWEEP_SWEEP_PARSE_H_

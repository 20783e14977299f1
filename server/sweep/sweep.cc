#include "server/sweep/sweep.h"

#include <algorithm>
#include <string>
#include <tuple>
#include <vector>

#include "absl/strings/str_join.h"
#include "common/sha256.h"
#include "server/sweep/sweep_parse.h"
#include "server/sweep/yaml_limits.h"
#include "yaml-cpp/yaml.h"

// The entry points: bounds the text, parses (sweep_parse.cc), expands
// (sweep_expand.cc) and renders every problem as file:line:col.
namespace mtmarl::sweep {

const char* JobKindName(JobKind kind) {
  switch (kind) {
    case JobKind::kCollect:
      return "collect";
    case JobKind::kTrain:
      return "train";
    case JobKind::kEval:
      return "eval";
    case JobKind::kImport:
      return "import";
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

absl::StatusOr<ExpandedSweep> ParseAndExpandSweep(
    const std::string& text, const std::string& file_name,
    const TaskCatalog& catalog, const ExpandOptions& options,
    std::vector<SweepProblem>* out_problems) {
  const std::string file = file_name.empty() ? "<sweep>" : file_name;
  internal::Problems problems;
  internal::ParsedSweep parsed;
  YAML::Node root;
  absl::StatusOr<ExpandedSweep> result = absl::InvalidArgumentError("problems");
  // Bounded before any node tree is built (an alias bomb is ~1 KB of text).
  const auto limit = FindYamlLimitProblem(text, options.yaml_limits);
  try {
    if (limit) {
      problems.items().push_back({limit->line, limit->column, limit->message});
    } else if (root = YAML::Load(text); !root || root.IsNull()) {
      problems.Error(internal::Loc{1, 1}, "the sweep file is empty");
    } else if (!root.IsMap()) {
      problems.Error(
          root,
          "the sweep file must be a mapping (name:, env:, algorithms:, ...)");
    } else {
      internal::ParseSweepRoot(root, catalog, &parsed, &problems);
      if (problems.empty()) {
        result = internal::ExpandSweep(parsed, options, &problems);
      }
    }
  } catch (const YAML::Exception& e) {
    problems.items().push_back(
        {e.mark.line + 1, e.mark.column + 1, "YAML syntax error: " + e.msg});
  } catch (const std::exception& e) {
    problems.items().push_back(
        {0, 0, std::string("internal error while parsing: ") + e.what()});
  }
  std::stable_sort(problems.items().begin(), problems.items().end(),
                   [](const auto& a, const auto& b) {
                     return std::tie(a.line, a.column) <
                            std::tie(b.line, b.column);
                   });
  if (out_problems) *out_problems = problems.items();
  if (problems.empty() && result.ok()) return result;
  std::vector<std::string> lines;
  for (const auto& p : problems.items()) {
    lines.push_back(file + ":" + std::to_string(p.line) + ":" +
                    std::to_string(p.column) + ": " + p.message);
  }
  return absl::InvalidArgumentError(
      "sweep file rejected (" + std::to_string(problems.items().size()) +
      " problem" + (problems.items().size() == 1 ? "" : "s") +
      "; nothing was created):\n" + absl::StrJoin(lines, "\n"));
}

}  // namespace mtmarl::sweep

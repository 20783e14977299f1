// File: server/sweep/sweep.h
//
// The sweep-file parser and expander (library mtmarl_sweep), shared by
// mtcoord (Submit) and `mtctl submit --dry-run`. A sweep file
// (YAML, docs/sweep-file.md) is validated as a whole — every problem is listed
// as `file:line:col: message` — and expanded into cells (one training
// configuration each) and jobs: collect jobs (one per task x dataset variant,
// deduplicated by content hash), import jobs (one per dataset the file
// imports, `dataset.import`), one train job per cell (depending on its
// collect and import jobs) and eval jobs (depending on their train job).
//
// Identity is content-addressed: cell id = hash(canonical training params),
// job ids = hash(payload), so expanding the same file twice gives the same ids
// and re-submitting never duplicates work.
//
// Pure functions; thread-safe. No I/O besides reading the given text.
#ifndef MTMARL_SERVER_SWEEP_SWEEP_H_
#define MTMARL_SERVER_SWEEP_SWEEP_H_

#include <cstdint>
#include <string>
#include <utility>
#include <vector>

#include "absl/status/statusor.h"
#include "nlohmann/json.hpp"
#include "server/sweep/task_catalog.h"
#include "server/sweep/yaml_limits.h"

namespace mtmarl::sweep {

// Job kinds as strings in payloads and the index: "collect", "train", "eval",
// "import" (the values of v1::JobKind).
enum class JobKind { kCollect = 1, kTrain = 2, kEval = 3, kImport = 4 };
const char* JobKindName(JobKind kind);

// One problem in a sweep file (1-based line/column; 0 = unknown).
struct SweepProblem {
  int line = 0;
  int column = 0;
  std::string message;
};

struct ExpandedJob {
  std::string id;  // "c-<16 hex>", "i-<16 hex>", "t-<cell id>", "e-<16 hex>"
  JobKind kind = JobKind::kCollect;
  std::string queue;  // "gpu" | "cpu"
  std::vector<std::string> depends_on;
  std::string cell_id;  // empty for collect and import
  nlohmann::json
      axes;  // axis -> value of the cell (eval: + eval axes); {} for collect
  nlohmann::json payload;  // what the worker receives (docs/coordinator.md)
  int priority = 0;
  int max_error_retries = 3;
  int max_lost_retries = 5;
};

struct ExpandedCell {
  std::string id;         // 16 hex
  nlohmann::json axes;    // axis -> value
  nlohmann::json params;  // canonical training parameters
  std::string train_job_id;
  std::vector<std::string> eval_job_ids;
};

struct ExpandedSweep {
  std::string name;
  std::string id;  // "sw-<12 hex of sha256(name)>"
  std::string env;
  std::string spec_hash;          // sha256 over the sorted job ids
  std::vector<std::string> axes;  // axis names in expansion order
  std::vector<ExpandedCell> cells;
  // Topological order: import jobs, collect jobs, then train, then eval.
  std::vector<ExpandedJob> jobs;
  int num_collect = 0, num_train = 0, num_eval = 0, num_import = 0;
};

struct ExpandOptions {
  // Reject sweeps that expand to more jobs than this.
  int64_t max_jobs = 500000;
  // Bounds checked on the text before it is parsed into nodes.
  YamlLimits yaml_limits;
};

// Parses and validates `yaml_text`; on any problem returns INVALID_ARGUMENT
// whose message lists every problem, one per line, "file:line:col: message",
// and fills `problems` when given. `file_name` is used in the messages.
absl::StatusOr<ExpandedSweep> ParseAndExpandSweep(
    const std::string& yaml_text, const std::string& file_name,
    const TaskCatalog& catalog, const ExpandOptions& options = {},
    std::vector<SweepProblem>* problems = nullptr);

// Applies the named override set of the file's `scales:` section (e.g.
// `scales: {cpu: {train.updates: 400, model.embed_dim: 32}}`, used as
// `mtctl submit FILE --scale cpu`) and returns the rewritten YAML text without
// `scales:`. INVALID_ARGUMENT for an unknown scale or a malformed override.
absl::StatusOr<std::string> ApplySweepScale(const std::string& yaml_text,
                                            const std::string& scale,
                                            const std::string& file_name);

// What one collect job of an expanded sweep records (per task); the dry run
// of `mtctl submit` prints it.
struct DatasetPlan {
  std::string job_id;
  std::string task;
  int rollouts = 0;
  int episodes_per_rollout = 0;
  int64_t steps_per_rollout = 0;  // 0 = no step budget
  // Without a step budget: exactly rollouts * episodes_per_rollout. With one
  // the count is decided while collecting: 0 here, and min_episodes =
  // rollouts * ceil(budget / time limit) (no episode is longer than the time
  // limit; 0 when the catalog has none).
  int64_t episodes = 0;
  int64_t min_episodes = 0;
  // With a step budget: rollouts * steps_per_rollout, a lower bound (each
  // rollout overshoots by less than one episode). Without one: the upper
  // bound episodes * time limit (0 when the catalog has no time limit).
  int64_t transitions = 0;
  bool transitions_upper_bound = false;
};
std::vector<DatasetPlan> PlanDatasets(const ExpandedSweep& sweep,
                                      const TaskCatalog& catalog);

// One value of a file's `dataset.import`, as written in its text: what
// `mtctl submit` reads to pack and upload each path and to put the digest in
// its place before the text is sent (so the coordinator and the stored
// sweep see digests only; the lines of the file are unchanged, columns
// after a replaced value on its line shift).
struct DatasetImportRef {
  // "lbf/8x8-2p-2f" (the key, with the file's env when it has no '/');
  // empty for the scalar form (the one train task of every cell).
  std::string task;
  std::string env;  // the file's `env`
  std::string ref;  // the value: "sha256:<64 hex>" or a path
  bool is_path = false;
  int line = 0, column = 0;  // 1-based, of the value
  // Paths only: the value's bytes in the text, quotes included.
  size_t offset = 0, length = 0;
};
// The refs of `text` in file order; none when the text has no
// `dataset.import` or does not parse (ParseAndExpandSweep reports that).
// INVALID_ARGUMENT ("file:line:col: ...") for a path written so that its
// extent in the text is unclear (an alias, a block or multi-line scalar).
absl::StatusOr<std::vector<DatasetImportRef>> FindDatasetImports(
    const std::string& text, const std::string& file_name);
// `text` with each ref's value replaced by its digest (double-quoted).
std::string ReplaceDatasetImports(
    std::string text,
    std::vector<std::pair<DatasetImportRef, std::string>> replacements);

// The sweep id for a sweep name.
std::string SweepIdForName(const std::string& name);

}  // namespace mtmarl::sweep

#endif  // MTMARL_SERVER_SWEEP_SWEEP_H_

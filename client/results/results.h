// File: client/results/results.h
//
// The aggregation behind `mtctl results`. Input: one EvalRow per (eval job ×
// task) as the coordinator stores it. Output: a Table.
//
//   1. rows are filtered (--env, --sweep, --algo, --split, --where);
//   2. per (group, seed) the value is the mean of the metric over the split's
//      tasks (with --by-task: the task's own value);
//   3. per group: n seeds, mean, std (ddof 1), stderr, 95% CI (Student t);
//      a group lacking some of its sweep's seeds is flagged (`missing_seeds`),
//      as is a seed that has fewer tasks than the group's others, and a group
//      whose rows come from more than one commit ("mixed commits").
// Default group-by: every sweep axis except seed, i.e. `algo` plus every
// parameter whose value varies across the selected rows, plus `split`.
// Pure functions; thread-safe.
#ifndef MTMARL_CLIENT_RESULTS_RESULTS_H_
#define MTMARL_CLIENT_RESULTS_RESULTS_H_

#include <cstdint>
#include <map>
#include <optional>
#include <set>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "client/results/output.h"
#include "nlohmann/json.hpp"

namespace mtmarl::ctl {

struct EvalRow {
  std::string sweep;      // sweep name (or id when unnamed)
  std::string job;        // eval job id
  std::string train_job;  // the train job whose checkpoint was evaluated
  std::string env;        // "lbf"
  std::string algo;       // "oryx"
  int64_t seed = 0;
  std::string task;        // task name within the env, e.g. "12x12-4p-5f"
  std::string split;       // "train" | "test"
  double normalized = 0;   // mean return / reference return of the task
  double mean_return = 0;  // raw mean episode return
  double std_return = 0;   // std of the episode returns
  int64_t episodes = 0;    // episodes evaluated (320 for the absolute metric)
  std::string checkpoint;  // checkpoint id evaluated
  // Which code and machine produced the row: the eval attempt's provenance
  // (commit, dirty, build_type, compiler, libraries, host, threads, device);
  // an empty object for rows of an older coordinator or worker.
  nlohmann::json provenance = nlohmann::json::object();
  // The cell's sweep axes other than algo and seed, e.g. {"train_tasks": 5,
  // "dataset.rollouts": 244, "model.embed_dim": 64, "train.lr": 0.001}.
  std::map<std::string, nlohmann::json> params;
};

struct ResultsOptions {
  std::optional<std::string> env, sweep, algo;
  // "test" (default), "train" or "all".
  std::string split = "test";
  // Empty: the default (algo + varying params); `split` is always added when
  // more than one split is selected.
  std::vector<std::string> group_by;
  bool by_task = false;
  std::string where;
  // "normalized" (default) or "return".
  std::string metric = "normalized";
  bool raw = false;
  // --pivot rows=a[,b],cols=c[,d]: empty = long form.
  std::vector<std::string> pivot_rows, pivot_cols;
  // Seeds each sweep was submitted with (for the missing-seed flag). A sweep
  // absent here is assumed to expect the union of the seeds seen in it.
  std::map<std::string, std::set<int64_t>> expected_seeds;
};

// Parses "rows=a,b,cols=c" (also "rows=a;cols=c") into the two lists.
absl::Status ParsePivot(const std::string& spec, std::vector<std::string>* rows,
                        std::vector<std::string>* cols);

// The field a record exposes to --where / --group-by: "algo" (alias
// "algorithm", the sweep axis name), "seed", "task",
// "split", "env", "sweep", "job", "train_job", "checkpoint", "episodes",
// "normalized", "return", the provenance fields "commit" (12 hex digits,
// "-dirty" when the tree was dirty, "unknown" when not recorded), "host",
// "device", "build_type", and each param by name (also as "param.<name>").
std::optional<nlohmann::json> RowField(const EvalRow& row,
                                       const std::string& field);
std::set<std::string> KnownFields(const std::vector<EvalRow>& rows);

// Runs the pipeline. INVALID_ARGUMENT on a bad --where/--group-by/--pivot;
// NOT_FOUND when no row matches the filters (so the CLI exits non-zero).
absl::StatusOr<Table> ComputeResults(const std::vector<EvalRow>& rows,
                                     const ResultsOptions& options);

// One eval job of a sweep as `mtctl jobs` lists it.
struct EvalJobState {
  nlohmann::json axes;  // the cell's axes (with seed)
  std::string state;    // "SUCCEEDED", "FAILED", ...
};

// Cells (axes without seed) none of whose eval jobs SUCCEEDED while at least
// one ended FAILED, UPSTREAM_FAILED or CANCELLED: they have no row in a
// results table. One warning line per cell, naming the sweep, the cell's
// axes and how many eval jobs ended so.
std::vector<std::string> CellsWithoutResults(
    const std::string& sweep, const std::vector<EvalJobState>& eval_jobs);

}  // namespace mtmarl::ctl

#endif  // MTMARL_CLIENT_RESULTS_RESULTS_H_

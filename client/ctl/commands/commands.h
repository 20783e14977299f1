// File: client/ctl/commands/commands.h
//
// The mtctl commands (docs/cli.md), one function each: parsed options in,
// output on the Session's streams, an absl::Status out (ExitCodeFor maps it
// to the exit code). main.cc only wires CLI11 to these. Grouped by area:
//   sweeps.cc     submit, status (and the --wait / --watch progress)
//   jobs.cc       jobs, job, logs, metrics, cancel/pause/resume, retry,
//                 workers, checkpoints
//   results.cc    results, report, coverage, plan-coverage
//   cluster.cc    up, down, artifacts get
// The pure pieces (option validation, tables, progress lines) are declared
// below the commands so that commands_test.cc can check them without a
// coordinator. Same threading as Session.
#ifndef MTMARL_CLIENT_CTL_COMMANDS_COMMANDS_H_
#define MTMARL_CLIENT_CTL_COMMANDS_COMMANDS_H_

#include <map>
#include <set>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "client/ctl/commands/session.h"
#include "client/results/output.h"
#include "client/results/results.h"
#include "mtmarl/v1/coordinator.pb.h"

namespace mtmarl::ctl {

// ------------------------------------------------------------------ sweeps

struct SubmitOptions {
  std::string file;  // the sweep file (docs/sweep-file.md)
  bool dry_run = false;
  bool wait = false;
  std::string request_id;
  bool extend = false;
  std::string scale;  // --scale NAME: the file's `scales:` override set
};
absl::Status CmdSubmit(Session& session, const SubmitOptions& options);

// One dataset a sweep file imports (`dataset.import`; docs/sweep-file.md,
// 'Imported datasets'), as `mtctl submit` handled it.
struct ImportedDataset {
  std::string task;  // "lbf/8x8-2p-2f"; empty for the scalar form until
                     // MatchImportsToCells
  std::string digest;
  int64_t size_bytes = 0;     // of the packed tar (paths only)
  std::string source;         // the directory; empty for a digest in the file
  std::string manifest_task;  // the task its manifest names (paths only)
  bool uploaded = false;
};
// A path of `dataset.import` relative to the sweep file's directory.
std::string ResolveImportPath(const std::string& path,
                              const std::string& sweep_file);
// Checks that `dir` holds a dataset (manifest.json) of `env` and, when
// `task` is not empty, of `task`; returns the manifest's task. Errors start
// with `where` and name the path and what differs.
absl::StatusOr<std::string> CheckImportDir(const std::string& dir,
                                           const std::string& env,
                                           const std::string& task,
                                           const std::string& where);
// For every path in `*text`'s dataset.import: checks it, packs it
// (PackDir, the worker's tar), computes the digest and, unless `dry_run`,
// uploads it (kind "dataset"); then replaces each path in `*text` with its
// digest. Digests in the file are listed as they are.
absl::StatusOr<std::vector<ImportedDataset>> PrepareImports(
    Session& session, const std::string& file, bool dry_run, std::string* text);
// One row per imported (task, digest) of the local expansion of `text`;
// FAILED_PRECONDITION when a dataset of the scalar form is used for a task
// its manifest does not name. Left as it is when the text does not expand
// (the coordinator reports why).
absl::Status MatchImportsToCells(const std::string& text,
                                 const std::string& file,
                                 std::vector<ImportedDataset>* imports);
Table ImportsTable(const std::vector<ImportedDataset>& imports);

struct StatusOptions {
  std::string sweep;  // empty: every sweep
  bool watch = false;
};
absl::Status CmdStatus(Session& session, const StatusOptions& options);

// ------------------------------------------------------------------ jobs

struct JobsOptions {
  std::string sweep;
  std::string states;  // comma list, "lost" included
  std::string kinds;   // comma list of collect, train, eval, import
};
absl::Status CmdJobs(Session& session, const JobsOptions& options);

absl::Status CmdJob(Session& session, const std::string& job_id);

struct LogsOptions {
  std::string job;
  int attempt = 0;  // 0: all
  bool follow = false;
};
absl::Status CmdLogs(Session& session, const LogsOptions& options);

struct MetricsOptions {
  std::string job;
  std::string keys;  // comma list; empty: all
  std::string plot;  // .png or .svg file; empty: a table
};
absl::Status CmdMetrics(Session& session, const MetricsOptions& options);

struct ControlOptions {
  std::string verb;                  // "cancel", "pause" or "resume"
  std::vector<std::string> targets;  // one sweep id/name, or job ids
  bool stop = false;                 // cancel --stop
  bool force = false;                // cancel --force
  std::string reason;
};
absl::Status CmdControl(Session& session, const ControlOptions& options);

struct RetryOptions {
  std::vector<std::string> targets;
  bool failed = false;
  bool from_scratch = false;
};
absl::Status CmdRetry(Session& session, const RetryOptions& options);

absl::Status CmdWorkers(Session& session, bool include_gone);
absl::Status CmdCheckpoints(Session& session, const std::string& job_id);

// ------------------------------------------------------------------ results

struct ResultsCommandOptions {
  ResultsOptions results;  // filters and grouping (client/results/results.h)
  std::string pivot;       // "rows=...,cols=..."
};
absl::Status CmdResults(Session& session, ResultsCommandOptions options);

absl::Status CmdReport(Session& session, const std::string& sweep,
                       const std::string& out_dir);

struct CoverageOptions {
  std::string env;
  std::string train;  // comma list in order; empty: the paper's
  std::string test;   // comma list; empty: the paper's
};
absl::Status CmdCoverage(Session& session, const CoverageOptions& options);

struct PlanCoverageOptions {
  std::string env;
  std::string pool;  // empty: the env's training tasks
  std::string test;
  int budget = 0;  // 0: the whole pool
};
absl::Status CmdPlanCoverage(Session& session,
                             const PlanCoverageOptions& options);

// ------------------------------------------------------------------ cluster

struct UpOptions {
  std::string data_dir;  // empty: DefaultDataDir()
  int cpu_workers = 2;
  int gpu_workers = 1;
  std::string bin_dir;  // empty: next to mtctl
  std::vector<std::string> coordinator_args, worker_args;
};
absl::Status CmdUp(Session& session, const UpOptions& options);

struct DownOptions {
  std::string data_dir;  // empty: DefaultDataDir()
  double grace_s = 30;
};
absl::Status CmdDown(Session& session, const DownOptions& options);

absl::Status CmdArtifactGet(Session& session, const std::string& id,
                            const std::string& out_path);

// --data-dir, else $MTCTL_DATA_DIR, else the cluster `mtctl up` started
// last, else ~/.mtmarl/local.
std::string DefaultDataDir(const Globals& globals);

// ------------------------------------------------- pure pieces (tested)

// --state: names of v1::JobState, case-insensitive; "lost" (an attempt
// outcome) selects QUEUED and FAILED. INVALID_ARGUMENT lists the names.
absl::StatusOr<std::vector<v1::JobState>> ParseStates(const std::string& list);
// --kind: collect, train, eval.
absl::StatusOr<std::vector<v1::JobKind>> ParseKinds(const std::string& list);

// Jobs of one kind by progress.
struct KindProgress {
  int total = 0, done = 0, failed = 0, running = 0, queued = 0;
  double units = 0;  // sum of per-job fractions
};
std::map<std::string, KindProgress> ProgressByKind(
    const std::vector<v1::Job>& jobs);
// One line per kind ("  collect  [####...]   3/4   done ..."), then the ETA
// when `eta_s` >= 0.
std::vector<std::string> ProgressLines(
    const std::map<std::string, KindProgress>& progress, double eta_s);

// `submit`'s cell and job-kind tables (the summary line goes to err).
void PrintSubmitResponse(Session& session, const v1::SubmitResponse& resp,
                         bool dry_run);
// `jobs`' table; with `only_lost`, jobs that never lost an attempt are left
// out.
Table JobsTable(const std::vector<v1::Job>& jobs, bool only_lost);
// `workers`' table; `now_ms` dates last_seen.
Table WorkersTable(const v1::ListWorkersResponse& resp, int64_t now_ms);
Table CheckpointsTable(const v1::ListCheckpointsResponse& resp);
Table SweepsTable(const v1::ListSweepsResponse& resp);

// `artifacts get ID`: "sha256:<hex>" as is, 64 hex digits prefixed; for a
// checkpoint id ("ckpt-<job>-<step>") `*checkpoint_job` receives the job
// whose checkpoints to look it up in and the result is empty.
absl::StatusOr<std::string> ArtifactDigestOf(const std::string& id,
                                             std::string* checkpoint_job);

// QueryResults' rows (one per job, task and metric) joined into one EvalRow
// per (eval job, task); `seeds` receives the seeds seen per sweep.
std::vector<EvalRow> JoinEvalRows(
    const v1::QueryResultsResponse& resp, const ResultsOptions& options,
    std::map<std::string, std::set<int64_t>>* seeds);

}  // namespace mtmarl::ctl

#endif  // MTMARL_CLIENT_CTL_COMMANDS_COMMANDS_H_

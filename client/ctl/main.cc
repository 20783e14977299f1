// mtctl: the researcher's command line for mtmarl (docs/cli.md).
//
// This file only declares the flags (CLI11) and hands the parsed options to
// the commands of client/ctl/commands/commands.h.
// Exit codes (ExitCodeFor): 0 success; 1 an error (bad input, unknown id,
// failed jobs with --wait, no results); 2 the coordinator is unreachable or
// rejected the credentials (one readable line, never gRPC internals).
#include <unistd.h>

#include <functional>
#include <iostream>

#include "CLI/CLI.hpp"
#include "absl/strings/str_split.h"
#include "client/ctl/commands/commands.h"
#include "common/provenance.h"
#include "google/protobuf/stubs/common.h"
#include "grpcpp/grpcpp.h"

namespace mtmarl::ctl {
namespace {

constexpr char kFooter[] = R"(Examples:
  mtctl up --cpu-workers 2 --gpu-workers 1           start a local cluster
  mtctl submit examples/quickstart.yaml --dry-run    show the expansion, create nothing
  mtctl submit examples/quickstart.yaml --wait       submit and follow progress
  mtctl status                                       all sweeps
  mtctl jobs --sweep quickstart --state failed,lost  what went wrong
  mtctl logs t-1234abcd -f                           follow a job's log
  mtctl results --env lbf --pivot rows=train_tasks,cols=algorithm
  mtctl results --format json > results.json
  mtctl retry quickstart --failed                    re-run only the failed cells
  mtctl down                                         stop the local cluster

The coordinator is --coordinator, else $MTCTL_COORDINATOR, else the local
cluster in --data-dir / $MTCTL_DATA_DIR, else the one `mtctl up` started last.
Exit codes: 0 ok, 1 error, 2 coordinator unreachable or credentials rejected.
See docs/cli.md.)";

int Main(int argc, char** argv) {
  Globals g;
  CLI::App app{
      "mtctl: run multi-task offline MARL sweeps on an mtmarl coordinator"};
  mtmarl::AddLibraryVersion("gRPC", grpc::Version());
  mtmarl::AddLibraryVersion(
      "protobuf",
      google::protobuf::internal::VersionString(GOOGLE_PROTOBUF_VERSION));
  app.set_version_flag("--version",
                       [] { return mtmarl::VersionText("mtctl"); });
  app.require_subcommand(1);
  app.fallthrough();
  app.footer(kFooter);
  app.add_option("--coordinator", g.coordinator,
                 "coordinator address HOST:PORT")
      ->envname("MTCTL_COORDINATOR");
  app.add_option("--data-dir", g.data_dir,
                 "local cluster directory (mtctl up/down)")
      ->envname("MTCTL_DATA_DIR");
  app.add_option("--token-file", g.token_file,
                 "file holding the bearer token (or $MTCTL_TOKEN)")
      ->envname("MTCTL_TOKEN_FILE");
  app.add_option("--tls-ca", g.tls_ca,
                 "CA certificate (PEM) to verify the coordinator's TLS");
  app.add_option("--format", g.format, "output format: table, json or csv")
      ->check(CLI::IsMember({"table", "json", "csv"}, CLI::ignore_case));
  app.add_option("--timeout", g.timeout_s, "seconds per RPC (default 15)");
  app.add_option("--precision", g.precision,
                 "digits after the point in tables (default 3)");

  // The session is made after parsing (it copies the globals); a command's
  // callback records which one to run.
  std::function<absl::Status(Session&)> command;
  auto run = [&command](std::function<absl::Status(Session&)> f) {
    return [&command, f] { command = f; };
  };

  SubmitOptions submit_o;
  auto* submit = app.add_subcommand(
      "submit", "submit a sweep file (prints its id and expansion)");
  submit
      ->add_option("file", submit_o.file,
                   "sweep file (YAML; docs/sweep-file.md)")
      ->required();
  submit->add_flag("--dry-run", submit_o.dry_run,
                   "validate and expand only; create nothing");
  submit->add_flag("--wait", submit_o.wait,
                   "follow progress until every job has ended");
  submit->add_option("--request-id", submit_o.request_id,
                     "client id making a retried submit safe");
  submit->add_flag("--extend", submit_o.extend,
                   "add the new cells of a changed spec to its sweep");
  submit->add_option("--scale", submit_o.scale,
                     "apply the file's `scales:` override set NAME (e.g. cpu)");
  submit->callback(run([&](Session& s) { return CmdSubmit(s, submit_o); }));

  StatusOptions status_o;
  auto* status = app.add_subcommand(
      "status", "sweeps, or one sweep's jobs by state with ETA");
  status->add_option("sweep", status_o.sweep, "sweep id or name");
  status->add_flag("--watch,-w", status_o.watch,
                   "refresh every 2 s until the sweep ends");
  status->callback(run([&](Session& s) { return CmdStatus(s, status_o); }));

  JobsOptions jobs_o;
  auto* jobs = app.add_subcommand("jobs", "list jobs");
  jobs->add_option("--sweep", jobs_o.sweep, "sweep id or name");
  jobs->add_option("--state", jobs_o.states,
                   "comma list, e.g. failed,lost,running");
  jobs->add_option("--kind", jobs_o.kinds,
                   "comma list of collect, train, eval, import");
  jobs->callback(run([&](Session& s) { return CmdJobs(s, jobs_o); }));

  std::string job;
  auto* job_cmd =
      app.add_subcommand("job", "one job: state, attempts, outputs");
  job_cmd->add_option("id", job, "job id")->required();
  job_cmd->callback(run([&](Session& s) { return CmdJob(s, job); }));

  LogsOptions logs_o;
  auto* logs = app.add_subcommand("logs", "a job's log lines");
  logs->add_option("job", logs_o.job, "job id")->required();
  logs->add_option("--attempt", logs_o.attempt,
                   "only this attempt (default all)");
  logs->add_flag("-f,--follow", logs_o.follow,
                 "keep printing new lines until the job ends");
  logs->callback(run([&](Session& s) { return CmdLogs(s, logs_o); }));

  MetricsOptions metrics_o;
  auto* metrics =
      app.add_subcommand("metrics", "a job's metric series (table or plot)");
  metrics->add_option("job", metrics_o.job, "job id")->required();
  metrics->add_option("--key", metrics_o.keys,
                      "comma list of metric keys (default all)");
  metrics->add_option("--plot", metrics_o.plot,
                      "write a gnuplot figure (.png or .svg) instead");
  metrics->callback(run([&](Session& s) { return CmdMetrics(s, metrics_o); }));

  // cancel / pause / resume share their options (--stop etc. only on cancel).
  ControlOptions control_o;
  for (const char* verb : {"cancel", "pause", "resume"}) {
    auto* c = app.add_subcommand(verb, std::string(verb) + " a sweep or jobs");
    c->add_option("target", control_o.targets, "sweep id/name, or job ids")
        ->required();
    if (std::string(verb) == "cancel") {
      c->add_flag("--stop", control_o.stop,
                  "let running jobs finish; cancel only waiting ones");
      c->add_flag("--force", control_o.force, "revoke running leases now");
      c->add_option("--reason", control_o.reason, "text stored with the jobs");
    }
    const std::string v = verb;
    c->callback(run([&, v](Session& s) {
      control_o.verb = v;
      return CmdControl(s, control_o);
    }));
  }

  RetryOptions retry_o;
  auto* retry =
      app.add_subcommand("retry", "re-queue ended jobs (fresh budgets)");
  retry->add_option("target", retry_o.targets, "sweep id/name, or job ids")
      ->required();
  retry->add_flag("--failed", retry_o.failed,
                  "only FAILED / UPSTREAM_FAILED jobs (not cancelled)");
  retry->add_flag("--from-scratch", retry_o.from_scratch,
                  "train from step 0, not the latest checkpoint");
  retry->callback(run([&](Session& s) { return CmdRetry(s, retry_o); }));

  ResultsCommandOptions results_o;
  ResultsOptions& ro = results_o.results;
  std::string env, rsweep, algo, group_by;
  auto* results = app.add_subcommand(
      "results",
      "evaluation results: n, mean, std, stderr, 95% CI over seeds per group");
  results->add_option("--env", env,
                      "only this env (lbf, rware, connector, smax)");
  results->add_option("--sweep", rsweep, "only this sweep (id or name)");
  results->add_option("--algo", algo, "only this algorithm (oryx, cql, bc)");
  results->add_option("--split", ro.split, "test (default), train or all");
  results->add_option(
      "--group-by", group_by,
      "comma list of fields (default: every sweep axis except seed)");
  results->add_flag("--by-task", ro.by_task,
                    "one row per task instead of the mean over tasks");
  results->add_option("--pivot", results_o.pivot,
                      "rows=FIELD[,FIELD],cols=FIELD[,FIELD]");
  results->add_option("--where", ro.where,
                      "filter, e.g. \"train_tasks >= 3 and seed != 0\"");
  results->add_option("--metric", ro.metric, "normalized (default) or return");
  results->add_flag("--raw", ro.raw,
                    "per (eval job, task) rows, no aggregation");
  results->callback(run([&](Session& s) {
    if (!env.empty()) ro.env = env;
    if (!rsweep.empty()) ro.sweep = rsweep;
    if (!algo.empty()) ro.algo = algo;
    for (absl::string_view f :
         absl::StrSplit(group_by, ',', absl::SkipEmpty())) {
      ro.group_by.push_back(std::string(f));
    }
    return CmdResults(s, results_o);
  }));

  std::string report_sweep, report_out;
  auto* report_cmd = app.add_subcommand(
      "report",
      "the paper's figures (PNG+SVG), tables (Markdown, LaTeX) and index.html");
  report_cmd->add_option("sweep", report_sweep, "sweep id or name")->required();
  report_cmd->add_option("--out,-o", report_out, "output directory")
      ->required();
  report_cmd->callback(
      run([&](Session& s) { return CmdReport(s, report_sweep, report_out); }));

  // coverage, plan-coverage (local: no coordinator needed)
  CoverageOptions coverage_o;
  PlanCoverageOptions plan_o;
  auto* coverage_cmd = app.add_subcommand(
      "coverage",
      "proxy coverage of the test set as training tasks are added in order");
  coverage_cmd
      ->add_option("--env", coverage_o.env, "lbf, rware, connector or smax")
      ->required();
  coverage_cmd->add_option(
      "--train", coverage_o.train,
      "comma list of training tasks in order (default: the paper's)");
  coverage_cmd->add_option("--test", coverage_o.test,
                           "comma list of test tasks (default: the paper's)");
  coverage_cmd->callback(
      run([&](Session& s) { return CmdCoverage(s, coverage_o); }));
  auto* plan_cmd = app.add_subcommand(
      "plan-coverage",
      "the order of training tasks that maximises proxy coverage");
  plan_cmd->add_option("--env", plan_o.env, "lbf, rware, connector or smax")
      ->required();
  plan_cmd->add_option("--pool", plan_o.pool,
                       "candidate tasks (default: the env's training tasks)");
  plan_cmd->add_option("--test", plan_o.test,
                       "comma list of test tasks (default: the paper's)");
  plan_cmd->add_option("--budget", plan_o.budget,
                       "tasks to choose (default: the whole pool)");
  plan_cmd->callback(
      run([&](Session& s) { return CmdPlanCoverage(s, plan_o); }));

  bool all_workers = false;
  auto* workers =
      app.add_subcommand("workers", "workers, their queues and last heartbeat");
  workers->add_flag("--all", all_workers, "include workers that are gone");
  workers->callback(
      run([&](Session& s) { return CmdWorkers(s, all_workers); }));

  auto* ckpts = app.add_subcommand("checkpoints", "a train job's checkpoints");
  ckpts->add_option("job", job, "train job id")->required();
  ckpts->callback(run([&](Session& s) { return CmdCheckpoints(s, job); }));

  std::string artifact, out_path;
  auto* artifacts = app.add_subcommand("artifacts", "download artifacts");
  artifacts->require_subcommand(1);
  auto* get = artifacts->add_subcommand(
      "get", "download one artifact (verified by sha256)");
  get->add_option("id", artifact, "sha256:<hex> digest or checkpoint id")
      ->required();
  get->add_option("-o,--output", out_path, "where to write it")->required();
  get->callback(
      run([&](Session& s) { return CmdArtifactGet(s, artifact, out_path); }));

  UpOptions up_o;
  auto* up = app.add_subcommand(
      "up", "start a local cluster (coordinator + workers) in the background");
  up->add_option("--cpu-workers", up_o.cpu_workers,
                 "workers on the cpu queue (default 2)");
  up->add_option(
      "--gpu-workers", up_o.gpu_workers,
      "workers on the gpu queue (default 1; CPU training when no GPU)");
  up->add_option("--bin-dir", up_o.bin_dir,
                 "where mtcoord and mtworker are (default: next to mtctl)");
  up->add_option("--coordinator-arg", up_o.coordinator_args,
                 "extra argument for mtcoord (repeatable)");
  up->add_option("--worker-arg", up_o.worker_args,
                 "extra argument for every mtworker (repeatable)");
  up->callback(run([&](Session& s) { return CmdUp(s, up_o); }));
  DownOptions down_o;
  auto* down = app.add_subcommand(
      "down", "stop the local cluster (workers checkpoint first)");
  down->add_option("--grace", down_o.grace_s,
                   "seconds before SIGKILL (default 30)");
  down->callback(run([&](Session& s) { return CmdDown(s, down_o); }));

  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    return app.exit(e);
  }
  if (!command) return 0;
  Session session(g, std::cout, std::cerr, ::isatty(1), ::isatty(2));
  const absl::Status result = command(session);
  if (!result.ok()) {
    std::cerr << "mtctl: " << result.message() << "\n";
    return ExitCodeFor(result);
  }
  return 0;
}

}  // namespace
}  // namespace mtmarl::ctl

int main(int argc, char** argv) { return mtmarl::ctl::Main(argc, argv); }

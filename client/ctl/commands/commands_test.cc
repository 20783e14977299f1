// Unit tests of the mtctl commands that need no coordinator: option
// validation, exit codes, tables and progress lines built from responses,
// the local coverage commands. tests/e2e and tests/reliability run the
// commands against real coordinators.
#include "client/ctl/commands/commands.h"

#include <cstdlib>
#include <sstream>
#include <string>

#include "common/dir_archive.h"
#include "common/file_util.h"
#include "common/sha256.h"
#include "common/status_matchers.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "nlohmann/json.hpp"
#include "rpc/client.h"

namespace mtmarl::ctl {
namespace {

using ::mtmarl::testing::StatusIs;
using ::testing::ElementsAre;
using ::testing::HasSubstr;
using ::testing::IsEmpty;
using json = nlohmann::json;

// A session writing into strings, with no coordinator anywhere: HOME is an
// empty temp dir and no MTCTL_* variable is set.
class CommandsTest : public ::testing::Test {
 protected:
  void SetUp() override {
    ASSERT_OK_AND_ASSIGN(home_, MakeTempDir("ctl_commands_test"));
    ::setenv("HOME", home_.c_str(), 1);
    for (const char* v : {"MTCTL_COORDINATOR", "MTCTL_DATA_DIR", "MTCTL_TOKEN",
                          "MTCTL_TOKEN_FILE"}) {
      ::unsetenv(v);
    }
  }
  void TearDown() override { (void)RemoveAll(home_); }

  Session MakeSession(const std::string& format = "table") {
    Globals g;
    g.format = format;
    return Session(g, out_, err_);
  }

  std::string home_;
  std::ostringstream out_, err_;
};

v1::Job MakeJob(const std::string& id, v1::JobKind kind, v1::JobState state,
                int64_t step = 0, int64_t total = 0) {
  v1::Job j;
  j.set_id(id);
  j.set_kind(kind);
  j.set_state(state);
  j.mutable_progress()->set_step(step);
  j.mutable_progress()->set_total_steps(total);
  return j;
}

TEST(ExitCodeTest, ConnectionErrorsExitTwoOtherErrorsOne) {
  EXPECT_EQ(ExitCodeFor(absl::OkStatus()), 0);
  EXPECT_EQ(ExitCodeFor(absl::NotFoundError("no job")), 1);
  EXPECT_EQ(ExitCodeFor(absl::UnavailableError("busy")), 1);
  EXPECT_EQ(ExitCodeFor(rpc::MakeConnectionError(absl::UnavailableError("x"))),
            2);
}

TEST(OptionsTest, StatesAreNamesOrLost) {
  ASSERT_OK_AND_ASSIGN(auto states, ParseStates("failed,LOST,running"));
  EXPECT_THAT(states,
              ElementsAre(v1::FAILED, v1::QUEUED, v1::FAILED, v1::RUNNING));
  ASSERT_OK_AND_ASSIGN(auto none, ParseStates(""));
  EXPECT_THAT(none, IsEmpty());
  EXPECT_THAT(ParseStates("failed,bogus"),
              StatusIs(absl::StatusCode::kInvalidArgument,
                       HasSubstr("--state: unknown state 'bogus'")));
  EXPECT_THAT(ParseStates("job_state_unspecified"),
              StatusIs(absl::StatusCode::kInvalidArgument));
}

TEST(OptionsTest, KindsAreCollectTrainEval) {
  ASSERT_OK_AND_ASSIGN(auto kinds, ParseKinds("collect,EVAL"));
  EXPECT_THAT(kinds, ElementsAre(v1::COLLECT, v1::EVAL));
  EXPECT_THAT(ParseKinds("train,x"),
              StatusIs(absl::StatusCode::kInvalidArgument,
                       HasSubstr("--kind: unknown kind 'x'")));
}

TEST(OptionsTest, ArtifactIds) {
  std::string job;
  const std::string hex(64, 'a');
  EXPECT_THAT(ArtifactDigestOf("sha256:" + hex, &job),
              ::testing::Eq(absl::StatusOr<std::string>("sha256:" + hex)));
  EXPECT_TRUE(job.empty());
  ASSERT_OK_AND_ASSIGN(std::string d, ArtifactDigestOf(hex, &job));
  EXPECT_EQ(d, "sha256:" + hex);
  ASSERT_OK_AND_ASSIGN(d, ArtifactDigestOf("ckpt-t-1234abcd-300", &job));
  EXPECT_EQ(d, "");
  EXPECT_EQ(job, "t-1234abcd");
  EXPECT_THAT(ArtifactDigestOf("abc", &job),
              StatusIs(absl::StatusCode::kInvalidArgument,
                       HasSubstr("expected sha256:<64 hex>")));
}

TEST(FormattingTest, DurationsBarsAxesIds) {
  EXPECT_EQ(FormatDuration(42), "42s");
  EXPECT_EQ(FormatDuration(75), "1m15s");
  EXPECT_EQ(FormatDuration(3700), "1h01m");
  EXPECT_EQ(FormatDuration(-1), "?");
  EXPECT_EQ(Bar(0.5, 4), "[##..]");
  EXPECT_EQ(Bar(2, 3), "[###]");
  EXPECT_EQ(AxesText(R"({"algorithm":"bc","seed":0})"), "algorithm=bc seed=0");
  EXPECT_EQ(AxesText("not json"), "not json");
  EXPECT_TRUE(LooksLikeJobId("t-1234"));
  EXPECT_FALSE(LooksLikeJobId("quickstart"));
  EXPECT_FALSE(LooksLikeJobId("s-1"));
}

TEST(FormattingTest, ProgressCountsFractionsOfRunningJobs) {
  const std::vector<v1::Job> jobs = {
      MakeJob("c-1", v1::COLLECT, v1::SUCCEEDED),
      MakeJob("c-2", v1::COLLECT, v1::RUNNING, 50, 100),
      MakeJob("t-1", v1::TRAIN, v1::QUEUED),
      MakeJob("e-1", v1::EVAL, v1::UPSTREAM_FAILED)};
  const auto p = ProgressByKind(jobs);
  ASSERT_EQ(p.size(), 3u);
  EXPECT_EQ(p.at("collect").done, 1);
  EXPECT_EQ(p.at("collect").running, 1);
  EXPECT_DOUBLE_EQ(p.at("collect").units, 1.5);
  EXPECT_EQ(p.at("train").queued, 1);
  EXPECT_EQ(p.at("eval").failed, 1);
  EXPECT_THAT(
      ProgressLines(p, 75),
      ElementsAre("  collect  [#######################.......]   1/2   done  1 "
                  "running  0 waiting",
                  "  train    [..............................]   0/1   done  0 "
                  "running  1 waiting",
                  "  eval     [##############################]   0/1   done  0 "
                  "running  0 waiting  1 FAILED",
                  "  eta 1m15s"));
  EXPECT_EQ(ProgressLines(p, -1).size(), 3u);
}

TEST(FormattingTest, JobsTableKeepsOnlyLostJobsWhenAskedTo) {
  std::vector<v1::Job> jobs = {MakeJob("c-1", v1::COLLECT, v1::SUCCEEDED),
                               MakeJob("t-1", v1::TRAIN, v1::RUNNING, 3, 10)};
  jobs[1].set_lost_count(1);
  jobs[1].set_axes_json(R"({"seed":1})");
  const Table all = JobsTable(jobs, false);
  ASSERT_EQ(all.rows.size(), 2u);
  const int progress = all.ColumnIndex("progress");
  ASSERT_GE(progress, 0);
  EXPECT_EQ(all.rows[0][progress], "done");
  EXPECT_EQ(all.rows[1][progress], "3/10");
  EXPECT_EQ(all.rows[1][all.ColumnIndex("kind")], "train");
  EXPECT_EQ(all.rows[1][all.ColumnIndex("axes")], "seed=1");
  const Table lost = JobsTable(jobs, true);
  ASSERT_EQ(lost.rows.size(), 1u);
  EXPECT_EQ(lost.rows[0][0], "t-1");
}

TEST(FormattingTest, WorkersSweepsAndCheckpointsTables) {
  v1::ListWorkersResponse workers;
  auto* w = workers.add_workers();
  w->set_worker_id("w0");
  w->add_queues("cpu");
  w->add_queues("gpu");
  w->set_last_seen_ms(10000);
  w->set_devices_json(R"([{"kind":"cpu","name":"host CPU"}])");
  w->add_leased_jobs("t-1");
  const Table wt = WorkersTable(workers, 75000);
  ASSERT_EQ(wt.rows.size(), 1u);
  EXPECT_EQ(wt.rows[0][wt.ColumnIndex("queues")], "cpu,gpu");
  EXPECT_EQ(wt.rows[0][wt.ColumnIndex("last_seen")], "1m05s ago");
  EXPECT_EQ(wt.rows[0][wt.ColumnIndex("devices")], "cpu:host CPU");
  EXPECT_EQ(wt.rows[0][wt.ColumnIndex("leases")], 1);

  v1::ListSweepsResponse sweeps;
  auto* s = sweeps.add_sweeps();
  s->set_id("s-1");
  s->set_progress(0.25);
  (*s->mutable_jobs_by_kind())["TRAIN"] = 4;
  (*s->mutable_jobs_by_kind())["EVAL"] = 4;
  (*s->mutable_jobs_by_state())["RUNNING"] = 1;
  (*s->mutable_jobs_by_state())["LEASED"] = 2;
  (*s->mutable_jobs_by_state())["UPSTREAM_FAILED"] = 3;
  const Table st = SweepsTable(sweeps);
  ASSERT_EQ(st.rows.size(), 1u);
  EXPECT_EQ(st.rows[0][st.ColumnIndex("progress")], "25%");
  EXPECT_EQ(st.rows[0][st.ColumnIndex("jobs")], 8);
  EXPECT_EQ(st.rows[0][st.ColumnIndex("running")], 3);
  EXPECT_EQ(st.rows[0][st.ColumnIndex("failed")], 3);

  v1::ListCheckpointsResponse ckpts;
  auto* c = ckpts.add_checkpoints();
  c->set_id("ckpt-t-1-100");
  c->set_step(100);
  const Table ct = CheckpointsTable(ckpts);
  ASSERT_EQ(ct.rows.size(), 1u);
  EXPECT_TRUE(ct.rows[0][ct.ColumnIndex("score")].is_null());  // no score
  EXPECT_EQ(ct.rows[0][ct.ColumnIndex("step")], 100);
}

TEST_F(CommandsTest, SubmitResponseTablesAndSummary) {
  v1::SubmitResponse resp;
  resp.set_sweep_id("s-1");
  resp.set_name("quick");
  resp.set_num_cells(3);
  resp.set_num_collect_jobs(1);
  resp.set_num_train_jobs(2);
  resp.set_num_eval_jobs(2);
  resp.add_axes("algorithm");
  resp.add_axes("seed");
  for (int seed : {0, 1}) {
    auto* cell = resp.add_cells();
    cell->set_id("cell-" + std::to_string(seed));
    cell->set_axes_json(json{{"algorithm", "bc"}, {"seed", seed}}.dump());
  }
  for (auto [kind, queue] :
       {std::pair{v1::COLLECT, "cpu"}, std::pair{v1::TRAIN, "gpu"},
        std::pair{v1::TRAIN, "gpu"}}) {
    auto* j = resp.add_jobs();
    j->set_kind(kind);
    j->set_queue(queue);
  }
  Session session = MakeSession("csv");
  PrintSubmitResponse(session, resp, /*dry_run=*/true);
  EXPECT_EQ(out_.str(),
            "cell,algorithm,seed\ncell-0,bc,0\ncell-1,bc,1\n\n"
            "kind,queue,jobs\ncollect,cpu,1\ntrain,gpu,2\n");
  EXPECT_EQ(err_.str(),
            "dry run of sweep s-1 (quick): 3 cells; jobs: 1 collect, 2 train, "
            "2 eval (nothing created)\n(2 of 3 cells listed)\n");
}

// dataset.import in mtctl submit: the directory is checked against the
// sweep, packed like the worker packs, and its path replaced by the digest;
// a dry run uploads nothing (this session has no coordinator at all).
TEST_F(CommandsTest, ImportedDatasetPathsAreCheckedPackedAndReplaced) {
  const std::string ds = home_ + "/ds";
  ASSERT_OK(MakeDirs(ds + "/observations"));
  ASSERT_OK(WriteFileAtomic(ds + "/observations/0.0.0", "chunk"));
  ASSERT_OK(WriteFileAtomic(
      ds + "/manifest.json",
      R"({"format": "mtmarl-dataset", "family": "lbf", "task": "lbf/8x8-2p-2f"})"));
  const std::string head =
      "name: imp\nenv: lbf\nalgorithms: bc\ntrain_tasks: [8x8-2p-2f]\n";
  // Relative to the sweep file's directory.
  EXPECT_EQ(ResolveImportPath("ds", home_ + "/s.yaml"), home_ + "/ds");
  EXPECT_EQ(ResolveImportPath("/abs", home_ + "/s.yaml"), "/abs");
  EXPECT_EQ(ResolveImportPath("ds", "s.yaml"), "ds");

  Session session = MakeSession();
  std::string text = head + "dataset: {import: {8x8-2p-2f: ds}}\n";
  ASSERT_OK_AND_ASSIGN(auto imports, PrepareImports(session, home_ + "/s.yaml",
                                                    /*dry_run=*/true, &text));
  ASSERT_EQ(imports.size(), 1u);
  EXPECT_FALSE(imports[0].uploaded);
  EXPECT_EQ(imports[0].source, ds);
  EXPECT_EQ(imports[0].task, "lbf/8x8-2p-2f");
  ASSERT_OK(PackDir(ds, home_ + "/want.tar"));
  int64_t size = 0;
  ASSERT_OK_AND_ASSIGN(std::string want,
                       FileArtifactDigest(home_ + "/want.tar", &size));
  EXPECT_EQ(imports[0].digest, want);
  EXPECT_EQ(imports[0].size_bytes, size);
  EXPECT_EQ(text, head + "dataset: {import: {8x8-2p-2f: \"" + want + "\"}}\n");
  ASSERT_OK(MatchImportsToCells(text, "s.yaml", &imports));
  ASSERT_EQ(imports.size(), 1u);
  const Table t = ImportsTable(imports);
  EXPECT_EQ(t.rows[0][t.ColumnIndex("digest")], want);
  EXPECT_EQ(t.rows[0][t.ColumnIndex("source")], ds);

  // What differs is named, with the key's line and column.
  auto refused = [&](const std::string& dataset_line) {
    std::string t = head + dataset_line + "\n";
    return PrepareImports(session, home_ + "/s.yaml", true, &t).status();
  };
  EXPECT_THAT(
      refused("dataset: {import: {10x10-3p-3f: ds}}"),
      StatusIs(absl::StatusCode::kFailedPrecondition,
               HasSubstr("s.yaml:5:33: dataset.import.lbf/10x10-3p-3f: '" + ds +
                         "' holds a dataset of task lbf/8x8-2p-2f, "
                         "not of lbf/10x10-3p-3f")));
  EXPECT_THAT(refused("dataset: {import: {8x8-2p-2f: nowhere}}"),
              StatusIs(absl::StatusCode::kNotFound,
                       HasSubstr("nowhere' is not a dataset directory")));
  EXPECT_THAT(refused("dataset: {import: {8x8-2p-2f: ds/observations}}"),
              StatusIs(absl::StatusCode::kFailedPrecondition,
                       HasSubstr("has no manifest.json")));
  std::string rware = head + "dataset: {import: ds}\n";
  rware.replace(rware.find("env: lbf"), 8, "env: rware");
  EXPECT_THAT(PrepareImports(session, home_ + "/s.yaml", true, &rware),
              StatusIs(absl::StatusCode::kFailedPrecondition,
                       HasSubstr("holds a dataset of env 'lbf' (task "
                                 "lbf/8x8-2p-2f), but the sweep's env is "
                                 "'rware'")));
  // The scalar form names no task: the cells' task must be the manifest's.
  std::string scalar =
      "name: imp\nenv: lbf\nalgorithms: bc\n"
      "train_tasks: [10x10-3p-3f]\ndataset: {import: ds}\n";
  ASSERT_OK_AND_ASSIGN(
      imports, PrepareImports(session, home_ + "/s.yaml", true, &scalar));
  EXPECT_THAT(MatchImportsToCells(scalar, "s.yaml", &imports),
              StatusIs(absl::StatusCode::kFailedPrecondition,
                       HasSubstr("holds a dataset of task lbf/8x8-2p-2f, but "
                                 "a cell trains on lbf/10x10-3p-3f with it")));
  EXPECT_EQ(out_.str(), "");
  // The summary counts import jobs when there are any.
  v1::SubmitResponse resp;
  resp.set_sweep_id("s-1");
  resp.set_name("imp");
  resp.set_num_import_jobs(1);
  resp.set_num_train_jobs(1);
  Session csv = MakeSession("csv");
  PrintSubmitResponse(csv, resp, /*dry_run=*/true);
  EXPECT_THAT(err_.str(), HasSubstr("jobs: 1 import, 0 collect, 1 train"));
}

TEST_F(CommandsTest, JoinEvalRowsMergesMetricsOfOneJobAndTask) {
  v1::QueryResultsResponse resp;
  for (auto [metric, mean] :
       {std::pair{"normalized_return", 0.5}, std::pair{"return", 12.0}}) {
    auto* r = resp.add_rows();
    r->set_job_id("e-1");
    r->set_metric(metric);
    r->set_mean(mean);
    (*r->mutable_key())["task"] = R"("lbf/8x8-2p-2f")";
    (*r->mutable_key())["sweep"] = R"("quick")";
    (*r->mutable_key())["seed"] = "3";
    (*r->mutable_key())["algorithm"] = R"("bc")";
    (*r->mutable_key())["train_tasks"] = "5";
  }
  ResultsOptions o;
  std::map<std::string, std::set<int64_t>> seeds;
  const auto rows = JoinEvalRows(resp, o, &seeds);
  ASSERT_EQ(rows.size(), 1u);
  EXPECT_EQ(rows[0].env, "lbf");
  EXPECT_EQ(rows[0].task, "8x8-2p-2f");
  EXPECT_EQ(rows[0].algo, "bc");
  EXPECT_EQ(rows[0].seed, 3);
  EXPECT_DOUBLE_EQ(rows[0].normalized, 0.5);
  EXPECT_DOUBLE_EQ(rows[0].mean_return, 12.0);
  ASSERT_EQ(rows[0].params.count("train_tasks"), 1u);
  EXPECT_EQ(rows[0].params.at("train_tasks"), 5);
  EXPECT_EQ(rows[0].params.count("seed"), 0u);
  EXPECT_THAT(seeds["quick"], ElementsAre(3));
}

TEST_F(CommandsTest, NoCoordinatorAnywhereIsExitCodeTwo) {
  Session session = MakeSession();
  const absl::Status s = CmdWorkers(session, false);
  EXPECT_THAT(s, StatusIs(absl::StatusCode::kUnavailable,
                          HasSubstr("no coordinator given")));
  EXPECT_EQ(ExitCodeFor(s), 2);
  EXPECT_EQ(out_.str(), "");
}

TEST_F(CommandsTest, BadOptionsFailBeforeConnecting) {
  Session session = MakeSession();
  JobsOptions jobs;
  jobs.states = "nope";
  const absl::Status bad_state = CmdJobs(session, jobs);
  EXPECT_THAT(bad_state, StatusIs(absl::StatusCode::kInvalidArgument));
  EXPECT_EQ(ExitCodeFor(bad_state), 1);
  SubmitOptions submit;
  submit.file = home_ + "/missing.yaml";
  EXPECT_THAT(CmdSubmit(session, submit),
              StatusIs(absl::StatusCode::kNotFound,
                       HasSubstr("cannot read the sweep file")));
  ASSERT_OK(WriteFileAtomic(home_ + "/s.yaml", "name: s\nenv: lbf\n"));
  submit.file = home_ + "/s.yaml";
  submit.scale = "huge";
  const absl::Status bad_scale = CmdSubmit(session, submit);
  EXPECT_FALSE(bad_scale.ok());
  EXPECT_EQ(ExitCodeFor(bad_scale), 1) << bad_scale;
  EXPECT_THAT(CmdCoverage(session, {"chess", "", ""}),
              StatusIs(absl::StatusCode::kInvalidArgument,
                       HasSubstr("--env 'chess' is not one of")));
}

TEST_F(CommandsTest, CoverageRunsLocallyAndStartsAtOne) {
  Session session = MakeSession("json");
  ASSERT_OK(CmdCoverage(session, {"lbf", "", ""}));
  const json rows = json::parse(out_.str());
  ASSERT_TRUE(rows.is_array());
  ASSERT_GE(rows.size(), 2u);
  EXPECT_EQ(rows[0]["N"], 1);
  EXPECT_DOUBLE_EQ(rows[0]["PC / PC(1)"].get<double>(), 1.0);
  EXPECT_EQ(rows.back()["N"], rows.size());
}

TEST_F(CommandsTest, DefaultDataDirOrder) {
  Globals g;
  EXPECT_EQ(DefaultDataDir(g), home_ + "/.mtmarl/local");
  ::setenv("MTCTL_DATA_DIR", "/from/env", 1);
  EXPECT_EQ(DefaultDataDir(g), "/from/env");
  g.data_dir = "/from/flag";
  EXPECT_EQ(DefaultDataDir(g), "/from/flag");
}

}  // namespace
}  // namespace mtmarl::ctl

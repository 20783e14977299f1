// Unit tests of the Store's state machine against a real SQLite file, with an
// injected clock (no sleeps).
#include "server/store/store.h"

#include <sqlite3.h>

#include <atomic>
#include <memory>
#include <set>
#include <thread>
#include <vector>

#include "absl/strings/str_cat.h"
#include "common/file_util.h"
#include "common/sha256.h"
#include "common/status_matchers.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"

namespace mtmarl::store {
namespace {

using ::mtmarl::testing::StatusIs;
using json = nlohmann::json;
using ::testing::HasSubstr;

const sweep::TaskCatalog& Catalog() {
  static const sweep::StaticTaskCatalog catalog({
      {"lbf/8x8-2p-2f", "train"},
      {"lbf/10x10-3p-3f", "train"},
      {"lbf/12x12-4p-5f", "test"},
  });
  return catalog;
}

constexpr const char* kSweep = R"(name: small
env: lbf
algorithms: [oryx]
seeds: [0]
train_tasks: [8x8-2p-2f, 10x10-3p-3f]
dataset: {rollouts: 4}
retries: {errors: 1, lost: 1}
)";

class StoreTest : public ::testing::Test {
 protected:
  void SetUp() override {
    ASSERT_OK_AND_ASSIGN(dir_, MakeTempDir("store_test"));
    Reopen();
  }
  void TearDown() override {
    store_.reset();
    RemoveAll(dir_).IgnoreError();
  }
  void Reopen() {
    store_.reset();
    StoreConfig config;
    config.db_path = dir_ + "/index.db";
    config.lease_ttl_ms = 1000;
    config.heartbeat_interval_ms = 100;
    config.backoff_base_ms = 500;
    config.backoff_max_ms = 2000;
    config.read_connections = 2;
    config.clock = [this] { return now_.load(); };
    ASSERT_OK_AND_ASSIGN(store_, Store::Open(config));
  }
  sweep::ExpandedSweep Expand(const std::string& text) {
    auto s = sweep::ParseAndExpandSweep(text, "s.yaml", Catalog());
    EXPECT_TRUE(s.ok()) << s.status();
    return *s;
  }
  v1::SubmitResponse SubmitSmall() {
    auto r = store_->Submit(Expand(kSweep), kSweep, "", false, 100);
    EXPECT_TRUE(r.ok()) << r.status();
    return *r;
  }
  v1::WorkerInfo Worker(const std::string& id, const std::string& queue) {
    v1::WorkerInfo w;
    w.set_worker_id(id);
    w.add_queues(queue);
    return w;
  }
  std::string StateOf(const std::string& job) {
    auto d = store_->GetJob(job);
    EXPECT_TRUE(d.ok()) << d.status();
    return JobStateName(d->job().state());
  }
  v1::Assignment MustClaim(const std::string& queue) {
    auto a = store_->Claim(Worker("w-" + queue, queue));
    EXPECT_TRUE(a.ok()) << a.status();
    EXPECT_TRUE(a->has_value()) << "nothing to claim in " << queue;
    return a->has_value() ? **a : v1::Assignment();
  }
  std::string Upload(const std::string& content, const std::string& kind) {
    std::string digest = ArtifactDigest(content);
    EXPECT_OK(store_->RecordArtifact(digest, content.size(), kind, ""));
    return digest;
  }
  absl::StatusOr<v1::ReportResultResponse> Succeed(
      const v1::Assignment& a, const std::string& output = "") {
    v1::ReportResultRequest r;
    *r.mutable_lease() = a.lease();
    r.set_outcome(v1::ReportResultRequest::SUCCEEDED);
    if (!output.empty()) {
      auto* o = r.add_outputs();
      o->set_name(a.kind() == v1::TRAIN ? "checkpoint" : "dataset");
      o->set_digest(Upload(output, "dataset"));
    }
    return store_->ReportResult(r);
  }
  absl::StatusOr<v1::ReportResultResponse> Fail(const v1::Assignment& a,
                                                bool retryable) {
    v1::ReportResultRequest r;
    *r.mutable_lease() = a.lease();
    r.set_outcome(v1::ReportResultRequest::FAILED);
    r.set_retryable(retryable);
    r.set_message("boom");
    r.set_exit_code(3);
    return store_->ReportResult(r);
  }
  // Runs both collect jobs to success.
  void FinishCollects() {
    for (int i = 0; i < 2; ++i) {
      v1::Assignment a = MustClaim("cpu");
      ASSERT_EQ(a.kind(), v1::COLLECT);
      ASSERT_OK(Succeed(a, "data-" + a.lease().job_id()));
    }
  }
  std::string TrainId() {
    v1::ListJobsRequest r;
    r.add_kinds(v1::TRAIN);
    auto l = store_->ListJobs(r);
    EXPECT_TRUE(l.ok());
    return l->jobs(0).id();
  }

  std::string dir_;
  std::atomic<int64_t> now_{1'000'000};
  std::unique_ptr<Store> store_;
};

TEST_F(StoreTest, SubmitCreatesJobsWithDependencyStatesAndIsIdempotent) {
  v1::SubmitResponse r = SubmitSmall();
  EXPECT_EQ(r.num_cells(), 1);
  EXPECT_EQ(r.new_cells(), 1);
  EXPECT_EQ(r.new_jobs(), 4);
  EXPECT_EQ(r.num_collect_jobs(), 2);
  v1::ListJobsRequest all;
  ASSERT_OK_AND_ASSIGN(auto jobs, store_->ListJobs(all));
  ASSERT_EQ(jobs.total(), 4);
  std::map<std::string, std::string> state_by_kind;
  for (const auto& j : jobs.jobs())
    state_by_kind[v1::JobKind_Name(j.kind())] = JobStateName(j.state());
  EXPECT_EQ(state_by_kind["COLLECT"], "QUEUED");
  EXPECT_EQ(state_by_kind["TRAIN"], "BLOCKED");
  EXPECT_EQ(state_by_kind["EVAL"], "BLOCKED");
  // Same spec again: nothing new.
  v1::SubmitResponse again = SubmitSmall();
  EXPECT_EQ(again.new_jobs(), 0);
  EXPECT_EQ(again.new_cells(), 0);
  ASSERT_OK_AND_ASSIGN(jobs, store_->ListJobs(all));
  EXPECT_EQ(jobs.total(), 4);
  // A changed spec under the same name needs --extend.
  std::string more = kSweep;
  more.replace(more.find("seeds: [0]"), 10, "seeds: [0, 1]");
  EXPECT_THAT(
      store_->Submit(Expand(more), more, "", false, 10),
      StatusIs(absl::StatusCode::kAlreadyExists, HasSubstr("--extend")));
  ASSERT_OK_AND_ASSIGN(auto ext,
                       store_->Submit(Expand(more), more, "", true, 10));
  EXPECT_EQ(ext.new_cells(), 1);
  EXPECT_EQ(ext.new_jobs(), 2);  // collect jobs are shared across seeds
  ASSERT_OK_AND_ASSIGN(jobs, store_->ListJobs(all));
  EXPECT_EQ(jobs.total(), 6);
}

TEST_F(StoreTest, RequestIdReplaysTheFirstAnswer) {
  auto sw = Expand(kSweep);
  ASSERT_OK_AND_ASSIGN(auto first,
                       store_->Submit(sw, kSweep, "req-1", false, 10));
  EXPECT_FALSE(first.replayed());
  ASSERT_OK_AND_ASSIGN(auto second,
                       store_->Submit(sw, kSweep, "req-1", false, 10));
  EXPECT_TRUE(second.replayed());
  EXPECT_EQ(second.new_jobs(), first.new_jobs());  // the first call's answer
  ASSERT_OK_AND_ASSIGN(auto found, store_->FindSubmitRequest("req-1"));
  EXPECT_TRUE(found.has_value());
}

TEST_F(StoreTest, HappyPathThroughEveryStage) {
  SubmitSmall();
  // Nothing for a gpu worker yet: train is BLOCKED.
  ASSERT_OK_AND_ASSIGN(auto none, store_->Claim(Worker("g", "gpu")));
  EXPECT_FALSE(none.has_value());
  v1::Assignment c = MustClaim("cpu");
  EXPECT_EQ(c.lease().attempt(), 1);
  EXPECT_EQ(StateOf(c.lease().job_id()), "LEASED");
  ASSERT_OK_AND_ASSIGN(v1::JobState hb,
                       store_->Heartbeat(c.lease(), v1::JobProgress()));
  EXPECT_EQ(hb, v1::RUNNING);
  // Output must be uploaded before success.
  v1::ReportResultRequest bad;
  *bad.mutable_lease() = c.lease();
  bad.set_outcome(v1::ReportResultRequest::SUCCEEDED);
  bad.add_outputs()->set_digest(ArtifactDigest("never uploaded"));
  EXPECT_THAT(store_->ReportResult(bad),
              StatusIs(absl::StatusCode::kFailedPrecondition));
  ASSERT_OK(Succeed(c, "data-1"));
  EXPECT_EQ(StateOf(c.lease().job_id()), "SUCCEEDED");
  EXPECT_EQ(StateOf(TrainId()), "BLOCKED");  // one collect still missing
  v1::Assignment c2 = MustClaim("cpu");
  ASSERT_OK(Succeed(c2, "data-2"));
  EXPECT_EQ(StateOf(TrainId()), "QUEUED");

  v1::Assignment t = MustClaim("gpu");
  EXPECT_EQ(t.kind(), v1::TRAIN);
  ASSERT_EQ(t.inputs_size(), 2);
  std::set<std::string> names;
  for (const auto& in : t.inputs()) names.insert(in.name());
  EXPECT_TRUE(names.count("dataset/lbf/8x8-2p-2f"));
  EXPECT_TRUE(names.count("dataset/lbf/10x10-3p-3f"));
  EXPECT_FALSE(t.has_resume_checkpoint());
  // Checkpoints: unknown artifact rejected, then two commits; best by score.
  v1::CommitCheckpointRequest ck;
  *ck.mutable_lease() = t.lease();
  ck.set_step(100);
  ck.mutable_artifact()->set_digest(ArtifactDigest("ck100"));
  EXPECT_THAT(store_->CommitCheckpoint(ck),
              StatusIs(absl::StatusCode::kFailedPrecondition));
  Upload("ck100", "checkpoint");
  ck.set_score(0.9);
  ck.set_has_score(true);
  ASSERT_OK_AND_ASSIGN(auto c100, store_->CommitCheckpoint(ck));
  EXPECT_TRUE(c100.is_best());
  ck.set_step(200);
  ck.mutable_artifact()->set_digest(Upload("ck200", "checkpoint"));
  ck.set_score(0.5);
  ASSERT_OK_AND_ASSIGN(auto c200, store_->CommitCheckpoint(ck));
  EXPECT_FALSE(c200.is_best());
  v1::ReportMetricsRequest m;
  *m.mutable_lease() = t.lease();
  for (int i = 0; i < 3; ++i) {
    auto* p = m.add_metrics();
    p->set_key("train/loss");
    p->set_step(i);
    p->set_value(1.0 / (i + 1));
  }
  ASSERT_OK_AND_ASSIGN(int accepted, store_->ReportMetrics(m));
  EXPECT_EQ(accepted, 3);
  ASSERT_OK(
      store_->ReportMetrics(m));  // re-sent batch overwrites, no duplicates
  v1::GetJobMetricsRequest gm;
  gm.set_job_id(t.lease().job_id());
  ASSERT_OK_AND_ASSIGN(auto metrics, store_->GetJobMetrics(gm));
  EXPECT_EQ(metrics.points_size(), 3);
  ASSERT_OK(Succeed(t));

  v1::Assignment e = MustClaim("cpu");
  EXPECT_EQ(e.kind(), v1::EVAL);
  ASSERT_EQ(e.inputs_size(), 1);
  EXPECT_EQ(e.inputs(0).digest(),
            ArtifactDigest("ck100"));  // best, not latest
  v1::ReportResultRequest er;
  *er.mutable_lease() = e.lease();
  er.set_outcome(v1::ReportResultRequest::SUCCEEDED);
  for (const char* task : {"lbf/8x8-2p-2f", "lbf/12x12-4p-5f"}) {
    auto* r = er.add_results();
    r->set_task(task);
    r->set_split(std::string(task) == "lbf/8x8-2p-2f" ? "train" : "test");
    r->set_metric("return");
    r->set_value(0.5);
    r->set_episodes(320);
  }
  er.set_provenance_json(R"({"commit":"0123456789abcdef","host":"h1"})");
  ASSERT_OK_AND_ASSIGN(auto done, store_->ReportResult(er));
  EXPECT_EQ(done.state(), v1::SUCCEEDED);
  EXPECT_FALSE(done.duplicate());
  // Idempotent: the same report again is OK and flagged duplicate.
  ASSERT_OK_AND_ASSIGN(auto dup, store_->ReportResult(er));
  EXPECT_TRUE(dup.duplicate());
  EXPECT_EQ(dup.state(), v1::SUCCEEDED);

  v1::QueryResultsRequest q;
  q.set_sweep("small");
  q.set_by_task(true);
  ASSERT_OK_AND_ASSIGN(auto res, store_->QueryResults(q));
  ASSERT_EQ(res.rows_size(), 2);
  EXPECT_EQ(res.rows(0).n(), 1);
  EXPECT_DOUBLE_EQ(res.rows(0).mean(), 0.5);
  ASSERT_OK_AND_ASSIGN(auto sweep, store_->GetSweep("small"));
  EXPECT_EQ(sweep.status(), "succeeded");
  EXPECT_EQ(sweep.jobs_by_state().at("SUCCEEDED"), 4);
  // Raw rows name their sweep, train job and the checkpoint evaluated, with
  // or without a sweep filter (mtctl --where/--group-by sweep read them).
  for (const bool filtered : {true, false}) {
    v1::QueryResultsRequest raw;
    if (filtered) raw.set_sweep("small");
    raw.set_raw(true);
    ASSERT_OK_AND_ASSIGN(auto rows, store_->QueryResults(raw));
    ASSERT_EQ(rows.rows_size(), 2);
    for (const auto& r : rows.rows()) {
      EXPECT_EQ(r.key().at("sweep"), "\"small\"");
      EXPECT_EQ(r.key().at("train_job"), "\"" + t.lease().job_id() + "\"");
      EXPECT_EQ(r.key().at("checkpoint"),
                "\"ckpt-" + t.lease().job_id() + "-100\"");
      // The eval attempt's provenance, as the JSON object it sent.
      EXPECT_EQ(json::parse(r.key().at("provenance")),
                json({{"commit", "0123456789abcdef"}, {"host", "h1"}}));
    }
  }
  // ...and with the attempt in `mtctl job`.
  ASSERT_OK_AND_ASSIGN(v1::JobDetail eval_detail,
                       store_->GetJob(e.lease().job_id()));
  ASSERT_EQ(eval_detail.attempts_size(), 1);
  EXPECT_EQ(json::parse(eval_detail.attempts(0).provenance_json())["host"],
            "h1");
}

TEST_F(StoreTest, ExpiredLeaseIsLostRequeuedWithBackoffAndStaleTokenRejected) {
  SubmitSmall();
  v1::Assignment a = MustClaim("cpu");
  ASSERT_OK(store_->Heartbeat(a.lease(), v1::JobProgress()));
  now_ += 999;
  ASSERT_OK_AND_ASSIGN(int n, store_->ReapExpired());
  EXPECT_EQ(n, 0);  // heartbeat extended the lease
  now_ += 2;
  ASSERT_OK_AND_ASSIGN(n, store_->ReapExpired());
  EXPECT_EQ(n, 1);
  ASSERT_OK_AND_ASSIGN(auto d, store_->GetJob(a.lease().job_id()));
  EXPECT_EQ(d.job().state(), v1::QUEUED);
  EXPECT_EQ(d.job().lost_count(), 1);
  EXPECT_EQ(d.job().not_before_ms(), now_.load() + 500);
  ASSERT_EQ(d.attempts_size(), 1);
  EXPECT_EQ(d.attempts(0).outcome(), v1::LOST);
  // The old worker's late writes are fenced off.
  EXPECT_THAT(store_->Heartbeat(a.lease(), v1::JobProgress()),
              StatusIs(absl::StatusCode::kFailedPrecondition,
                       HasSubstr("stale lease")));
  EXPECT_THAT(Succeed(a), StatusIs(absl::StatusCode::kFailedPrecondition));
  // The other collect job is leasable; the lost one only after its backoff.
  v1::Assignment other = MustClaim("cpu");
  EXPECT_NE(other.lease().job_id(), a.lease().job_id());
  ASSERT_OK_AND_ASSIGN(auto none, store_->Claim(Worker("w", "cpu")));
  EXPECT_FALSE(none.has_value());
  now_ += 500;
  v1::Assignment again = MustClaim("cpu");
  EXPECT_EQ(again.lease().job_id(), a.lease().job_id());
  EXPECT_EQ(again.lease().attempt(), 2);
  EXPECT_NE(again.lease().token(), a.lease().token());
  // Second loss exhausts the LOST budget (lost: 1) -> FAILED, dependents
  // UPSTREAM_FAILED.
  now_ += 1001;
  ASSERT_OK_AND_ASSIGN(n, store_->ReapExpired());
  EXPECT_EQ(n, 2);  // `again` and `other`
  EXPECT_EQ(StateOf(a.lease().job_id()), "FAILED");
  EXPECT_EQ(StateOf(TrainId()), "UPSTREAM_FAILED");
  ASSERT_OK_AND_ASSIGN(auto sweep, store_->GetSweep("small"));
  EXPECT_EQ(sweep.jobs_by_state().at("UPSTREAM_FAILED"), 2);
  // retry --failed brings the failed job back and re-blocks its dependents.
  v1::RetryRequest retry;
  retry.set_sweep("small");
  retry.set_failed_only(true);
  ASSERT_OK_AND_ASSIGN(auto rr, store_->Retry(retry));
  EXPECT_EQ(rr.affected(), 3);  // the failed collect, train, eval
  EXPECT_EQ(StateOf(a.lease().job_id()), "QUEUED");
  EXPECT_EQ(StateOf(TrainId()), "BLOCKED");
}

TEST_F(StoreTest, ErrorBudgetPreemptionIsFreeNonRetryableFailsAtOnce) {
  SubmitSmall();
  v1::Assignment a = MustClaim("cpu");
  const std::string job = a.lease().job_id();
  // Preemption: re-queued at once, no budget used.
  v1::ReportResultRequest p;
  *p.mutable_lease() = a.lease();
  p.set_outcome(v1::ReportResultRequest::PREEMPTED);
  ASSERT_OK_AND_ASSIGN(auto pr, store_->ReportResult(p));
  EXPECT_EQ(pr.state(), v1::QUEUED);
  ASSERT_OK_AND_ASSIGN(auto d, store_->GetJob(job));
  EXPECT_EQ(d.job().preempt_count(), 1);
  EXPECT_EQ(d.job().error_count(), 0);
  EXPECT_EQ(d.job().not_before_ms(), now_.load());
  // Error 1 of budget 1: re-queued after backoff.
  a = MustClaim("cpu");
  ASSERT_EQ(a.lease().job_id(), job);
  ASSERT_OK_AND_ASSIGN(auto f1, Fail(a, true));
  EXPECT_EQ(f1.state(), v1::QUEUED);
  now_ += 500;
  a = MustClaim("cpu");
  if (a.lease().job_id() != job) {  // the other collect job came first
    ASSERT_OK(Succeed(a, "x"));
    a = MustClaim("cpu");
  }
  ASSERT_EQ(a.lease().job_id(), job);
  EXPECT_EQ(a.lease().attempt(), 3);
  ASSERT_OK_AND_ASSIGN(auto f2, Fail(a, true));
  EXPECT_EQ(f2.state(), v1::FAILED);
  ASSERT_OK_AND_ASSIGN(d, store_->GetJob(job));
  EXPECT_THAT(d.job().message(), HasSubstr("error budget"));
  EXPECT_EQ(d.attempts(2).outcome(), v1::EXITED_ERROR);
  EXPECT_EQ(StateOf(TrainId()), "UPSTREAM_FAILED");
}

TEST_F(StoreTest, CollectSuccessWithoutItsDatasetIsRejected) {
  SubmitSmall();
  v1::Assignment a = MustClaim("cpu");
  EXPECT_THAT(Succeed(a), StatusIs(absl::StatusCode::kInvalidArgument,
                                   HasSubstr("dataset")));
  EXPECT_EQ(StateOf(a.lease().job_id()), "LEASED");  // nothing was applied
  ASSERT_OK(Succeed(a, "data"));
}

TEST_F(StoreTest, NonRetryableErrorFailsImmediately) {
  SubmitSmall();
  v1::Assignment a = MustClaim("cpu");
  ASSERT_OK_AND_ASSIGN(auto f, Fail(a, false));
  EXPECT_EQ(f.state(), v1::FAILED);
}

TEST_F(StoreTest, CancellationReachesARunningJobAndQueuedJobsEndAtOnce) {
  SubmitSmall();
  v1::Assignment a = MustClaim("cpu");
  ASSERT_OK(store_->Heartbeat(a.lease(), v1::JobProgress()));
  v1::ControlRequest cancel;
  cancel.set_sweep("small");
  ASSERT_OK_AND_ASSIGN(auto cr, store_->Cancel(cancel));
  EXPECT_EQ(cr.affected(), 4);
  EXPECT_EQ(StateOf(a.lease().job_id()), "CANCELLING");
  EXPECT_EQ(StateOf(TrainId()), "CANCELLED");
  // The next heartbeat delivers the cancellation; the ack ends it.
  ASSERT_OK_AND_ASSIGN(v1::JobState st,
                       store_->Heartbeat(a.lease(), v1::JobProgress()));
  EXPECT_EQ(st, v1::CANCELLING);
  v1::ReportResultRequest ack;
  *ack.mutable_lease() = a.lease();
  ack.set_outcome(v1::ReportResultRequest::CANCELLED);
  ASSERT_OK_AND_ASSIGN(auto ar, store_->ReportResult(ack));
  EXPECT_EQ(ar.state(), v1::CANCELLED);
}

TEST_F(StoreTest, CancellingWithoutAckEndsCancelledOnLeaseExpiry) {
  SubmitSmall();
  v1::Assignment a = MustClaim("cpu");
  v1::ControlRequest cancel;
  cancel.add_job_ids(a.lease().job_id());
  ASSERT_OK(store_->Cancel(cancel));
  now_ += 1001;
  ASSERT_OK(store_->ReapExpired());
  EXPECT_EQ(StateOf(a.lease().job_id()), "CANCELLED");
}

TEST_F(StoreTest, ForceCancelRevokesTheLeaseAndStopKeepsItRunning) {
  SubmitSmall();
  v1::Assignment a = MustClaim("cpu");
  v1::ControlRequest stop;
  stop.add_job_ids(a.lease().job_id());
  stop.set_mode(v1::CANCEL_MODE_STOP);
  ASSERT_OK_AND_ASSIGN(auto sr, store_->Cancel(stop));
  EXPECT_EQ(sr.affected(), 0);
  EXPECT_EQ(StateOf(a.lease().job_id()), "LEASED");
  v1::ControlRequest force = stop;
  force.set_mode(v1::CANCEL_MODE_FORCE);
  ASSERT_OK(store_->Cancel(force));
  EXPECT_EQ(StateOf(a.lease().job_id()), "CANCELLED");
  EXPECT_THAT(store_->Heartbeat(a.lease(), v1::JobProgress()),
              StatusIs(absl::StatusCode::kFailedPrecondition));
  ASSERT_OK_AND_ASSIGN(auto d, store_->GetJob(a.lease().job_id()));
  EXPECT_EQ(d.attempts(0).outcome(), v1::REVOKED);
  v1::ControlRequest unknown;
  unknown.add_job_ids("t-nope");
  EXPECT_THAT(store_->Cancel(unknown),
              StatusIs(absl::StatusCode::kNotFound, HasSubstr("t-nope")));
}

TEST_F(StoreTest, PausedJobsAreNotLeasedUntilResumed) {
  SubmitSmall();
  v1::ControlRequest c;
  c.set_sweep("small");
  ASSERT_OK_AND_ASSIGN(auto pr, store_->SetPaused(c, true));
  EXPECT_EQ(pr.affected(), 4);
  ASSERT_OK_AND_ASSIGN(auto none, store_->Claim(Worker("w", "cpu")));
  EXPECT_FALSE(none.has_value());
  ASSERT_OK_AND_ASSIGN(auto sw, store_->GetSweep("small"));
  EXPECT_TRUE(sw.paused());
  EXPECT_EQ(sw.status(), "paused");
  ASSERT_OK(store_->SetPaused(c, false));
  MustClaim("cpu");
}

TEST_F(StoreTest, RestartGivesLeasesInFlightOneTtlOfGrace) {
  SubmitSmall();
  v1::Assignment a = MustClaim("cpu");
  ASSERT_OK(store_->Heartbeat(a.lease(), v1::JobProgress()));
  // The coordinator is down for longer than the TTL.
  store_.reset();
  now_ += 5000;
  Reopen();
  ASSERT_OK_AND_ASSIGN(int n, store_->ReapExpired());
  EXPECT_EQ(n, 0);
  EXPECT_EQ(StateOf(a.lease().job_id()), "RUNNING");
  // The worker re-attaches with its lease.
  ASSERT_OK(store_->Heartbeat(a.lease(), v1::JobProgress()));
  now_ += 1001;  // ...or, if it had died, it is LOST one TTL later.
  ASSERT_OK_AND_ASSIGN(n, store_->ReapExpired());
  EXPECT_EQ(n, 1);
}

TEST_F(StoreTest, RetryResumesFromLatestCommittedCheckpointUnlessFromScratch) {
  SubmitSmall();
  FinishCollects();
  v1::Assignment t = MustClaim("gpu");
  v1::CommitCheckpointRequest ck;
  *ck.mutable_lease() = t.lease();
  ck.set_step(300);
  ck.mutable_artifact()->set_digest(Upload("ck300", "checkpoint"));
  ASSERT_OK(store_->CommitCheckpoint(ck));
  now_ += 1001;
  ASSERT_OK(store_->ReapExpired());
  now_ += 500;
  v1::Assignment t2 = MustClaim("gpu");
  EXPECT_EQ(t2.lease().attempt(), 2);
  EXPECT_EQ(t2.resume_checkpoint().digest(), ArtifactDigest("ck300"));
  EXPECT_EQ(t2.resume_step(), 300);
  ASSERT_OK(Fail(t2, false));
  v1::RetryRequest retry;
  retry.add_job_ids(t2.lease().job_id());
  retry.set_from_scratch(true);
  ASSERT_OK(store_->Retry(retry));
  v1::Assignment t3 = MustClaim("gpu");
  EXPECT_FALSE(t3.has_resume_checkpoint());
}

// A worker with a fresh cache gets the best checkpoint so far with the
// latest (without it the resumed run cannot end with the best model).
TEST_F(StoreTest, ResumeAssignmentCarriesTheNewestBestAtOrBeforeTheLatest) {
  SubmitSmall();
  FinishCollects();
  v1::Assignment t = MustClaim("gpu");
  auto commit = [&](int64_t step, const std::string& content, double score,
                    bool scored) {
    v1::CommitCheckpointRequest ck;
    *ck.mutable_lease() = t.lease();
    ck.set_step(step);
    ck.mutable_artifact()->set_digest(Upload(content, "checkpoint"));
    if (scored) {
      ck.set_score(score);
      ck.set_has_score(true);
    }
    ASSERT_OK(store_->CommitCheckpoint(ck));
  };
  commit(100, "best100", 0.5, true);
  commit(200, "best200", 0.4, true);  // a lower score: still the newest best
  commit(300, "latest300", 0, false);
  now_ += 1001;
  ASSERT_OK(store_->ReapExpired());
  now_ += 500;
  v1::Assignment t2 = MustClaim("gpu");
  EXPECT_EQ(t2.resume_step(), 300);
  EXPECT_EQ(t2.resume_best_checkpoint().digest(), ArtifactDigest("best200"));
  EXPECT_EQ(t2.resume_best_step(), 200);
}

TEST_F(StoreTest, GarbageCollectionKeepsBestAndLatest) {
  SubmitSmall();
  FinishCollects();
  v1::Assignment t = MustClaim("gpu");
  const double scores[] = {0.2, 0.9, 0.4, 0.3};
  for (int i = 0; i < 4; ++i) {
    v1::CommitCheckpointRequest ck;
    *ck.mutable_lease() = t.lease();
    ck.set_step(100 * (i + 1));
    ck.mutable_artifact()->set_digest(
        Upload("ck" + std::to_string(i), "checkpoint"));
    ck.set_score(scores[i]);
    ck.set_has_score(true);
    ASSERT_OK(store_->CommitCheckpoint(ck));
  }
  Upload("orphan", "other");
  now_ += 10;
  int deleted = 0;
  // A dry run reports the same set and changes nothing.
  ASSERT_OK_AND_ASSIGN(auto preview,
                       store_->MarkGarbage(0, &deleted, /*dry_run=*/true));
  EXPECT_EQ(deleted, 2);
  ASSERT_OK_AND_ASSIGN(auto before,
                       store_->ListCheckpoints(t.lease().job_id()));
  EXPECT_EQ(before.checkpoints_size(), 4);
  deleted = 0;
  // Phase 1 while the attempt is active: nothing it reads is collectable.
  ASSERT_OK_AND_ASSIGN(auto garbage, store_->MarkGarbage(0, &deleted));
  EXPECT_EQ(std::set<std::string>(preview.begin(), preview.end()),
            std::set<std::string>(garbage.begin(), garbage.end()));
  EXPECT_EQ(deleted, 2);  // steps 100 and 300 (best = 200, latest = 400)
  std::set<std::string> g(garbage.begin(), garbage.end());
  EXPECT_TRUE(g.count(ArtifactDigest("ck0")));
  EXPECT_TRUE(g.count(ArtifactDigest("ck2")));
  EXPECT_TRUE(g.count(ArtifactDigest("orphan")));
  EXPECT_FALSE(g.count(ArtifactDigest("ck1")));
  EXPECT_FALSE(g.count(ArtifactDigest("ck3")));
  for (const auto& d : garbage) ASSERT_OK(store_->ForgetArtifact(d));
  ASSERT_OK_AND_ASSIGN(auto cks, store_->ListCheckpoints(t.lease().job_id()));
  ASSERT_EQ(cks.checkpoints_size(), 2);
  EXPECT_TRUE(cks.checkpoints(0).is_best());
  EXPECT_TRUE(cks.checkpoints(1).is_latest());
  ASSERT_OK_AND_ASSIGN(auto st, store_->StatArtifact(ArtifactDigest("orphan")));
  EXPECT_FALSE(st.exists());
}

// dataset.import: the artifact must be on the coordinator, or nothing is
// created; with it, the import job is SUCCEEDED at once, the train job
// leases the artifact as the task's dataset, and the GC keeps it.
TEST_F(StoreTest, ImportedDatasetIsAnOutputTheTrainJobLeases) {
  const std::string digest = ArtifactDigest("imported-dataset");
  std::string text = kSweep;
  text.replace(text.find("dataset: {rollouts: 4}"), 22,
               "dataset: {rollouts: 4, import: {8x8-2p-2f: " + digest + "}}");
  const sweep::ExpandedSweep sw = Expand(text);
  ASSERT_EQ(sw.num_import, 1);
  ASSERT_EQ(sw.num_collect, 1);
  EXPECT_THAT(store_->Submit(sw, text, "req-imp", false, 100),
              StatusIs(absl::StatusCode::kFailedPrecondition,
                       HasSubstr("the dataset of task lbf/8x8-2p-2f (" +
                                 digest + ") is not on the coordinator")));
  v1::ListJobsRequest all;
  ASSERT_OK_AND_ASSIGN(auto jobs, store_->ListJobs(all));
  EXPECT_EQ(jobs.total(), 0);
  EXPECT_THAT(store_->GetSweep("small"), StatusIs(absl::StatusCode::kNotFound));
  ASSERT_OK_AND_ASSIGN(auto replay, store_->FindSubmitRequest("req-imp"));
  EXPECT_FALSE(replay.has_value());
  // A checkpoint is not a dataset.
  const std::string ck = Upload("a-checkpoint", "checkpoint");
  std::string ck_text = text;
  ck_text.replace(ck_text.find(digest), digest.size(), ck);
  EXPECT_THAT(store_->Submit(Expand(ck_text), ck_text, "", false, 100),
              StatusIs(absl::StatusCode::kFailedPrecondition,
                       HasSubstr("is a checkpoint, not a dataset")));

  ASSERT_OK(store_->RecordArtifact(digest, 1234, "dataset", ""));
  ASSERT_OK_AND_ASSIGN(auto r, store_->Submit(sw, text, "", false, 100));
  EXPECT_EQ(r.num_import_jobs(), 1);
  EXPECT_EQ(r.new_jobs(), 4);  // import, collect, train, eval
  const std::string import_id = sw.jobs[0].id;
  ASSERT_OK_AND_ASSIGN(auto detail, store_->GetJob(import_id));
  EXPECT_EQ(detail.job().kind(), v1::IMPORT);
  EXPECT_EQ(JobStateName(detail.job().state()), "SUCCEEDED");
  ASSERT_EQ(detail.outputs_size(), 1);
  EXPECT_EQ(detail.outputs(0).name(), "dataset");
  EXPECT_EQ(detail.outputs(0).digest(), digest);
  EXPECT_EQ(detail.outputs(0).size_bytes(), 1234);
  // Only the other task's collect job is leased; then the train job, whose
  // lease carries both datasets under their tasks' names.
  v1::Assignment c = MustClaim("cpu");
  EXPECT_EQ(c.kind(), v1::COLLECT);
  ASSERT_OK(Succeed(c, "collected").status());
  ASSERT_OK_AND_ASSIGN(auto none, store_->Claim(Worker("w2", "cpu")));
  EXPECT_FALSE(none.has_value());  // the import job is never leased
  v1::Assignment t = MustClaim("gpu");
  EXPECT_EQ(t.kind(), v1::TRAIN);
  std::map<std::string, std::string> inputs;
  for (const auto& in : t.inputs()) inputs[in.name()] = in.digest();
  EXPECT_EQ(inputs,
            (std::map<std::string, std::string>{
                {"dataset/lbf/8x8-2p-2f", digest},
                {"dataset/lbf/10x10-3p-3f", ArtifactDigest("collected")}}));
  now_ += 10;
  ASSERT_OK_AND_ASSIGN(auto garbage, store_->MarkGarbage(0, nullptr));
  EXPECT_THAT(garbage, ::testing::Not(::testing::Contains(digest)));
  ASSERT_OK_AND_ASSIGN(auto st, store_->StatArtifact(digest));
  EXPECT_TRUE(st.pinned());
}

TEST_F(StoreTest, OnlineBackupIsAConsistentCopy) {
  SubmitSmall();
  const std::string out = dir_ + "/backup.db";
  ASSERT_OK(store_->Backup(out));
  sqlite3* db = nullptr;
  ASSERT_EQ(sqlite3_open_v2(out.c_str(), &db, SQLITE_OPEN_READONLY, nullptr),
            SQLITE_OK);
  sqlite3_stmt* stmt = nullptr;
  ASSERT_EQ(
      sqlite3_prepare_v2(db, "SELECT COUNT(*) FROM jobs", -1, &stmt, nullptr),
      SQLITE_OK);
  ASSERT_EQ(sqlite3_step(stmt), SQLITE_ROW);
  EXPECT_EQ(sqlite3_column_int(stmt, 0), 4);
  sqlite3_finalize(stmt);
  sqlite3_close(db);
}

// Heartbeats from many threads are group-committed; each still gets its own
// answer: valid leases are extended, a stale token in the same batches is
// rejected without affecting the others, and worker rows are written too.
TEST_F(StoreTest, ConcurrentHeartbeatsAreGroupCommittedWithTheirOwnAnswers) {
  SubmitSmall();
  v1::Assignment a = MustClaim("cpu");
  v1::Assignment b = MustClaim("cpu");
  ASSERT_NE(a.lease().job_id(), b.lease().job_id());
  v1::Lease stale = a.lease();
  stale.set_token("not-the-token");
  std::atomic<int> ok{0}, rejected{0}, other{0};
  std::vector<std::thread> threads;
  for (int t = 0; t < 8; ++t) {
    threads.emplace_back([&, t] {
      const v1::Lease& lease = t < 3 ? a.lease() : (t < 6 ? b.lease() : stale);
      for (int i = 0; i < 100; ++i) {
        v1::JobProgress p;
        p.set_step(i);
        if (i % 10 == 0) {
          EXPECT_OK(store_->TouchWorker(Worker("w" + std::to_string(t), "cpu"),
                                        false));
        }
        auto st = store_->Heartbeat(lease, p);
        if (st.ok() && *st == v1::RUNNING) {
          ++ok;
        } else if (st.status().code() ==
                   absl::StatusCode::kFailedPrecondition) {
          ++rejected;
        } else {
          ++other;
        }
      }
    });
  }
  for (auto& th : threads) th.join();
  EXPECT_EQ(ok.load(), 600);
  EXPECT_EQ(rejected.load(), 200);
  EXPECT_EQ(other.load(), 0);
  EXPECT_EQ(StateOf(a.lease().job_id()), "RUNNING");
  EXPECT_EQ(StateOf(b.lease().job_id()), "RUNNING");
  v1::ListWorkersRequest lw;
  ASSERT_OK_AND_ASSIGN(auto workers, store_->ListWorkers(lw));
  EXPECT_GE(workers.workers_size(), 8);
  // The extensions were committed: no expiry before one TTL from now.
  now_ += 999;
  ASSERT_OK_AND_ASSIGN(int n, store_->ReapExpired());
  EXPECT_EQ(n, 0);
  now_ += 2;
  ASSERT_OK_AND_ASSIGN(n, store_->ReapExpired());
  EXPECT_EQ(n, 2);
}

// The per-run summary (run_values) that task-averaged queries read follows
// every write to `results` (insert, replace, delete; here by plain SQL, as
// the triggers see any writer) and equals the average over the task rows.
TEST_F(StoreTest, TaskAveragedQueryFollowsEveryResultWrite) {
  v1::SubmitResponse sub = SubmitSmall();
  std::string eval_job;
  for (const auto& j : sub.jobs()) {
    if (j.kind() == v1::EVAL) eval_job = j.id();
  }
  ASSERT_FALSE(eval_job.empty());
  sqlite3* db = nullptr;
  ASSERT_EQ(sqlite3_open((dir_ + "/index.db").c_str(), &db), SQLITE_OK);
  sqlite3_busy_timeout(db, 5000);
  auto exec = [&](const std::string& sql) {
    char* err = nullptr;
    EXPECT_EQ(sqlite3_exec(db, sql.c_str(), nullptr, nullptr, &err), SQLITE_OK)
        << (err ? err : "") << " in " << sql;
    sqlite3_free(err);
  };
  auto row = [&](const char* task, const char* split, double v) {
    return absl::StrCat(
        "INSERT OR REPLACE INTO results(job_id, task, split, metric, value, "
        "episodes, attempt) VALUES ('",
        eval_job, "', '", task, "', '", split, "', 'return', ", v, ", 10, 1)");
  };
  auto mean = [&](const std::string& split) {
    v1::QueryResultsRequest q;
    q.set_sweep("small");
    q.set_metric("return");
    q.set_split(split);
    auto res = store_->QueryResults(q);
    EXPECT_TRUE(res.ok()) << res.status();
    EXPECT_EQ(res->rows_size(), 1);
    return res->rows_size() == 1 ? res->rows(0).mean() : -1.0;
  };
  exec(row("lbf/8x8-2p-2f", "train", 0.2));
  exec(row("lbf/10x10-3p-3f", "train", 0.4));
  exec(row("lbf/12x12-4p-5f", "test", 0.9));
  EXPECT_DOUBLE_EQ(mean(""), (0.2 + 0.4 + 0.9) / 3);
  EXPECT_DOUBLE_EQ(mean("train"), 0.3);
  EXPECT_DOUBLE_EQ(mean("test"), 0.9);
  // Replaced (a retried eval re-reports), moved to another split, deleted.
  exec(row("lbf/12x12-4p-5f", "test", 0.6));
  EXPECT_DOUBLE_EQ(mean("test"), 0.6);
  exec(row("lbf/10x10-3p-3f", "test", 0.4));
  EXPECT_DOUBLE_EQ(mean("train"), 0.2);
  EXPECT_DOUBLE_EQ(mean("test"), 0.5);
  exec("UPDATE results SET value = 1.0 WHERE task = 'lbf/8x8-2p-2f'");
  EXPECT_DOUBLE_EQ(mean("train"), 1.0);
  exec("DELETE FROM results WHERE task = 'lbf/12x12-4p-5f'");
  EXPECT_DOUBLE_EQ(mean("test"), 0.4);
  EXPECT_DOUBLE_EQ(mean(""), 0.7);
  // The summary table holds exactly the grouped task rows.
  sqlite3_stmt* st = nullptr;
  ASSERT_EQ(sqlite3_prepare_v2(
                db,
                "SELECT COUNT(*) FROM (SELECT job_id, metric, split, "
                "SUM(value) AS t, COUNT(*) AS n FROM results GROUP BY 1, 2, 3) "
                "g FULL JOIN run_values r USING (job_id, metric, split) "
                "WHERE r.n IS NULL OR g.n IS NULL OR r.n != g.n OR "
                "abs(r.total - g.t) > 1e-12",
                -1, &st, nullptr),
            SQLITE_OK)
      << sqlite3_errmsg(db);
  ASSERT_EQ(sqlite3_step(st), SQLITE_ROW);
  EXPECT_EQ(sqlite3_column_int(st, 0), 0);
  sqlite3_finalize(st);
  sqlite3_close(db);
}

TEST_F(StoreTest, RefusesADatabaseFromANewerBinary) {
  store_.reset();
  {
    sqlite3* db = nullptr;
    ASSERT_EQ(sqlite3_open((dir_ + "/index.db").c_str(), &db), SQLITE_OK);
    ASSERT_EQ(
        sqlite3_exec(db, "PRAGMA user_version=999", nullptr, nullptr, nullptr),
        SQLITE_OK);
    sqlite3_close(db);
  }
  StoreConfig config;
  config.db_path = dir_ + "/index.db";
  EXPECT_THAT(Store::Open(config),
              StatusIs(absl::StatusCode::kFailedPrecondition,
                       HasSubstr("schema version 999")));
}

}  // namespace
}  // namespace mtmarl::store

#include "server/console/console_fixture.h"

#include "absl/strings/str_cat.h"
#include "common/sha256.h"
#include "common/status_macros.h"
#include "server/sweep/sweep.h"
#include "server/sweep/task_catalog.h"

namespace mtmarl::console {
namespace {

const sweep::TaskCatalog& Catalog() {
  static const sweep::StaticTaskCatalog catalog({
      {"lbf/8x8-2p-2f", "train", {}},
      {"lbf/10x10-3p-3f", "train", {}},
      {"lbf/12x12-4p-5f", "test", {}},
  });
  return catalog;
}

constexpr char kDone[] = R"(name: done
env: lbf
algorithms: [oryx]
seeds: [0]
train_tasks: [8x8-2p-2f, 10x10-3p-3f]
dataset: {rollouts: 4}
)";

constexpr char kLive[] = R"(name: live
env: lbf
algorithms: [oryx]
seeds: [0, 1]
train_tasks: [8x8-2p-2f, 10x10-3p-3f]
dataset: {rollouts: 8}
retries: {errors: 0, lost: 0}
)";

absl::Status Submit(store::Store* store, const char* text) {
  ASSIGN_OR_RETURN(sweep::ExpandedSweep s,
                   sweep::ParseAndExpandSweep(text, "s.yaml", Catalog()));
  return store->Submit(s, text, "", false, 100).status();
}

absl::StatusOr<v1::Assignment> Claim(store::Store* store,
                                     const std::string& queue) {
  v1::WorkerInfo w;
  w.set_worker_id("w-" + queue);
  w.add_queues(queue);
  ASSIGN_OR_RETURN(std::optional<v1::Assignment> a, store->Claim(w));
  if (!a) return absl::InternalError("nothing to claim in " + queue);
  return *a;
}

absl::Status Succeed(store::Store* store, const v1::Assignment& a) {
  v1::ReportResultRequest r;
  *r.mutable_lease() = a.lease();
  r.set_outcome(v1::ReportResultRequest::SUCCEEDED);
  if (a.kind() == v1::COLLECT) {
    const std::string data = "data-" + a.lease().job_id();
    RETURN_IF_ERROR(store->RecordArtifact(ArtifactDigest(data), data.size(),
                                          "dataset", ""));
    auto* o = r.add_outputs();
    o->set_name("dataset");
    o->set_digest(ArtifactDigest(data));
  }
  if (a.kind() == v1::EVAL) {
    for (const char* task : {"lbf/8x8-2p-2f", "lbf/12x12-4p-5f"}) {
      const bool train = std::string(task) == "lbf/8x8-2p-2f";
      for (const char* metric : {"return", "normalized_return"}) {
        auto* x = r.add_results();
        x->set_task(task);
        x->set_split(train ? "train" : "test");
        x->set_metric(metric);
        x->set_value((train ? 0.75 : 0.25) *
                     (std::string(metric) == "return" ? 4 : 1));
        x->set_episodes(320);
      }
    }
  }
  return store->ReportResult(r).status();
}

absl::Status Metrics(store::Store* store, const v1::Assignment& a, int steps,
                     double scale) {
  v1::ReportMetricsRequest m;
  *m.mutable_lease() = a.lease();
  for (int i = 0; i < steps; ++i) {
    auto* p = m.add_metrics();
    p->set_key("train/loss");
    p->set_step(i * 10);
    p->set_value(scale / (i + 1));
  }
  return store->ReportMetrics(m).status();
}

absl::Status Logs(store::Store* store, const v1::Assignment& a,
                  std::vector<std::string> lines) {
  v1::AppendLogsRequest l;
  *l.mutable_lease() = a.lease();
  for (auto& s : lines) l.add_lines(std::move(s));
  return store->AppendLogs(l).status();
}

}  // namespace

absl::StatusOr<std::unique_ptr<store::Store>> OpenDemoStore(
    const std::string& db_path) {
  store::StoreConfig config;
  config.db_path = db_path;
  config.read_connections = 2;
  return store::Store::Open(config);
}

absl::StatusOr<DemoJobs> PopulateDemo(store::Store* store) {
  DemoJobs ids;
  RETURN_IF_ERROR(Submit(store, kDone));
  for (int i = 0; i < 2; ++i) {
    ASSIGN_OR_RETURN(v1::Assignment c, Claim(store, "cpu"));
    RETURN_IF_ERROR(Succeed(store, c));
  }
  ASSIGN_OR_RETURN(v1::Assignment t, Claim(store, "gpu"));
  ids.done_train = t.lease().job_id();
  RETURN_IF_ERROR(store->Heartbeat(t.lease(), v1::JobProgress()).status());
  RETURN_IF_ERROR(Metrics(store, t, 5, 1.0));
  for (int step : {20, 40}) {
    const std::string ck = absl::StrCat("ck", step, t.lease().job_id());
    RETURN_IF_ERROR(
        store->RecordArtifact(ArtifactDigest(ck), ck.size(), "checkpoint", ""));
    v1::CommitCheckpointRequest c;
    *c.mutable_lease() = t.lease();
    c.set_step(step);
    c.mutable_artifact()->set_digest(ArtifactDigest(ck));
    c.set_score(step / 100.0);
    c.set_has_score(true);
    RETURN_IF_ERROR(store->CommitCheckpoint(c).status());
  }
  RETURN_IF_ERROR(Logs(store, t, {"train: loading", "train: done"}));
  RETURN_IF_ERROR(Succeed(store, t));
  ASSIGN_OR_RETURN(v1::Assignment e, Claim(store, "cpu"));
  ids.done_eval = e.lease().job_id();
  RETURN_IF_ERROR(Succeed(store, e));

  RETURN_IF_ERROR(Submit(store, kLive));
  for (int i = 0; i < 2; ++i) {
    ASSIGN_OR_RETURN(v1::Assignment c, Claim(store, "cpu"));
    RETURN_IF_ERROR(Succeed(store, c));
  }
  ASSIGN_OR_RETURN(v1::Assignment run, Claim(store, "gpu"));
  ids.live_running_train = run.lease().job_id();
  v1::JobProgress progress;
  progress.set_step(20);
  progress.set_total_steps(100);
  progress.set_phase("training");
  RETURN_IF_ERROR(store->Heartbeat(run.lease(), progress).status());
  RETURN_IF_ERROR(Metrics(store, run, 3, 2.0));
  RETURN_IF_ERROR(Logs(store, run, {"train: step 0", "train: step 20"}));
  ASSIGN_OR_RETURN(v1::Assignment bad, Claim(store, "gpu"));
  ids.live_failed_train = bad.lease().job_id();
  RETURN_IF_ERROR(Metrics(store, bad, 2, 3.0));
  RETURN_IF_ERROR(Logs(store, bad, {"train: step 0", "boom"}));
  v1::ReportResultRequest f;
  *f.mutable_lease() = bad.lease();
  f.set_outcome(v1::ReportResultRequest::FAILED);
  f.set_retryable(false);
  f.set_message("boom");
  f.set_exit_code(3);
  RETURN_IF_ERROR(store->ReportResult(f).status());
  return ids;
}

}  // namespace mtmarl::console

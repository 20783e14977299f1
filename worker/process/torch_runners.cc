// Train and eval runners (LibTorch): RunTraining (worker/train) and
// EvaluateCheckpoint (worker/eval) driven from job payloads
// (docs/coordinator.md "Job payloads"). Compiled only when the training core
// is built; this file also provides MakeRunners and CudaAvailable for such
// builds (collect_only_runners.cc for the others).
#include <sys/stat.h>
#include <unistd.h>

#include <chrono>
#include <cmath>
#include <fstream>
#include <mutex>
#include <set>
#include <thread>

#include "absl/strings/str_cat.h"
#include "common/file_util.h"
#include "common/provenance.h"
#include "common/status_macros.h"
#include "envs/registry/registry.h"
#include "jobspec/eval_spec.h"
#include "torch/torch.h"
#include "worker/data/collect.h"
#include "worker/data/dataset.h"
#include "worker/eval/evaluator.h"
#include "worker/process/runners.h"
#include "worker/train/run_training.h"
#include "worker/train/trainer.h"

namespace mtmarl::worker {
namespace v1 = ::mtmarl::v1;
using json = nlohmann::json;

bool CudaAvailable() { return torch::cuda::is_available(); }

namespace {

int64_t MtimeNs(const std::string& path) {
  struct stat st;
  if (::stat(path.c_str(), &st) != 0) return -1;
  return static_cast<int64_t>(st.st_mtim.tv_sec) * 1000000000LL +
         st.st_mtim.tv_nsec;
}

absl::Status CopyFile(const std::string& from, const std::string& to) {
  auto data = ReadFile(from);
  if (!data.ok()) return data.status();
  return WriteFileAtomic(to, *data);
}

// The input artifact named `name` of an assignment.
const v1::ArtifactRef* FindInput(const v1::Assignment& a,
                                 const std::string& name) {
  for (const auto& in : a.inputs()) {
    if (in.name() == name) return &in;
  }
  return nullptr;
}

// Reference return of a task (expert, fixed seed, 320 episodes: the same
// normaliser the datasets record), cached in the worker's cache dir.
absl::StatusOr<double> ReferenceReturn(JobContext& ctx,
                                       const std::string& task_name) {
  static std::mutex mu;
  std::lock_guard<std::mutex> lock(mu);
  const std::string path = ctx.cache().dir() + "/reference_returns.json";
  json cache = json::parse(ReadFile(path).value_or("{}"), nullptr, false);
  if (!cache.is_object()) cache = json::object();
  if (cache.contains(task_name)) return cache[task_name].get<double>();
  auto task = envs::FindTask(task_name);
  if (!task.ok()) return task.status();
  auto ref = data::ComputeReferenceReturn(**task, data::kReferenceSeed, 320,
                                          std::max(1, ctx.threads()));
  if (!ref.ok()) return ref.status();
  cache[task_name] = ref->mean;
  (void)WriteFileAtomic(path, cache.dump(1));
  return ref->mean;
}

absl::StatusOr<train::TrainJobConfig> TrainConfigFromPayload(JobContext& ctx) {
  const json& p = ctx.payload();
  // The payload is a sweep cell in the job vocabulary; the expander checked
  // it with this same parser at submit.
  ASSIGN_OR_RETURN(train::TrainJobConfig config,
                   train::TrainJobConfigFromJson(p, /*for_submit=*/true));
  // What the worker decides: its device, its threads, where files go.
  config.train.device = ctx.device();
  config.train.torch_threads = std::max(1, ctx.threads());
  config.out_dir = ctx.work_dir() + "/train";
  // Datasets: one input per train task, made by its collect job or, for a
  // dataset the sweep imports, given by its import job.
  const std::string env = p.value("env", "");
  for (const auto& d : p.at("datasets")) {
    const std::string task = d.value("task", "");
    const std::string input = d.value("input", "dataset/" + task);
    const bool imported = d.contains("import_job");
    const std::string maker =
        imported ? "import job " + d.value("import_job", "?")
                 : "collect job " + d.value("collect_job", "?");
    const v1::ArtifactRef* ref = FindInput(ctx.assignment(), input);
    if (ref == nullptr) {
      return absl::FailedPreconditionError(
          "input '" + input + "' was not given with the lease (its " + maker +
          " has no dataset)");
    }
    auto dir = ctx.FetchDir(*ref);
    if (!dir.ok()) return dir.status();
    config.dataset_dirs.push_back(*dir);
    auto manifest = data::ReadManifest(*dir);
    if (!manifest.ok() && imported) {
      return absl::FailedPreconditionError(absl::StrCat(
          "dataset ", ref->digest(), " of ", maker, " (task ", task,
          ") is not a dataset: ", manifest.status().message()));
    }
    if (manifest.ok()) {
      // An imported dataset is checked when it is submitted; a digest
      // named in the sweep file is checked only here.
      if (manifest->family != env || manifest->task != task) {
        return absl::FailedPreconditionError(absl::StrCat(
            "dataset ", ref->digest(), " of ", maker, " holds env '",
            manifest->family, "' task '", manifest->task,
            "', but the train job reads it as env '", env, "' task '", task,
            "'"));
      }
      config.reference_returns[manifest->task] = manifest->reference.mean;
    }
  }
  return config;
}

}  // namespace

JobOutcome RunTrain(JobContext& ctx) {
  ctx.SetProgress(0, 0, "fetching datasets");
  auto config = TrainConfigFromPayload(ctx);
  if (!config.ok()) {
    const bool retryable = !absl::IsInvalidArgument(config.status());
    return JobOutcome::Failed(config.status(), retryable);
  }
  const std::string out = config->out_dir;
  (void)MakeDirs(out);
  const std::string latest = out + "/" + train::kLatestCheckpoint;
  const std::string best = out + "/" + train::kBestCheckpoint;
  // The committed checkpoints are the single resume rule: a local leftover
  // from an earlier attempt is replaced by them (or removed: from scratch).
  // The best so far comes with the latest, so a worker with a fresh cache
  // ends with the same best model as the one that started the job.
  const v1::Assignment& a = ctx.assignment();
  const bool resuming = !a.resume_checkpoint().digest().empty();
  // Steps already committed (either kind), and the newest committed best.
  std::set<int64_t> committed;
  int64_t best_committed_step = -1;
  ::unlink(latest.c_str());
  ::unlink(best.c_str());
  if (resuming) {
    for (const bool is_best : {false, true}) {
      const v1::ArtifactRef& ref =
          is_best ? a.resume_best_checkpoint() : a.resume_checkpoint();
      if (ref.digest().empty()) continue;
      auto file = ctx.FetchFile(ref);
      if (!file.ok()) return JobOutcome::Failed(file.status(), true);
      absl::Status s = CopyFile(*file, is_best ? best : latest);
      if (!s.ok()) return JobOutcome::Failed(s, true);
    }
    auto info = train::ReadCheckpointInfo(latest);
    if (!info.ok()) return JobOutcome::Failed(info.status(), true);
    committed.insert(a.resume_step());
    best_committed_step = info->best_step;
    if (!a.resume_best_checkpoint().digest().empty()) {
      committed.insert(a.resume_best_step());
    }
    if (info->best_step >= 0 && a.resume_best_step() != info->best_step) {
      // Only from a coordinator or worker older than the best-first commit
      // rule: the best model of that step is gone.
      ctx.Log(absl::StrCat(
          "warning: the checkpoint records its best at step ", info->best_step,
          " but the coordinator has ",
          a.resume_best_checkpoint().digest().empty()
              ? std::string("no best checkpoint")
              : absl::StrCat("the best of step ", a.resume_best_step())));
    }
    ctx.Log(absl::StrCat(
        "resuming from committed checkpoint at step ", a.resume_step(), " (",
        a.resume_checkpoint().digest(), ")",
        a.resume_best_checkpoint().digest().empty()
            ? std::string()
            : absl::StrCat(", best so far at step ", a.resume_best_step())));
  } else {
    ctx.Log("starting from step 0");
  }
  ctx.Log(absl::StrCat("training ", ctx.payload().value("algorithm", "?"),
                       " on ", config->train_tasks.size(), " task(s), ",
                       config->train.updates, " updates, device ", ctx.device(),
                       ctx.device() == "cpu"
                           ? " (no CUDA available: training on the CPU)"
                           : ""));
  const int64_t total = config->train.updates;
  train::MetricsCallback on_metrics = [&](int64_t step,
                                          const train::Metrics& metrics) {
    for (const auto& [k, v] : metrics) {
      ctx.Metric(absl::StrCat("train/", k), step, v);
    }
    ctx.SetProgress(step, total, "training");
  };
  // Committer: uploads and commits new checkpoint files as they appear. The
  // fetched files of a resume are already committed.
  int64_t seen_latest = MtimeNs(latest), seen_best = MtimeNs(best);
  std::mutex commit_mu;
  auto commit_if_new = [&](bool is_best) -> absl::Status {
    const std::string& path = is_best ? best : latest;
    int64_t& seen = is_best ? seen_best : seen_latest;
    const int64_t m = MtimeNs(path);
    if (m < 0 || m == seen) return absl::OkStatus();
    const std::string snap =
        ctx.work_dir() + (is_best ? "/commit-best.pt" : "/commit-latest.pt");
    RETURN_IF_ERROR(CopyFile(path, snap));
    auto info = train::ReadCheckpointInfo(snap);
    if (!info.ok()) return info.status();
    // A latest whose best is not committed yet waits (a resume elsewhere
    // would get this latest without its best); a later one will do.
    if (!is_best && info->best_step > best_committed_step)
      return absl::OkStatus();
    seen = m;
    if (!committed.count(info->step)) {
      // The score saved in the file itself: the metrics callback that
      // reports it runs after the file is written.
      const double score = info->best_score;
      const bool has_score = is_best && info->best_step >= 0;
      auto id =
          ctx.CommitCheckpoint(snap, info->step,
                               json{{"kind", is_best ? "best" : "latest"},
                                    {"provenance", BuildProvenance().ToJson()}},
                               score, has_score);
      if (!id.ok()) return id.status();
      committed.insert(info->step);
      ctx.Log(absl::StrCat("committed ", *id, is_best ? " (best, score " : "",
                           is_best ? std::to_string(score) : "",
                           is_best ? ")" : ""));
    }
    if (is_best)
      best_committed_step = std::max(best_committed_step, info->step);
    return absl::OkStatus();
  };
  // Best first: a latest checkpoint names its best's step.
  auto commit_new = [&]() -> absl::Status {
    std::lock_guard<std::mutex> lock(commit_mu);
    RETURN_IF_ERROR(commit_if_new(/*is_best=*/true));
    return commit_if_new(/*is_best=*/false);
  };
  train::StopToken stop;
  std::atomic<bool> training{true};
  std::thread committer([&] {
    while (training.load()) {
      if (ctx.ShouldStop()) stop.RequestStop();
      absl::Status s = commit_new();
      if (!s.ok())
        ctx.Log("checkpoint commit failed (retrying): " +
                std::string(s.message()));
      for (int i = 0; i < 10 && training.load(); ++i) {
        if (ctx.ShouldStop()) stop.RequestStop();
        std::this_thread::sleep_for(std::chrono::milliseconds(100));
      }
    }
  });
  absl::StatusOr<train::TrainResult> result;
  try {
    result = train::RunTraining(*config, on_metrics, stop);
  } catch (const std::exception& e) {
    result = absl::InternalError(std::string("training crashed: ") + e.what());
  }
  training.store(false);
  committer.join();
  if (ctx.stop_reason() == StopReason::kLeaseLost) {
    return JobOutcome::Failed(absl::AbortedError("lease lost"),
                              true);  // not reported
  }
  if (!result.ok()) {
    const bool retryable = !absl::IsInvalidArgument(result.status());
    return JobOutcome::Failed(result.status(), retryable);
  }
  absl::Status s = commit_new();
  if (!s.ok())
    return JobOutcome::Failed(Annotate(s, "committing the final checkpoint"),
                              true);
  JobOutcome o;
  if (result->stopped) {
    o.outcome = ctx.stop_reason() == StopReason::kCancelled
                    ? v1::ReportResultRequest::CANCELLED
                    : v1::ReportResultRequest::PREEMPTED;
    o.message = absl::StrCat("stopped at update ", result->steps,
                             " (checkpoint committed)");
    return o;
  }
  const std::string final_ckpt = result->best_checkpoint.empty()
                                     ? result->last_checkpoint
                                     : result->best_checkpoint;
  if (!final_ckpt.empty()) {
    auto ref = ctx.Upload(final_ckpt, "checkpoint", "checkpoint");
    if (!ref.ok()) return JobOutcome::Failed(ref.status(), true);
    o.outputs.push_back(*ref);
  }
  o.summary = {{"steps", result->steps},
               {"best_step", result->best_step},
               {"best_score", result->best_score},
               {"seconds", result->seconds},
               {"device", ctx.device()}};
  o.message = absl::StrCat(
      result->steps, " updates in ", static_cast<int>(result->seconds),
      " s; best score ", result->best_score, " at update ", result->best_step);
  return o;
}

JobOutcome RunEval(JobContext& ctx) {
  const json& p = ctx.payload();
  const v1::ArtifactRef* ck = FindInput(ctx.assignment(), "checkpoint");
  if (ck == nullptr) {
    return JobOutcome::Failed(
        absl::FailedPreconditionError(
            "no checkpoint input was given with the lease"),
        true);
  }
  ctx.SetProgress(0, 0, "fetching checkpoint");
  auto path = ctx.FetchFile(*ck);
  if (!path.ok()) return JobOutcome::Failed(path.status(), true);
  auto spec = jobspec::EvalSpecFromPayload(p);
  if (!spec.ok()) {
    return JobOutcome::Failed(
        absl::InvalidArgumentError(
            absl::StrCat("bad eval payload: ", spec.status().message())),
        false);
  }
  eval::EvalJobConfig config;
  config.checkpoint = *path;
  config.device = ctx.device();
  config.options.episodes = spec->episodes;
  config.options.seed = spec->eval_seed;
  config.options.env_threads = std::max(1, ctx.threads());
  std::map<std::string, std::string> split_of;
  for (const jobspec::EvalTask& t : spec->tasks) {
    const std::string name = FullTaskName(spec->env, t.task);
    config.tasks.push_back(name);
    split_of[name] = t.split;
  }
  ctx.SetProgress(0, 0, "reference returns");
  for (const auto& t : config.tasks) {
    auto ref = ReferenceReturn(ctx, t);
    if (!ref.ok())
      return JobOutcome::Failed(ref.status(), !absl::IsNotFound(ref.status()));
    config.reference_returns[t] = *ref;
  }
  const int64_t total =
      static_cast<int64_t>(config.tasks.size()) * config.options.episodes;
  std::map<std::string, int> done_by_task;
  std::mutex mu;
  ctx.Log(absl::StrCat("evaluating ", ck->digest(), " on ", config.tasks.size(),
                       " task(s) x ", config.options.episodes,
                       " episodes, device ", ctx.device()));
  absl::StatusOr<eval::EvalReport> report;
  try {
    report = eval::EvaluateCheckpoint(
        config, [&](const std::string& task, int done, int) {
          std::lock_guard<std::mutex> lock(mu);
          done_by_task[task] = done;
          int64_t sum = 0;
          for (const auto& [k, v] : done_by_task) sum += v;
          ctx.SetProgress(sum, total, "evaluating",
                          absl::StrCat("eval ", done, "/",
                                       config.options.episodes, " on ", task));
        });
  } catch (const std::exception& e) {
    report =
        absl::InternalError(std::string("evaluation crashed: ") + e.what());
  }
  if (!report.ok()) {
    return JobOutcome::Failed(report.status(),
                              !absl::IsInvalidArgument(report.status()));
  }
  if (ctx.ShouldStop()) {
    JobOutcome o;
    o.outcome = ctx.stop_reason() == StopReason::kCancelled
                    ? v1::ReportResultRequest::CANCELLED
                    : v1::ReportResultRequest::PREEMPTED;
    o.message = "stopped (an eval restarts from scratch)";
    return o;
  }
  JobOutcome o;
  auto add = [&](const std::string& task, const std::string& metric,
                 double value, int episodes) {
    if (!std::isfinite(value)) return;
    v1::ResultValue r;
    r.set_task(task);
    r.set_split(split_of[task]);
    r.set_metric(metric);
    r.set_value(value);
    r.set_episodes(episodes);
    o.results.push_back(r);
  };
  for (const auto& t : report->tasks) {
    add(t.task, "return", t.mean_return, t.episodes);
    add(t.task, "return_std", t.std_return, t.episodes);
    add(t.task, "normalized_return", t.normalised_return, t.episodes);
    add(t.task, "reference_return", t.reference_return, t.episodes);
    add(t.task, "episodes", t.episodes, t.episodes);
    add(t.task, "win_rate", t.win_rate, t.episodes);
  }
  o.summary = eval::EvalReportToJson(*report, false);
  o.message =
      absl::StrCat(report->tasks.size(), " tasks; mean normalised return ",
                   report->mean_normalised_return);
  return o;
}

std::map<v1::JobKind, JobRunner> MakeRunners() {
  return {
      {v1::COLLECT, RunCollect}, {v1::TRAIN, RunTrain}, {v1::EVAL, RunEval}};
}

}  // namespace mtmarl::worker

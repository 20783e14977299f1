#include "worker/process/runners.h"

#include "absl/strings/str_cat.h"
#include "common/file_util.h"
#include "jobspec/collect_spec.h"
#include "worker/data/collect.h"

namespace mtmarl::worker {
namespace v1 = ::mtmarl::v1;
using json = nlohmann::json;

std::string FullTaskName(const std::string& env, const std::string& task) {
  if (task.find('/') != std::string::npos || env.empty()) return task;
  return env + "/" + task;
}

JobOutcome RunCollect(JobContext& ctx) {
  // The payload in the job vocabulary (jobspec/collect_spec.h; the sweep
  // expander checked it with the same parser).
  auto spec = jobspec::CollectSpecFromPayload(ctx.payload());
  if (!spec.ok()) {
    return JobOutcome::Failed(
        absl::InvalidArgumentError(
            absl::StrCat("bad collect payload: ", spec.status().message())),
        false);
  }
  data::CollectConfig config;
  config.task = FullTaskName(spec->env, spec->task);
  config.rollouts = spec->rollouts;
  config.episodes_per_rollout = spec->episodes_per_rollout;
  config.steps_per_rollout = spec->steps_per_rollout;
  config.seed = spec->seed;
  // Every quality subset is cut by the sampler at training time.
  const std::string quality = spec->quality;
  config.out_dir = ctx.work_dir() + "/dataset";
  config.threads = std::max(1, ctx.threads());
  config.show_progress = false;
  config.resume = true;
  ctx.SetProgress(
      0, static_cast<int64_t>(config.rollouts) * config.episodes_per_rollout,
      "collecting", config.task);
  ctx.Log(absl::StrCat(
      "collecting ", config.task, ": ", config.rollouts, " rollouts x ",
      config.steps_per_rollout > 0
          ? absl::StrCat(">= ", config.steps_per_rollout, " steps (waves of ",
                         config.episodes_per_rollout, " episodes)")
          : absl::StrCat(config.episodes_per_rollout, " episodes"),
      ", seed ", config.seed,
      quality == "all" ? ""
                       : " (quality '" + quality +
                             "' is selected by the sampler when training)"));
  absl::StatusOr<data::CollectSummary> summary;
  auto existing = data::ReadManifest(config.out_dir);
  if (existing.ok()) {
    // A previous attempt finished collecting but did not report.
    data::CollectSummary s;
    s.out_dir = config.out_dir;
    s.manifest = *existing;
    summary = s;
  } else {
    summary =
        data::CollectDataset(config, [&](const data::CollectProgress& pr) {
          const bool by_steps = pr.timesteps_total > 0;
          ctx.SetProgress(by_steps ? pr.timesteps : pr.episodes_done,
                          by_steps ? pr.timesteps_total : pr.episodes_total,
                          "collecting",
                          absl::StrCat("rollout ", pr.rollouts_done, "/",
                                       pr.rollouts_total));
          ctx.Metric("collect/episodes", pr.rollouts_done,
                     static_cast<double>(pr.episodes_done));
          return !ctx.ShouldStop();
        });
  }
  if (!summary.ok()) {
    if (absl::IsCancelled(summary.status())) {
      JobOutcome o;
      o.outcome = ctx.stop_reason() == StopReason::kCancelled
                      ? v1::ReportResultRequest::CANCELLED
                      : v1::ReportResultRequest::PREEMPTED;
      o.message =
          "stopped; the partial dataset resumes on the next attempt on this "
          "worker";
      return o;
    }
    const bool retryable = !absl::IsInvalidArgument(summary.status()) &&
                           !absl::IsNotFound(summary.status());
    return JobOutcome::Failed(summary.status(), retryable);
  }
  ctx.SetProgress(summary->manifest.episodes, summary->manifest.episodes,
                  "uploading");
  auto ref = ctx.Upload(config.out_dir, "dataset", "dataset");
  if (!ref.ok()) return JobOutcome::Failed(ref.status(), true);
  JobOutcome o;
  o.outputs.push_back(*ref);
  const auto& m = summary->manifest;
  o.summary = {{"task", m.task},
               {"episodes", m.episodes},
               {"timesteps", m.timesteps},
               {"seconds", summary->seconds},
               {"reference_return",
                {{"mean", m.reference.mean},
                 {"std", m.reference.std},
                 {"episodes", m.reference.episodes},
                 {"policy", m.reference.policy}}}};
  o.message = absl::StrCat(m.episodes, " episodes, ", m.timesteps,
                           " steps; reference return ", m.reference.mean);
  return o;
}

}  // namespace mtmarl::worker

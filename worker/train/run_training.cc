#include "worker/train/run_training.h"

#include <torch/torch.h>

#include <filesystem>

#include "absl/strings/str_cat.h"
#include "common/logging.h"
#include "common/provenance.h"
#include "common/status_macros.h"
#include "envs/registry/registry.h"
#include "worker/algos/algorithm.h"
#include "worker/checkpoint/checkpoint.h"
#include "worker/data/sampler.h"
#include "worker/eval/evaluator.h"
#include "worker/model/device.h"
#include "worker/model/sable.h"

namespace mtmarl::train {

namespace {

// data::Sampler as a BatchSource. Its RNG state is not exported, so the
// state is the number of batches drawn and RestoreState replays that many
// (exact, since the sampler's batches depend only on seed, config, data).
class SamplerSource : public BatchSource {
 public:
  explicit SamplerSource(std::unique_ptr<data::Sampler> sampler)
      : sampler_(std::move(sampler)) {}
  absl::Status Next(data::Batch* batch) override {
    RETURN_IF_ERROR(sampler_->Next(batch));
    ++drawn_;
    return absl::OkStatus();
  }
  std::string SaveState() const override { return std::to_string(drawn_); }
  absl::Status RestoreState(const std::string& state) override {
    int64_t target = 0;
    try {
      target = state.empty() ? 0 : std::stoll(state);
    } catch (...) {
      return absl::InvalidArgumentError("bad sampler state in checkpoint");
    }
    if (target < drawn_) {
      return absl::FailedPreconditionError(
          "sampler already past the checkpoint");
    }
    if (target > drawn_) {
      MT_LOG(INFO) << "resume: replaying " << (target - drawn_)
                   << " sampler batches";
    }
    data::Batch scratch;
    while (drawn_ < target) RETURN_IF_ERROR(Next(&scratch));
    return absl::OkStatus();
  }

 private:
  std::unique_ptr<data::Sampler> sampler_;
  int64_t drawn_ = 0;
};

}  // namespace

absl::StatusOr<std::vector<const envs::Task*>> ResolveTrainTasks(
    const TrainJobConfig& c) {
  std::vector<const envs::Task*> tasks;
  if (c.train_tasks.empty()) {
    tasks = envs::TasksOf(c.env, envs::Split::kTrain);
    if (tasks.empty()) {
      return absl::InvalidArgumentError(absl::StrCat(
          "env '", c.env,
          "' has no registered train tasks (known envs: lbf, rware, "
          "connector, smax)"));
    }
    return tasks;
  }
  for (const std::string& name : c.train_tasks) {
    ASSIGN_OR_RETURN(const envs::Task* t, envs::FindTask(name));
    if (t->family != c.env) {
      return absl::InvalidArgumentError(
          absl::StrCat("train task '", name, "' belongs to env '", t->family,
                       "', not '", c.env, "'"));
    }
    tasks.push_back(t);
  }
  return tasks;
}

absl::StatusOr<envs::FamilyLayout> FamilyLayoutFor(const std::string& env,
                                                   bool with_agent_id) {
  std::vector<const envs::Task*> all = envs::TasksOf(env);
  if (all.empty())
    return absl::InvalidArgumentError(absl::StrCat("unknown env '", env, "'"));
  return envs::FamilyLayout::Create(all, with_agent_id);
}

absl::StatusOr<envs::FamilyLayout> FamilyLayoutFor(
    const std::vector<const envs::Task*>& train_tasks, bool with_agent_id) {
  if (train_tasks.empty()) {
    return absl::InvalidArgumentError("no train tasks to define the layout");
  }
  const envs::Task& first = *train_tasks.front();
  for (const envs::Task* t : train_tasks) {
    if (t->variant != first.variant) {
      return absl::InvalidArgumentError(absl::StrCat(
          "train tasks ", first.name, " and ", t->name,
          " have different observations (variant '", first.variant, "' vs '",
          t->variant, "'); one model trains on one kind of observation"));
    }
  }
  return envs::FamilyLayout::Create(envs::LayoutTasksFor(first), with_agent_id);
}

namespace {

model::ModelConfig CompleteModel(const TrainJobConfig& config,
                                 const envs::FamilyLayout& layout,
                                 const envs::Task& first_task) {
  model::ModelConfig m = config.model;
  m.obs_width = layout.obs_width();
  m.num_actions = layout.max_actions();
  m.value_min = first_task.value_min;
  m.value_max = first_task.value_max;
  return m;
}

}  // namespace

absl::StatusOr<model::ModelConfig> TrainedModelConfig(
    const TrainJobConfig& config) {
  ASSIGN_OR_RETURN(std::vector<const envs::Task*> tasks,
                   ResolveTrainTasks(config));
  ASSIGN_OR_RETURN(envs::FamilyLayout layout,
                   FamilyLayoutFor(tasks, config.with_agent_id));
  return CompleteModel(config, layout, *tasks.front());
}

absl::StatusOr<TrainResult> RunTraining(const TrainJobConfig& config,
                                        const MetricsCallback& on_metrics,
                                        const StopToken& stop,
                                        const RunOptions& run) {
  ASSIGN_OR_RETURN(std::vector<const envs::Task*> tasks,
                   ResolveTrainTasks(config));
  // A non-positive normaliser would only fail (or silently flip the score) at
  // the first evaluation, after training time was spent.
  for (const auto& [task, ref] : config.reference_returns) {
    RETURN_IF_ERROR(eval::CheckReferenceReturn(task, ref));
  }
  ASSIGN_OR_RETURN(envs::FamilyLayout layout,
                   FamilyLayoutFor(tasks, config.with_agent_id));

  TrainerOptions opts;
  opts.model = CompleteModel(config, layout, *tasks.front());
  opts.algorithm = config.algorithm;
  opts.train = config.train;
  opts.out_dir = config.out_dir;
  nlohmann::json layout_names = nlohmann::json::array();
  for (const envs::Task* t : layout.tasks()) layout_names.push_back(t->name);
  nlohmann::json train_names = nlohmann::json::array();
  for (const envs::Task* t : tasks) train_names.push_back(t->name);
  opts.meta = {{checkpoint::kMetaFamily, config.env},
               {checkpoint::kMetaLayoutTasks, layout_names},
               {checkpoint::kMetaWithAgentId, config.with_agent_id},
               {checkpoint::kMetaTrainTasks, train_names},
               {checkpoint::kMetaReferenceReturns, config.reference_returns},
               {checkpoint::kMetaDatasetDirs, config.dataset_dirs},
               // Which code trained it, where (docs/architecture.md
               // "Provenance").
               {checkpoint::kMetaProvenance, BuildProvenance().ToJson()}};
  ASSIGN_OR_RETURN(opts.meta[checkpoint::kMetaProvenance]["device"],
                   model::ResolveDevice(config.train.device));

  std::unique_ptr<BatchSource> source;
  data::ObsStandardisation standardise;
  if (config.standardise_obs && run.source_factory) {
    return absl::InvalidArgumentError(
        "standardise_obs needs the dataset sampler (its statistics come from "
        "the training datasets)");
  }
  if (run.source_factory) {
    ASSIGN_OR_RETURN(source, run.source_factory(config, layout));
    opts.permute_in_trainer = !run.source_permutes;
  } else {
    if (config.dataset_dirs.empty()) {
      return absl::InvalidArgumentError(
          "job config: 'dataset_dirs' is empty; list one dataset directory per "
          "train task");
    }
    data::SamplerConfig sc;
    sc.batch_size = config.train.batch_size;
    sc.seq_len = config.train.seq_len;
    sc.seed = config.train.seed;
    sc.with_agent_id = config.with_agent_id;
    sc.shuffle_agents =
        config.algorithm.permutation != algos::PermutationMode::kNone;
    sc.pads_last =
        config.algorithm.permutation == algos::PermutationMode::kPadsLast;
    sc.layout_scope = data::SamplerConfig::LayoutScope::kFamily;
    ASSIGN_OR_RETURN(sc.quality, data::ParseQualityFilter(config.quality));
    sc.max_rollouts = config.max_rollouts;
    ASSIGN_OR_RETURN(sc.task_sampling,
                     data::ParseTaskSampling(config.task_sampling));
    sc.mask_padding = config.mask_padding;
    if (config.standardise_obs) {
      // Statistics from the data as stored, then a sampler that applies them.
      data::SamplerConfig raw = sc;
      raw.prefetch = 0;
      ASSIGN_OR_RETURN(auto stats_sampler,
                       data::Sampler::Create(raw, config.dataset_dirs));
      ASSIGN_OR_RETURN(standardise, stats_sampler->ComputeObsStandardisation());
      sc.obs_standardisation = standardise;
      opts.meta[checkpoint::kMetaObsStandardisation] = standardise.ToJson();
    }
    ASSIGN_OR_RETURN(auto sampler,
                     data::Sampler::Create(sc, config.dataset_dirs));
    if (sampler->layout().obs_width() != layout.obs_width() ||
        sampler->layout().max_actions() != layout.max_actions()) {
      return absl::InternalError(
          "sampler layout differs from the env family layout");
    }
    source = std::make_unique<SamplerSource>(std::move(sampler));
    opts.permute_in_trainer =
        false;  // the sampler permutes (docs/models.md, 'Losses')
  }

  ASSIGN_OR_RETURN(auto trainer, Trainer::Create(opts, source.get()));
  const std::string latest =
      config.out_dir + "/" + checkpoint::kLatestCheckpoint;
  if (run.resume && std::filesystem::exists(latest)) {
    RETURN_IF_ERROR(trainer->LoadCheckpoint(latest));
    MT_LOG(INFO) << "resumed from " << latest << " at update "
                 << trainer->step();
  }
  ASSIGN_OR_RETURN(algos::ActionRule rule,
                   eval::ResolveActionRule(eval::ActionSelection::kAuto,
                                           config.algorithm.kind));
  const auto& refs = config.reference_returns;
  EvalFunction evaluate = [&](model::SableNetImpl& net, int64_t step,
                              Metrics* metrics) -> absl::StatusOr<double> {
    eval::EvalOptions eo;
    eo.episodes = config.train.eval_episodes;
    eo.obs_standardisation = standardise;
    eo.seed = config.train.seed * 1000003ULL + static_cast<uint64_t>(step);
    double sum = 0, norm_sum = 0;
    bool all_refs = true;
    for (const envs::Task* task : tasks) {
      auto it = refs.find(task->name);
      const double ref = it == refs.end() ? NAN : it->second;
      ASSIGN_OR_RETURN(eval::TaskEvalResult r,
                       eval::EvaluateTask(net, rule, layout, *task, eo, ref));
      metrics->emplace_back("eval/" + task->name + "/mean_return",
                            r.mean_return);
      sum += r.mean_return;
      if (std::isfinite(r.normalised_return)) {
        norm_sum += r.normalised_return;
      } else {
        all_refs = false;
      }
    }
    const double mean = sum / tasks.size();
    metrics->emplace_back("eval/mean_return", mean);
    if (all_refs) {
      metrics->emplace_back("eval/mean_normalised_return",
                            norm_sum / tasks.size());
      return norm_sum / tasks.size();
    }
    return mean;
  };
  return trainer->Run(stop, on_metrics, evaluate);
}

}  // namespace mtmarl::train

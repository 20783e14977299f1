// RunTraining end to end on the real LBF family layout with a synthetic batch
// source: periodic evaluation on the registered train task, best checkpoint
// with the layout meta, resume, and EvaluateCheckpoint on a test task.
#include "worker/train/run_training.h"

#include <gtest/gtest.h>

#include <filesystem>

#include "absl/strings/match.h"
#include "common/file_util.h"
#include "common/provenance.h"
#include "common/rng.h"
#include "common/status_matchers.h"
#include "envs/registry/registry.h"
#include "worker/checkpoint/checkpoint.h"
#include "worker/data/collect.h"
#include "worker/eval/evaluator.h"
#include "worker/model/sable.h"

namespace mtmarl::train {
namespace {

// Random valid batches in the layout's shape: two real agents, pads after.
class LayoutSource : public BatchSource {
 public:
  LayoutSource(const envs::FamilyLayout& layout, int b, int t)
      : n_(layout.max_agents()),
        o_(layout.obs_width()),
        a_(layout.max_actions()),
        b_(b),
        t_(t) {}
  absl::Status Next(data::Batch* batch) override {
    batch->Resize(b_, t_, n_, o_, a_);
    for (size_t j = 0; j < batch->actions.size(); ++j) {
      const bool real = static_cast<int>(j % n_) < 2;
      batch->agent_mask[j] = real;
      batch->actions[j] = real ? static_cast<int32_t>(rng_.Below(a_)) : 0;
      batch->rewards[j] = real ? rng_.UniformFloat(0, 1) : 0.f;
      for (int k = 0; k < a_; ++k) batch->legal[j * a_ + k] = real || k == 0;
      for (int f = 0; f < o_; ++f)
        batch->obs[j * o_ + f] = real ? rng_.UniformFloat(-1, 1) : 0.f;
    }
    for (size_t s = 0; s < batch->terminated.size(); ++s) {
      batch->terminated[s] = rng_.Bernoulli(0.1);
      batch->truncated[s] = 0;
    }
    return absl::OkStatus();
  }

 private:
  int n_, o_, a_, b_, t_;
  Rng rng_{4};
};

// A tiny LBF job on one task (reference return 1); tests set the rest.
TrainJobConfig TinyLbfJob(const std::string& task, const std::string& out_dir) {
  TrainJobConfig cfg;
  cfg.env = "lbf";
  cfg.train_tasks = {task};
  cfg.model.embed_dim = 16;
  cfg.model.heads = 2;
  cfg.train.batch_size = 4;
  cfg.train.eval_every = 2;
  cfg.train.device = "cpu";
  cfg.out_dir = out_dir;
  cfg.reference_returns = {{task, 1.0}};
  return cfg;
}

TEST(RunTrainingTest, TrainsEvaluatesCheckpointsAndResumes) {
  ASSERT_OK_AND_ASSIGN(std::string dir, MakeTempDir("run_training_test"));
  TrainJobConfig cfg = TinyLbfJob("lbf/8x8-2p-2f", dir);
  cfg.algorithm.kind = algos::AlgorithmKind::kOryx;
  cfg.train.updates = 4;
  cfg.train.seq_len = 3;
  cfg.train.eval_episodes = 4;
  RunOptions run;
  run.source_factory = [](const TrainJobConfig& c,
                          const envs::FamilyLayout& layout)
      -> absl::StatusOr<std::unique_ptr<BatchSource>> {
    return std::unique_ptr<BatchSource>(
        new LayoutSource(layout, c.train.batch_size, c.train.seq_len));
  };
  std::vector<std::string> keys;
  auto on_metrics = [&](int64_t, const Metrics& m) {
    for (const auto& [k, v] : m) keys.push_back(k);
  };
  ASSERT_OK_AND_ASSIGN(TrainResult r,
                       RunTraining(cfg, on_metrics, StopToken(), run));
  EXPECT_EQ(r.steps, 4);
  // The checkpoint file names the code that trained it.
  ASSERT_OK_AND_ASSIGN(checkpoint::CheckpointInfo info,
                       checkpoint::ReadCheckpointInfo(r.best_checkpoint));
  EXPECT_EQ(info.meta["provenance"].value("commit", ""),
            BuildProvenance().commit);
  EXPECT_FALSE(info.meta["provenance"].value("compiler", "").empty());
  EXPECT_EQ(info.meta["provenance"].value("device", ""), "cpu");
  EXPECT_GT(info.meta["provenance"].value("threads", 0), 0);
  EXPECT_GE(r.best_step, 2);
  EXPECT_NE(
      std::find(keys.begin(), keys.end(), "eval/lbf/8x8-2p-2f/mean_return"),
      keys.end());
  EXPECT_NE(std::find(keys.begin(), keys.end(), "eval/mean_normalised_return"),
            keys.end());
  // Resume continues from the checkpoint.
  cfg.train.updates = 6;
  ASSERT_OK_AND_ASSIGN(TrainResult r2,
                       RunTraining(cfg, nullptr, StopToken(), run));
  EXPECT_EQ(r2.steps, 6);
  // The best checkpoint evaluates on a test task of the same env.
  eval::EvalJobConfig ec;
  ec.checkpoint = r.best_checkpoint;
  ec.device = "cpu";
  ec.options.episodes = 4;
  ec.tasks = {"lbf/17x17-8p-10f"};
  ASSERT_OK_AND_ASSIGN(eval::EvalReport report, eval::EvaluateCheckpoint(ec));
  ASSERT_EQ(report.tasks.size(), 1u);
  EXPECT_EQ(report.tasks[0].episodes, 4);
  // Default training tasks come from the checkpoint.
  ec.tasks.clear();
  ASSERT_OK_AND_ASSIGN(eval::EvalReport own, eval::EvaluateCheckpoint(ec));
  EXPECT_EQ(own.tasks[0].task, "lbf/8x8-2p-2f");
  EXPECT_NEAR(own.tasks[0].reference_return, 1.0, 1e-12);
  // Bad input: unknown env, a task of another env, no datasets for the sampler.
  TrainJobConfig bad = cfg;
  bad.env = "mujoco";
  bad.train_tasks.clear();
  EXPECT_FALSE(RunTraining(bad, nullptr, StopToken(), run).ok());
  bad = cfg;
  bad.train_tasks = {"smax/3m"};
  EXPECT_FALSE(RunTraining(bad, nullptr, StopToken(), run).ok());
  // A non-positive normaliser is refused before any update, naming the task.
  bad = cfg;
  bad.out_dir = dir + "/negative_reference";
  bad.reference_returns = {{"lbf/8x8-2p-2f", -1.0}};
  EXPECT_THAT(
      RunTraining(bad, nullptr, StopToken(), run).status(),
      ::mtmarl::testing::StatusIs(absl::StatusCode::kInvalidArgument,
                                  ::testing::HasSubstr("lbf/8x8-2p-2f")));
  EXPECT_FALSE(std::filesystem::exists(bad.out_dir + "/" +
                                       checkpoint::kLatestCheckpoint));
  bad = cfg;
  bad.out_dir = dir + "/other";
  EXPECT_THAT(
      RunTraining(bad, nullptr, StopToken(), RunOptions()).status(),
      ::mtmarl::testing::StatusIs(absl::StatusCode::kInvalidArgument,
                                  ::testing::HasSubstr("dataset_dirs")));
}

// LBF's grid observation trains like any task: a dataset collected on the
// "-grid" twin, the sampler and the model on the grid family layout (3
// channels of (2 fov + 1)^2 = 75 features), checkpoint meta naming the grid
// tasks, and evaluation on a held-out grid task. A vector task is refused by
// that model, and a mix of variants is refused before training.
TEST(RunTrainingTest, GridObservationTasksTrainAndEvaluate) {
  ASSERT_OK_AND_ASSIGN(std::string dir, MakeTempDir("run_training_grid"));
  data::CollectConfig cc;
  cc.task = "lbf/8x8-2p-2f-grid";
  cc.out_dir = dir + "/dataset";
  cc.rollouts = 2;
  cc.episodes_per_rollout = 2;
  cc.reference_episodes = 4;
  cc.show_progress = false;
  ASSERT_OK(data::CollectDataset(cc).status());

  TrainJobConfig cfg = TinyLbfJob("lbf/8x8-2p-2f-grid", dir + "/train");
  cfg.dataset_dirs = {cc.out_dir};
  cfg.algorithm.kind = algos::AlgorithmKind::kBc;
  cfg.train.updates = 2;
  cfg.train.seq_len = 5;
  cfg.train.eval_episodes = 2;
  ASSERT_OK_AND_ASSIGN(model::ModelConfig m, TrainedModelConfig(cfg));
  EXPECT_EQ(m.obs_width, 3 * 5 * 5);
  ASSERT_OK_AND_ASSIGN(TrainResult r, RunTraining(cfg, nullptr, StopToken()));
  EXPECT_EQ(r.steps, 2);
  ASSERT_OK_AND_ASSIGN(checkpoint::CheckpointInfo info,
                       checkpoint::ReadCheckpointInfo(r.best_checkpoint));
  const nlohmann::json& names = info.meta[checkpoint::kMetaLayoutTasks];
  ASSERT_EQ(names.size(), 9u);
  for (const auto& n : names) {
    EXPECT_TRUE(absl::EndsWith(n.get<std::string>(), "-grid")) << n;
  }

  eval::EvalJobConfig ec;
  ec.checkpoint = r.best_checkpoint;
  ec.device = "cpu";
  ec.options.episodes = 2;
  ec.tasks = {"lbf/12x12-4p-5f-grid"};
  ASSERT_OK_AND_ASSIGN(eval::EvalReport report, eval::EvaluateCheckpoint(ec));
  ASSERT_EQ(report.tasks.size(), 1u);
  EXPECT_EQ(report.tasks[0].episodes, 2);
  ec.tasks = {"lbf/12x12-4p-5f"};
  EXPECT_THAT(eval::EvaluateCheckpoint(ec).status(),
              ::mtmarl::testing::StatusIs(absl::StatusCode::kInvalidArgument,
                                          ::testing::HasSubstr("variant")));

  TrainJobConfig mixed = cfg;
  mixed.train_tasks = {"lbf/8x8-2p-2f-grid", "lbf/10x10-3p-3f"};
  EXPECT_THAT(TrainedModelConfig(mixed).status(),
              ::mtmarl::testing::StatusIs(absl::StatusCode::kInvalidArgument,
                                          ::testing::HasSubstr("variant")));
}

// The default training job is the paper's network: no agent ids, so on RWARE
// the trained observation width is Jumanji's 66 features and embed 64 gives
// the paper's 116,582 parameters. Ids (the switch) add N_max = 32 columns:
// width 98, 65 parameters per id at embed 64.
TEST(RunTrainingTest, DefaultIsThePapersParameterCountAtTheTrainedWidth) {
  TrainJobConfig cfg;
  cfg.env = "rware";
  cfg.model.embed_dim = 64;
  ASSERT_OK_AND_ASSIGN(model::ModelConfig m, TrainedModelConfig(cfg));
  EXPECT_EQ(m.obs_width, 66);
  EXPECT_EQ(m.num_actions, 5);
  EXPECT_EQ(m.q_head, model::QHeadKind::kHlGauss);
  EXPECT_EQ(m.value_min, -20);
  EXPECT_EQ(m.value_max, 20);
  model::SableNet net(m);
  EXPECT_EQ(net->NumParameters(), 116582);

  cfg.with_agent_id = true;
  ASSERT_OK_AND_ASSIGN(model::ModelConfig with_ids, TrainedModelConfig(cfg));
  EXPECT_EQ(with_ids.obs_width, 98);
  model::SableNet net_ids(with_ids);
  EXPECT_EQ(net_ids->NumParameters(), 116582 + 32 * 65);

  // The job-file default agrees (a job file without the key trains no ids).
  ASSERT_OK_AND_ASSIGN(
      TrainJobConfig parsed,
      TrainJobConfigFromJson({{"env", "rware"}, {"out_dir", "/tmp/x"}}));
  EXPECT_FALSE(parsed.with_agent_id);
}

}  // namespace
}  // namespace mtmarl::train

// Resume with the real dataset sampler (models issue, requirement 4): a
// small LBF dataset collected with data::CollectDataset, then RunTraining
// with its default source (data::Sampler, shuffled agents) and periodic
// evaluation (the batched evaluator): N updates straight give bit-identical
// weights (CPU) to k updates + a fresh RunTraining that resumes from the
// checkpoint + N - k updates, for every algorithm. Lives with the evaluator
// because the pipeline ends in it (best-checkpoint evaluation).
#include <gtest/gtest.h>
#include <torch/torch.h>

#include "common/file_util.h"
#include "common/status_matchers.h"
#include "worker/checkpoint/checkpoint.h"
#include "worker/data/collect.h"
#include "worker/data/obs_standardise.h"
#include "worker/eval/evaluator.h"
#include "worker/model/sable.h"
#include "worker/train/run_training.h"
#include "worker/train/trainer.h"

namespace mtmarl::train {
namespace {

class SamplerResumeTest
    : public ::testing::TestWithParam<algos::AlgorithmKind> {
 protected:
  static void SetUpTestSuite() {
    auto dir = MakeTempDir("train_resume_sampler_test");
    ASSERT_TRUE(dir.ok()) << dir.status();
    root_ = new std::string(*dir);
    data::CollectConfig cc;
    cc.task = "lbf/8x8-2p-2f";
    cc.out_dir = *root_ + "/data";
    cc.seed = 11;
    cc.rollouts = 3;
    cc.episodes_per_rollout = 2;
    cc.reference_episodes = 2;
    cc.show_progress = false;
    auto summary = data::CollectDataset(cc);
    ASSERT_TRUE(summary.ok()) << summary.status();
  }
  static void TearDownTestSuite() {
    (void)RemoveAll(*root_);
    delete root_;
  }
  static std::string* root_;
};
std::string* SamplerResumeTest::root_ = nullptr;

TrainJobConfig Job(algos::AlgorithmKind kind, const std::string& out_dir,
                   const std::string& data_dir, int64_t updates) {
  TrainJobConfig cfg;
  cfg.env = "lbf";
  cfg.train_tasks = {"lbf/8x8-2p-2f"};
  cfg.dataset_dirs = {data_dir};
  cfg.algorithm.kind = kind;
  cfg.model.embed_dim = 16;
  cfg.model.heads = 2;
  cfg.model.hl_gauss_bins = 11;
  if (kind == algos::AlgorithmKind::kBc) {
    cfg.model.q_head = model::QHeadKind::kNone;
  }
  cfg.train.updates = updates;
  cfg.train.batch_size = 4;
  cfg.train.seq_len = 5;
  cfg.train.eval_every = 2;
  cfg.train.eval_episodes = 2;
  cfg.train.checkpoint_every = 0;
  cfg.train.seed = 5;
  cfg.train.device = "cpu";
  cfg.out_dir = out_dir;
  return cfg;
}

void ExpectSameWeights(model::SableNetImpl& a, model::SableNetImpl& b) {
  auto pa = a.named_parameters(), pb = b.named_parameters();
  ASSERT_EQ(pa.size(), pb.size());
  for (const auto& item : pa) {
    ASSERT_TRUE(pb.contains(item.key()));
    EXPECT_TRUE(torch::equal(item.value(), pb[item.key()]))
        << "parameter " << item.key() << " differs";
  }
}

// In both execution modes: the LBF family pads to 8 agents and this task has
// 2, so packed execution really drops pads.
TEST_P(SamplerResumeTest, ResumeIsBitIdentical) {
  for (const char* mode : {"packed", "padded"}) {
    SCOPED_TRACE(mode);
    const algos::AlgorithmKind kind = GetParam();
    const std::string data_dir = *root_ + "/data";
    const std::string tag =
        std::string(algos::AlgorithmName(kind)) + "-" + mode;
    // k is a multiple of eval_every: a run also evaluates when it ends, so
    // stopping at another step adds an evaluation (and may move the best
    // checkpoint) without changing the weights.
    const int64_t n = 6, k = 4;

    TrainJobConfig straight =
        Job(kind, *root_ + "/straight-" + tag, data_dir, n);
    straight.train.execution = mode;
    ASSERT_OK_AND_ASSIGN(TrainResult s,
                         RunTraining(straight, nullptr, StopToken()));
    EXPECT_EQ(s.steps, n);

    TrainJobConfig first = Job(kind, *root_ + "/resumed-" + tag, data_dir, k);
    first.train.execution = mode;
    ASSERT_OK_AND_ASSIGN(TrainResult f,
                         RunTraining(first, nullptr, StopToken()));
    EXPECT_EQ(f.steps, k);
    ASSERT_OK_AND_ASSIGN(auto at_k, checkpoint::LoadModelFromCheckpoint(
                                        f.last_checkpoint, "cpu", nullptr));
    TrainJobConfig rest = first;
    rest.train.updates = n;
    ASSERT_OK_AND_ASSIGN(TrainResult r,
                         RunTraining(rest, nullptr, StopToken()));
    EXPECT_EQ(r.steps, n);

    checkpoint::CheckpointInfo si, ri;
    ASSERT_OK_AND_ASSIGN(auto ws, checkpoint::LoadModelFromCheckpoint(
                                      s.last_checkpoint, "cpu", &si));
    ASSERT_OK_AND_ASSIGN(auto wr, checkpoint::LoadModelFromCheckpoint(
                                      r.last_checkpoint, "cpu", &ri));
    EXPECT_EQ(si.step, n);
    EXPECT_EQ(ri.step, n);
    ExpectSameWeights(*ws, *wr);
    EXPECT_EQ(s.best_step, r.best_step);
    EXPECT_EQ(s.best_score, r.best_score);
    // The updates after the resume did change the weights (the comparison
    // above is not between two untouched copies).
    bool changed = false;
    auto pk = at_k->named_parameters();
    for (const auto& item : wr->named_parameters()) {
      if (!torch::equal(item.value(), pk[item.key()])) changed = true;
    }
    EXPECT_TRUE(changed);
  }
}

// standardise_obs: the training datasets' z-scores are stored in the
// checkpoint and EvaluateCheckpoint applies them; without the switch there
// are none.
TEST_F(SamplerResumeTest, ObsStandardisationIsStoredAndAppliedAtEvaluation) {
  for (bool on : {false, true}) {
    TrainJobConfig cfg =
        Job(algos::AlgorithmKind::kBc, *root_ + "/std" + std::to_string(on),
            *root_ + "/data", 2);
    cfg.standardise_obs = on;
    ASSERT_OK_AND_ASSIGN(TrainResult r, RunTraining(cfg, nullptr, StopToken()));
    ASSERT_OK_AND_ASSIGN(checkpoint::CheckpointInfo info,
                         checkpoint::ReadCheckpointInfo(r.last_checkpoint));
    EXPECT_EQ(info.meta.contains(checkpoint::kMetaObsStandardisation), on);
    if (on) {
      ASSERT_OK_AND_ASSIGN(data::ObsStandardisation st,
                           data::ObsStandardisation::FromJson(
                               info.meta[checkpoint::kMetaObsStandardisation],
                               info.model.obs_width));
      // LBF's features vary: not the identity.
      bool moved = false;
      for (int f = 0; f < st.width(); ++f)
        moved |= st.mean[f] != 0.f || st.stddev[f] != 1.f;
      EXPECT_TRUE(moved);
    }
    eval::EvalJobConfig ec;
    ec.checkpoint = r.last_checkpoint;
    ec.device = "cpu";
    ec.options.episodes = 2;
    ASSERT_OK_AND_ASSIGN(eval::EvalReport rep, eval::EvaluateCheckpoint(ec));
    ASSERT_EQ(rep.tasks.size(), 1u);
    EXPECT_EQ(rep.tasks[0].obs_standardised, on);
  }
}

INSTANTIATE_TEST_SUITE_P(Algorithms, SamplerResumeTest,
                         ::testing::Values(algos::AlgorithmKind::kOryx,
                                           algos::AlgorithmKind::kCql,
                                           algos::AlgorithmKind::kBc),
                         [](const auto& info) {
                           return std::string(algos::AlgorithmName(info.param));
                         });

}  // namespace
}  // namespace mtmarl::train

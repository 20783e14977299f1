// Trainer: resume is bit-identical, checkpoints are atomic and validated,
// NaN stops training and keeps the last good checkpoint, periodic evaluation
// selects the best checkpoint, metrics reach the callback, configs parse.
#include "worker/train/trainer.h"

#include <gtest/gtest.h>
#include <torch/torch.h>

#include <filesystem>
#include <map>
#include <tuple>

#include "common/file_util.h"
#include "common/status_matchers.h"
#include "jobspec/yaml_json.h"
#include "worker/checkpoint/checkpoint.h"
#include "worker/model/sable.h"
#include "worker/train/toy_source.h"

namespace mtmarl::train {
namespace {

using ::mtmarl::testing::StatusIs;
using ::testing::HasSubstr;

TrainerOptions ToyOptions(algos::AlgorithmKind kind, const std::string& dir,
                          int pads = 1) {
  TrainerOptions o;
  o.model.obs_width = 2 + pads;
  o.model.num_actions = 2;
  o.model.embed_dim = 16;
  o.model.heads = 2;
  o.model.q_head = kind == algos::AlgorithmKind::kBc
                       ? model::QHeadKind::kNone
                       : model::QHeadKind::kHlGauss;
  o.model.hl_gauss_bins = 11;
  o.model.value_min = -1;
  o.model.value_max = 1;
  o.algorithm.kind = kind;
  o.train.updates = 6;
  o.train.batch_size = 8;
  o.train.seq_len = 3;
  o.train.eval_every = 0;
  o.train.checkpoint_every = 0;
  o.train.log_every = 1;
  o.train.device = "cpu";
  o.train.seed = 3;
  o.out_dir = dir;
  o.meta = {{"note", "test"}};
  return o;
}

std::string TempDir() {
  auto d = MakeTempDir("trainer_test");
  EXPECT_TRUE(d.ok());
  return *d;
}

void ExpectSameModule(torch::nn::Module& a, torch::nn::Module& b) {
  auto pa = a.named_parameters();
  auto pb = b.named_parameters();
  ASSERT_EQ(pa.size(), pb.size());
  for (const auto& p : pa) {
    EXPECT_TRUE(torch::equal(p.value(), pb[p.key()])) << p.key();
  }
}

class ResumeTest : public ::testing::TestWithParam<
                       std::tuple<algos::AlgorithmKind, const char*>> {};

// N updates straight == k updates + checkpoint + fresh process state + resume
// + N - k updates, bit for bit (CPU), in both execution modes (the toy has a
// pad slot, which packed execution drops).
TEST_P(ResumeTest, ResumeIsBitIdentical) {
  const std::string dir = TempDir();
  const int n = 6, k = 3;
  TrainerOptions opts = ToyOptions(std::get<0>(GetParam()), dir);
  opts.train.execution = std::get<1>(GetParam());
  opts.train.updates = n;
  opts.algorithm.permutation = algos::PermutationMode::kAllSlots;
  CoordinationToySource src_a(CoordinationToySource::Behaviour::kRandom, 8, 3,
                              9, 1);
  ASSERT_OK_AND_ASSIGN(auto straight, Trainer::Create(opts, &src_a));
  ASSERT_OK_AND_ASSIGN(TrainResult ra,
                       straight->Run(StopToken(), nullptr, nullptr));
  EXPECT_EQ(ra.steps, n);

  CoordinationToySource src_b(CoordinationToySource::Behaviour::kRandom, 8, 3,
                              9, 1);
  ASSERT_OK_AND_ASSIGN(auto first, Trainer::Create(opts, &src_b));
  for (int i = 0; i < k; ++i) ASSERT_OK(first->Step());
  const std::string ckpt = dir + "/mid.pt";
  ASSERT_OK(first->SaveCheckpoint(ckpt));
  first.reset();

  // A differently seeded source and trainer: everything must come from the
  // file.
  CoordinationToySource src_c(CoordinationToySource::Behaviour::kRandom, 8, 3,
                              1234, 1);
  TrainerOptions other = opts;
  other.train.seed = 77;
  ASSERT_OK_AND_ASSIGN(auto resumed, Trainer::Create(other, &src_c));
  ASSERT_OK(resumed->LoadCheckpoint(ckpt));
  EXPECT_EQ(resumed->step(), k);
  ASSERT_OK_AND_ASSIGN(TrainResult rc,
                       resumed->Run(StopToken(), nullptr, nullptr));
  EXPECT_EQ(rc.steps, n);
  ExpectSameModule(straight->model(), resumed->model());
  if (straight->target() != nullptr) {
    ExpectSameModule(*straight->target(), *resumed->target());
  }
  // And training did change the weights (the comparison is not vacuous).
  CoordinationToySource src_d(CoordinationToySource::Behaviour::kRandom, 8, 3,
                              9, 1);
  ASSERT_OK_AND_ASSIGN(auto fresh, Trainer::Create(opts, &src_d));
  EXPECT_FALSE(torch::equal(fresh->model().obs_proj->weight,
                            straight->model().obs_proj->weight));
}

INSTANTIATE_TEST_SUITE_P(
    Algorithms, ResumeTest,
    ::testing::Combine(::testing::Values(algos::AlgorithmKind::kOryx,
                                         algos::AlgorithmKind::kCql,
                                         algos::AlgorithmKind::kBc),
                       ::testing::Values("packed", "padded")),
    [](const auto& info) {
      return std::string(algos::AlgorithmName(std::get<0>(info.param))) + "_" +
             std::get<1>(info.param);
    });

// The first update's loss and gradient norm (before any weight moves) agree
// between packed and padded execution, and packing is the default.
TEST(TrainerTest, PackedAndPaddedUpdatesAgree) {
  EXPECT_TRUE(UsesPackedExecution(TrainConfig(), false));
  EXPECT_FALSE(UsesPackedExecution(TrainConfig(), true));
  for (algos::AlgorithmKind kind :
       {algos::AlgorithmKind::kOryx, algos::AlgorithmKind::kCql,
        algos::AlgorithmKind::kBc}) {
    std::map<std::string, Metrics> got;
    for (const char* mode : {"packed", "padded"}) {
      TrainerOptions opts = ToyOptions(kind, "", /*pads=*/3);
      opts.algorithm.permutation = algos::PermutationMode::kAllSlots;
      opts.train.execution = mode;
      CoordinationToySource src(CoordinationToySource::Behaviour::kRandom, 8, 3,
                                9, 3);
      ASSERT_OK_AND_ASSIGN(auto trainer, Trainer::Create(opts, &src));
      ASSERT_OK(trainer->Step(&got[mode]));
    }
    ASSERT_EQ(got["packed"].size(), got["padded"].size());
    for (size_t i = 0; i < got["padded"].size(); ++i) {
      const auto& [key, want] = got["padded"][i];
      EXPECT_EQ(got["packed"][i].first, key);
      EXPECT_NEAR(got["packed"][i].second, want,
                  1e-5 * std::max(1.0, std::abs(want)))
          << algos::AlgorithmName(kind) << " " << key;
    }
  }
}

TEST(TrainerTest, NanStopsWithClearErrorAndKeepsLastGoodCheckpoint) {
  const std::string dir = TempDir();
  TrainerOptions opts = ToyOptions(algos::AlgorithmKind::kOryx, dir);
  opts.train.updates = 10;
  opts.train.checkpoint_every = 1;
  CoordinationToySource src(CoordinationToySource::Behaviour::kRandom, 8, 3, 1,
                            1);
  src.set_nan_after(4);
  ASSERT_OK_AND_ASSIGN(auto trainer, Trainer::Create(opts, &src));
  auto result = trainer->Run(StopToken(), nullptr, nullptr);
  EXPECT_THAT(result.status(), StatusIs(absl::StatusCode::kFailedPrecondition,
                                        HasSubstr("non-finite")));
  EXPECT_THAT(result.status().message(), HasSubstr("update 5"));
  EXPECT_THAT(result.status().message(), HasSubstr("checkpoint.pt"));
  ASSERT_OK_AND_ASSIGN(checkpoint::CheckpointInfo info,
                       checkpoint::ReadCheckpointInfo(dir + "/checkpoint.pt"));
  EXPECT_EQ(info.step, 4);
  // The model was not touched by the bad update.
  ASSERT_OK_AND_ASSIGN(
      auto loaded, checkpoint::LoadModelFromCheckpoint(dir + "/checkpoint.pt",
                                                       "cpu", nullptr));
  EXPECT_TRUE(torch::equal(loaded->obs_proj->weight,
                           trainer->model().obs_proj->weight));
  EXPECT_FALSE(
      torch::isnan(trainer->model().obs_proj->weight).any().item<bool>());
}

TEST(TrainerTest, CheckpointFromAnotherArchitectureNamesTensorAndShape) {
  const std::string dir = TempDir();
  TrainerOptions small = ToyOptions(algos::AlgorithmKind::kOryx, dir);
  CoordinationToySource src(CoordinationToySource::Behaviour::kRandom, 8, 3, 1,
                            1);
  ASSERT_OK_AND_ASSIGN(auto a, Trainer::Create(small, &src));
  ASSERT_OK(a->SaveCheckpoint(dir + "/small.pt"));
  TrainerOptions wide = small;
  wide.model.embed_dim = 32;
  ASSERT_OK_AND_ASSIGN(auto b, Trainer::Create(wide, &src));
  absl::Status s = b->LoadCheckpoint(dir + "/small.pt");
  EXPECT_THAT(s, StatusIs(absl::StatusCode::kInvalidArgument,
                          HasSubstr("has shape [")));
  EXPECT_THAT(s.message(), HasSubstr("'model/"));
  // Another env layout (obs width) is caught the same way.
  TrainerOptions other_env = small;
  other_env.model.obs_width = 7;
  ASSERT_OK_AND_ASSIGN(auto c, Trainer::Create(other_env, &src));
  EXPECT_THAT(
      c->LoadCheckpoint(dir + "/small.pt"),
      StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("'model/obs_")));
  // A BC trainer refuses an Oryx checkpoint; garbage is not a checkpoint.
  TrainerOptions bc = small;
  bc.algorithm.kind = algos::AlgorithmKind::kBc;
  ASSERT_OK_AND_ASSIGN(auto d, Trainer::Create(bc, &src));
  EXPECT_THAT(d->LoadCheckpoint(dir + "/small.pt"),
              StatusIs(absl::StatusCode::kInvalidArgument,
                       HasSubstr("trained with oryx")));
  ASSERT_OK(WriteFileAtomic(dir + "/junk.pt", "not a checkpoint"));
  EXPECT_FALSE(checkpoint::ReadCheckpointInfo(dir + "/junk.pt").ok());
  EXPECT_FALSE(checkpoint::ReadCheckpointInfo(dir + "/missing.pt").ok());
}

TEST(TrainerTest, EvaluationSelectsBestCheckpointAndMetricsFlow) {
  const std::string dir = TempDir();
  TrainerOptions opts = ToyOptions(algos::AlgorithmKind::kCql, dir);
  opts.train.updates = 8;
  opts.train.eval_every = 2;
  opts.train.log_every = 4;
  CoordinationToySource src(CoordinationToySource::Behaviour::kRandom, 8, 3, 1,
                            1);
  ASSERT_OK_AND_ASSIGN(auto trainer, Trainer::Create(opts, &src));
  std::vector<int64_t> logged;
  std::vector<std::string> keys;
  auto on_metrics = [&](int64_t step, const Metrics& m) {
    logged.push_back(step);
    for (const auto& [k, v] : m) keys.push_back(k);
  };
  auto eval = [](model::SableNetImpl&, int64_t step,
                 Metrics* m) -> absl::StatusOr<double> {
    m->emplace_back("eval/return", 1.0);
    return -std::abs(static_cast<double>(step) - 4.0);  // best at step 4
  };
  ASSERT_OK_AND_ASSIGN(TrainResult r,
                       trainer->Run(StopToken(), on_metrics, eval));
  EXPECT_EQ(r.best_step, 4);
  ASSERT_OK_AND_ASSIGN(checkpoint::CheckpointInfo best,
                       checkpoint::ReadCheckpointInfo(r.best_checkpoint));
  EXPECT_EQ(best.step, 4);
  EXPECT_EQ(best.meta["note"], "test");
  ASSERT_OK_AND_ASSIGN(checkpoint::CheckpointInfo last,
                       checkpoint::ReadCheckpointInfo(r.last_checkpoint));
  EXPECT_EQ(last.step, 8);
  for (const char* k :
       {"loss", "grad_norm", "critic_loss", "cql_term", "q_mean",
        "updates_per_s", "eval/return", "eval/score"}) {
    EXPECT_NE(std::find(keys.begin(), keys.end(), k), keys.end()) << k;
  }
  // No temp files left behind by the atomic writes.
  for (const auto& e : std::filesystem::directory_iterator(dir)) {
    EXPECT_EQ(e.path().extension(), ".pt") << e.path();
  }
}

TEST(TrainerTest, StopTokenEndsEarlyWithCheckpoint) {
  const std::string dir = TempDir();
  TrainerOptions opts = ToyOptions(algos::AlgorithmKind::kBc, dir);
  opts.train.updates = 1000;
  CoordinationToySource src(CoordinationToySource::Behaviour::kCopy, 8, 3, 1,
                            1);
  ASSERT_OK_AND_ASSIGN(auto trainer, Trainer::Create(opts, &src));
  StopToken stop;
  auto on_metrics = [&](int64_t step, const Metrics&) {
    if (step == 3) stop.RequestStop();
  };
  ASSERT_OK_AND_ASSIGN(TrainResult r, trainer->Run(stop, on_metrics, nullptr));
  EXPECT_TRUE(r.stopped);
  EXPECT_EQ(r.steps, 3);
  ASSERT_OK_AND_ASSIGN(checkpoint::CheckpointInfo info,
                       checkpoint::ReadCheckpointInfo(r.last_checkpoint));
  EXPECT_EQ(info.step, 3);
}

TEST(TrainerTest, BadConfigsAreRejected) {
  TrainerOptions opts = ToyOptions(algos::AlgorithmKind::kOryx, "");
  opts.model.q_head = model::QHeadKind::kNone;  // Oryx needs a Q head
  EXPECT_FALSE(Trainer::Create(opts, nullptr).ok());
  opts = ToyOptions(algos::AlgorithmKind::kOryx, "");
  opts.train.device = "tpu";
  EXPECT_FALSE(Trainer::Create(opts, nullptr).ok());
  if (!torch::cuda::is_available()) {
    opts.train.device = "cuda";
    EXPECT_THAT(Trainer::Create(opts, nullptr).status(),
                StatusIs(absl::StatusCode::kUnavailable));
  }
  // The job file (jobspec/train_config.h; more in jobspec_test): the sweep
  // file's names, one parser.
  auto job =
      jobspec::YamlTextToJson("env: lbf\nout_dir: /tmp/x\nalgorithm: ppo\n");
  ASSERT_TRUE(job.ok());
  EXPECT_THAT(TrainJobConfigFromJson(*job).status(),
              StatusIs(absl::StatusCode::kInvalidArgument,
                       HasSubstr("unknown algorithm 'ppo'")));
  auto typo = jobspec::YamlTextToJson(
      "env: lbf\nout_dir: /tmp/x\ntrain: {update: 5}\n");
  EXPECT_THAT(TrainJobConfigFromJson(*typo).status(),
              StatusIs(absl::StatusCode::kInvalidArgument,
                       HasSubstr("train.update: unknown key")));
  auto good = jobspec::YamlTextToJson(
      "env: rware\nout_dir: /tmp/x\nalgorithm: cql\n"
      "model: {embed_dim: 128, q_head: scalar}\n"
      "train: {updates: 10, device: cpu, cql_alpha: 5}\n"
      "train_tasks: [rware/tiny-2ag]\n");
  ASSERT_TRUE(good.ok());
  ASSERT_OK_AND_ASSIGN(TrainJobConfig cfg, TrainJobConfigFromJson(*good));
  EXPECT_EQ(cfg.algorithm.kind, algos::AlgorithmKind::kCql);
  EXPECT_EQ(cfg.algorithm.cql_alpha, 5);
  EXPECT_EQ(cfg.model.embed_dim, 128);
  EXPECT_EQ(cfg.model.q_head, model::QHeadKind::kScalar);
  EXPECT_EQ(cfg.train.updates, 10);
  EXPECT_EQ(cfg.train.device, "cpu");
  EXPECT_EQ(cfg.train.lr, 1e-3);  // paper default kept
  ASSERT_OK_AND_ASSIGN(TrainJobConfig round,
                       TrainJobConfigFromJson(TrainJobConfigToJson(cfg)));
  EXPECT_EQ(round.train_tasks, cfg.train_tasks);
  EXPECT_EQ(round.model.q_head, model::QHeadKind::kScalar);
  EXPECT_EQ(round.algorithm.cql_alpha, 5);
}

}  // namespace
}  // namespace mtmarl::train

// The checkpoint format stays readable and byte-stable: a file written by an
// earlier build (testdata/, written before the format moved out of the
// trainer) loads, resumes, and is written again with the same keys, in the
// same order, with the same tensors. The reader validates on its own.
#include "worker/checkpoint/checkpoint.h"

#include <gtest/gtest.h>
#include <torch/torch.h>

#include <cstdlib>
#include <string>

#include "common/file_util.h"
#include "common/status_matchers.h"
#include "worker/model/sable.h"
#include "worker/train/toy_source.h"
#include "worker/train/trainer.h"

namespace mtmarl::checkpoint {
namespace {

using ::mtmarl::testing::StatusIs;
using ::testing::HasSubstr;
using train::CoordinationToySource;
using train::EvalFunction;
using train::Metrics;
using train::StopToken;
using train::Trainer;
using train::TrainerOptions;
using train::TrainResult;

// The run that wrote testdata/toy_oryx_v1.pt: 2 updates of MT Oryx on the toy
// source, evaluated after each (the best is update 2).
TrainerOptions GoldenOptions(const std::string& dir) {
  TrainerOptions o;
  o.model.obs_width = 3;
  o.model.num_actions = 2;
  o.model.embed_dim = 8;
  o.model.heads = 2;
  o.model.q_head = model::QHeadKind::kHlGauss;
  o.model.hl_gauss_bins = 5;
  o.model.value_min = -1;
  o.model.value_max = 1;
  o.algorithm.kind = algos::AlgorithmKind::kOryx;
  o.train.updates = 2;
  o.train.batch_size = 4;
  o.train.seq_len = 2;
  o.train.eval_every = 1;
  o.train.checkpoint_every = 0;
  o.train.log_every = 1;
  o.train.device = "cpu";
  o.train.seed = 11;
  o.out_dir = dir;
  o.meta = {{"note", "golden"}, {"provenance", {{"device", "cpu"}}}};
  return o;
}

CoordinationToySource GoldenSource() {
  return CoordinationToySource(CoordinationToySource::Behaviour::kRandom, 4, 2,
                               13, 1);
}

std::string GoldenPath() {
  const char* src = std::getenv("MTMARL_SOURCE_DIR");
  return std::string(src != nullptr ? src : ".") +
         "/worker/checkpoint/testdata/toy_oryx_v1.pt";
}

EvalFunction RisingScore() {
  return [](model::SableNetImpl&, int64_t step, Metrics*) {
    return absl::StatusOr<double>(static_cast<double>(step));
  };
}

// MTMARL_WRITE_CHECKPOINT_GOLDEN=1 rewrites the golden file (only when the
// format changes on purpose; bump kFormatTag then).
TEST(CheckpointFormatTest, WriteGoldenWhenAsked) {
  if (std::getenv("MTMARL_WRITE_CHECKPOINT_GOLDEN") == nullptr) GTEST_SKIP();
  ASSERT_OK_AND_ASSIGN(std::string dir, MakeTempDir("ckpt_golden"));
  CoordinationToySource src = GoldenSource();
  ASSERT_OK_AND_ASSIGN(auto trainer, Trainer::Create(GoldenOptions(dir), &src));
  ASSERT_OK_AND_ASSIGN(TrainResult r,
                       trainer->Run(StopToken(), nullptr, RisingScore()));
  ASSERT_EQ(r.best_step, 2);
  ASSERT_OK_AND_ASSIGN(std::string bytes, ReadFile(r.last_checkpoint));
  ASSERT_OK(WriteFileAtomic(GoldenPath(), bytes));
}

TEST(CheckpointFormatTest, GoldenFileLoadsAndIsWrittenBackTheSame) {
  ASSERT_OK_AND_ASSIGN(std::string golden, ReadFile(GoldenPath()));
  ASSERT_OK_AND_ASSIGN(CheckpointInfo info, ReadCheckpointInfo(GoldenPath()));
  EXPECT_EQ(info.step, 2);
  EXPECT_EQ(info.best_step, 2);
  EXPECT_EQ(info.best_score, 2.0);
  EXPECT_EQ(info.algorithm.kind, algos::AlgorithmKind::kOryx);
  EXPECT_EQ(info.model.embed_dim, 8);
  EXPECT_EQ(info.meta["note"], "golden");

  ASSERT_OK_AND_ASSIGN(std::string dir, MakeTempDir("ckpt_golden"));
  CoordinationToySource src = GoldenSource();
  ASSERT_OK_AND_ASSIGN(auto trainer, Trainer::Create(GoldenOptions(dir), &src));
  ASSERT_OK(trainer->LoadCheckpoint(GoldenPath()));
  EXPECT_EQ(trainer->step(), 2);
  ASSERT_OK_AND_ASSIGN(auto net,
                       LoadModelFromCheckpoint(GoldenPath(), "cpu", nullptr));
  EXPECT_TRUE(
      torch::equal(net->obs_proj->weight, trainer->model().obs_proj->weight));

  const std::string again = dir + "/again.pt";
  ASSERT_OK(trainer->SaveCheckpoint(again));
  ASSERT_OK_AND_ASSIGN(std::string written, ReadFile(again));
  // Key by key first, so a difference names its key.
  auto load = [](const std::string& bytes) {
    std::vector<char> data(bytes.begin(), bytes.end());
    return c10::impl::toTypedDict<std::string, at::Tensor>(
        torch::pickle_load(data).toGenericDict());
  };
  auto a = load(golden), b = load(written);
  ASSERT_EQ(a.size(), b.size());
  auto ia = a.begin(), ib = b.begin();
  bool same_meta = true;
  for (; ia != a.end(); ++ia, ++ib) {
    ASSERT_EQ(ia->key(), ib->key());
    if (ia->key() == "meta") {
      same_meta = torch::equal(ia->value(), ib->value());
      continue;
    }
    EXPECT_EQ(ia->value().dtype(), ib->value().dtype()) << ia->key();
    EXPECT_TRUE(torch::equal(ia->value(), ib->value())) << ia->key();
  }
  // The configs' JSON may gain keys as the configs grow; while it has not,
  // the whole file is the same, byte for byte.
  if (same_meta) {
    EXPECT_EQ(golden, written);
  }

  // And the run resumes from it.
  TrainerOptions longer = GoldenOptions(dir);
  longer.train.updates = 4;
  CoordinationToySource src2 = GoldenSource();
  ASSERT_OK_AND_ASSIGN(auto resumed, Trainer::Create(longer, &src2));
  ASSERT_OK(resumed->LoadCheckpoint(GoldenPath()));
  ASSERT_OK_AND_ASSIGN(TrainResult r,
                       resumed->Run(StopToken(), nullptr, RisingScore()));
  EXPECT_EQ(r.steps, 4);
  EXPECT_EQ(r.best_step, 4);
}

TEST(CheckpointReaderTest, RejectsWhatIsNotACheckpointOrNotThisModel) {
  ASSERT_OK_AND_ASSIGN(std::string dir, MakeTempDir("ckpt_reader"));
  EXPECT_THAT(CheckpointReader::Open(dir + "/missing.pt").status(),
              StatusIs(absl::StatusCode::kNotFound));
  ASSERT_OK(WriteFileAtomic(dir + "/junk.pt", "not a checkpoint"));
  EXPECT_THAT(CheckpointReader::Open(dir + "/junk.pt").status(),
              StatusIs(absl::StatusCode::kInvalidArgument));

  ASSERT_OK_AND_ASSIGN(auto reader, CheckpointReader::Open(GoldenPath()));
  ASSERT_OK_AND_ASSIGN(ResumeState resume, reader->resume_state());
  EXPECT_EQ(resume.adam_step, 2);
  EXPECT_FALSE(resume.perm_rng.empty());
  model::ModelConfig wide = reader->info().model;
  wide.embed_dim = 16;
  model::SableNet net(wide);
  absl::Status s = reader->LoadModule("model/", *net);
  EXPECT_THAT(s, StatusIs(absl::StatusCode::kInvalidArgument,
                          HasSubstr("in the checkpoint but [")));
  model::SableNet same(reader->info().model);
  EXPECT_OK(reader->LoadModule("model/", *same));
  EXPECT_OK(reader->LoadModule("target/", *same));
  EXPECT_THAT(
      reader->LoadModule("nothing/", *same),
      StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("'nothing/")));
}

}  // namespace
}  // namespace mtmarl::checkpoint

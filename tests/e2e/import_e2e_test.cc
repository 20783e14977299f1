// End to end with an imported dataset (`dataset.import`): a tiny dataset
// from `mtdata collect`, round-tripped through a Flashbax vault
// (`mtdata export-vault`, `mtdata import-vault`), named by path in a sweep;
// `mtctl submit --dry-run` shows its digest and creates and uploads nothing,
// then the sweep trains and evaluates from it with no collect job. Real
// processes (mtctl up); label integration; < ~2 min on 2 cores.
#include <fstream>
#include <map>

#include "common/dir_archive.h"
#include "common/file_util.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "tests/e2e/e2e_util.h"

namespace mtmarl::e2e {
namespace {

using ::testing::HasSubstr;
using json = nlohmann::json;

class ImportE2eTest : public ::testing::Test {
 protected:
  void SetUp() override {
    root_ = MakeIsolatedHome("e2e-import");
    ASSERT_FALSE(root_.empty());
    data_ = root_ + "/data";
  }
  void TearDown() override {
    Ctl(data_, {"down", "--grace", "10"});
    (void)RemoveAll(root_);
  }
  RunResult Mtdata(const std::vector<std::string>& args) {
    std::vector<std::string> argv = {Bin("mtdata")};
    argv.insert(argv.end(), args.begin(), args.end());
    return RunProgram(argv, 120);
  }
  std::string root_, data_;
};

TEST_F(ImportE2eTest, SweepTrainsAndEvaluatesFromAnImportedVault) {
  // A dataset, written as a vault and imported back: the vault's dataset.
  const std::string collected = root_ + "/collected";
  const std::string vault = root_ + "/vaults/lbf/8x8-2p-2f.vlt/Mixed";
  const std::string imported = root_ + "/imported";
  RunResult r =
      Mtdata({"collect", "lbf/8x8-2p-2f", "--rollouts", "3",
              "--episodes-per-rollout", "2", "--seed", "5",
              "--reference-episodes", "8", "--quiet", "--out", collected});
  ASSERT_EQ(r.exit_code, 0) << r.out << r.err;
  r = Mtdata({"export-vault", collected, "--out", vault});
  ASSERT_EQ(r.exit_code, 0) << r.out << r.err;
  r = Mtdata({"import-vault", vault, "--env", "lbf", "--task", "8x8-2p-2f",
              "--reference-episodes", "8", "--out", imported});
  ASSERT_EQ(r.exit_code, 0) << r.out << r.err;
  // The digest the worker's packing gives this directory.
  ASSERT_TRUE(PackDir(imported, root_ + "/want.tar").ok());
  const std::string digest = Sha256OfFile(root_ + "/want.tar");
  ASSERT_EQ(digest.size(), 71u);

  const std::string sweep_file = root_ + "/sweep.yaml";
  std::ofstream(sweep_file) << R"(name: e2e-import
env: lbf
algorithms: [bc]
seeds: [0]
train_tasks: [8x8-2p-2f]
test_tasks: [12x12-4p-5f]
dataset: {import: {8x8-2p-2f: imported}}   # relative to this file
model: {embed_dim: 16, heads: 1, blocks: 1}
train: {updates: 20, batch_size: 8, seq_len: 10, eval_every: 10, eval_episodes: 2, checkpoint_every: 10}
eval: {episodes: 16, checkpoint: best, on: [train, test]}
)";

  r = Ctl(data_, {"up", "--cpu-workers", "1", "--gpu-workers", "1",
                  "--coordinator-arg=--heartbeat-ms=500",
                  "--coordinator-arg=--long-poll-ms=2000",
                  "--worker-arg=--idle-wait-ms=1000"});
  ASSERT_EQ(r.exit_code, 0) << r.err << r.out;

  // Dry run: the digest, computed here; nothing created, nothing uploaded.
  RunResult raw;
  json dry = CtlJson(data_, {"submit", sweep_file, "--dry-run"}, &raw);
  ASSERT_TRUE(dry.is_object()) << raw.err << raw.out;
  EXPECT_EQ(dry["num_import_jobs"], 1);
  EXPECT_EQ(dry["num_collect_jobs"], 0);
  ASSERT_EQ(dry["imported_datasets"].size(), 1u) << dry.dump(2);
  EXPECT_EQ(dry["imported_datasets"][0]["task"], "lbf/8x8-2p-2f");
  EXPECT_EQ(dry["imported_datasets"][0]["digest"], digest);
  EXPECT_EQ(dry["imported_datasets"][0]["source"], imported);
  EXPECT_EQ(dry["imported_datasets"][0]["uploaded"], false);
  RunResult text = Ctl(data_, {"submit", sweep_file, "--dry-run"});
  ASSERT_EQ(text.exit_code, 0) << text.err;
  EXPECT_THAT(text.out, HasSubstr(digest));
  EXPECT_THAT(text.err, HasSubstr("jobs: 1 import, 0 collect, 1 train"));
  json none = CtlJson(data_, {"jobs"});
  EXPECT_TRUE(none.is_array() && none.empty()) << none.dump();
  RunResult get =
      Ctl(data_, {"artifacts", "get", digest, "-o", root_ + "/got.tar"});
  EXPECT_NE(get.exit_code, 0) << "the dry run uploaded the dataset";

  // The real submit uploads it and trains from it.
  RunResult run = Ctl(data_, {"submit", sweep_file, "--wait"}, 240);
  ASSERT_EQ(run.exit_code, 0)
      << run.err << "\n"
      << ReadFile(data_ + "/logs/mtworker-gpu-0.log").value_or("");
  EXPECT_THAT(run.err, HasSubstr("all 3 jobs succeeded"));
  EXPECT_THAT(run.err, HasSubstr(digest));
  json jobs = CtlJson(data_, {"jobs"});
  ASSERT_TRUE(jobs.is_array()) << jobs.dump();
  std::map<std::string, int> by_kind;
  std::string import_id;
  for (const auto& j : jobs) {
    ++by_kind[j["kind"].get<std::string>()];
    EXPECT_EQ(j["state"], "SUCCEEDED") << j.dump();
    if (j["kind"] == "import") import_id = j["job"];
  }
  EXPECT_EQ(by_kind, (std::map<std::string, int>{
                         {"import", 1}, {"train", 1}, {"eval", 1}}));
  RunResult job = Ctl(data_, {"job", import_id});
  EXPECT_THAT(job.out, HasSubstr(digest));
  ASSERT_EQ(Ctl(data_, {"artifacts", "get", digest, "-o", root_ + "/got.tar"})
                .exit_code,
            0);
  EXPECT_EQ(Sha256OfFile(root_ + "/got.tar"), digest);

  // Results: one row per (eval job, task), normalised by the imported
  // dataset's reference return.
  json rows = CtlJson(data_, {"results", "--raw", "--split", "all"});
  ASSERT_TRUE(rows.is_array()) << rows.dump();
  ASSERT_EQ(rows.size(), 2u) << rows.dump(2);
  for (const auto& row : rows) {
    EXPECT_EQ(row["episodes"], 16);
    EXPECT_TRUE(row["normalized"].is_number()) << row.dump();
  }
}

}  // namespace
}  // namespace mtmarl::e2e

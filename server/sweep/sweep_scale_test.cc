// The paper's sweep files (examples/paper/) and the `scales:` override sets.
#include <filesystem>
#include <set>
#include <string>

#include "common/file_util.h"
#include "common/status_matchers.h"
#include "common/test_dirs.h"
#include "envs/coverage/coverage.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "server/sweep/sweep.h"
#include "server/sweep/task_catalog.h"

namespace mtmarl::sweep {
namespace {

using ::mtmarl::testing::StatusIs;
using ::testing::HasSubstr;

using ::mtmarl::testing::SourceDir;

constexpr char kSweep[] = R"(name: s
env: lbf
algorithms: [bc]
seeds: [0]
train_tasks: {pool: [8x8-2p-2f, 10x10-3p-3f], counts: [1, 2]}
dataset: {rollouts: 12}
train: {updates: 60000, batch_size: 480}
model: {embed_dim: 512}
scales:
  cpu: {train.updates: 300, train.batch_size: 16, model.embed_dim: [16, 32], collect.episodes_per_rollout: 4}
)";

TEST(SweepScaleTest, ScaleOverridesValuesAndAddsSections) {
  ASSERT_OK_AND_ASSIGN(const TaskCatalog* catalog, RegistryTaskCatalog());
  ASSERT_OK_AND_ASSIGN(ExpandedSweep full,
                       ParseAndExpandSweep(kSweep, "s.yaml", *catalog));
  ASSERT_OK_AND_ASSIGN(std::string scaled,
                       ApplySweepScale(kSweep, "cpu", "s.yaml"));
  EXPECT_THAT(scaled, ::testing::Not(HasSubstr("scales")));
  ASSERT_OK_AND_ASSIGN(ExpandedSweep cpu,
                       ParseAndExpandSweep(scaled, "s.yaml", *catalog));
  EXPECT_EQ(full.num_train, 2);
  EXPECT_EQ(cpu.num_train, 4);  // embed_dim became a two-value axis
  bool saw_small = false;
  for (const auto& cell : cpu.cells) {
    EXPECT_EQ(cell.params["train"]["updates"], 300) << cell.params.dump();
    EXPECT_EQ(cell.params["train"]["batch_size"], 16);
    saw_small |= cell.params["model"]["embed_dim"] == 16;
  }
  EXPECT_TRUE(saw_small);
}

TEST(SweepScaleTest, UnknownScaleAndMalformedOverridesAreRejected) {
  EXPECT_THAT(
      ApplySweepScale(kSweep, "gpu", "s.yaml"),
      StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("defines: cpu")));
  EXPECT_THAT(
      ApplySweepScale("name: x\nscales: {cpu: {updates: 3}}\n", "cpu",
                      "x.yaml"),
      StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("section.key")));
  ASSERT_OK_AND_ASSIGN(const TaskCatalog* catalog, RegistryTaskCatalog());
  EXPECT_THAT(
      ParseAndExpandSweep("name: x\nenv: lbf\nalgorithms: [bc]\nseeds: [0]\n"
                          "train_tasks: [8x8-2p-2f]\nscales: [cpu]\n",
                          "x.yaml", *catalog),
      StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("scales")));
}

TEST(SweepScaleTest, DuplicateKeysAreRejectedAtEveryLevel) {
  ASSERT_OK_AND_ASSIGN(const TaskCatalog* catalog, RegistryTaskCatalog());
  EXPECT_THAT(
      ParseAndExpandSweep("name: x\nenv: lbf\nalgorithms: [bc]\nseeds: [0]\n"
                          "train_tasks: [8x8-2p-2f]\n"
                          "train: {updates: 5, updates: 6}\n",
                          "x.yaml", *catalog),
      StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("x.yaml:6:")));
}

// `train_tasks: {plan: coverage}` orders the env's training tasks by the
// coverage planner: the first task alone covers the test set best.
TEST(SweepScaleTest, PlanCoverageOrdersThePoolByProxyCoverage) {
  ASSERT_OK_AND_ASSIGN(const TaskCatalog* catalog, RegistryTaskCatalog());
  ASSERT_OK_AND_ASSIGN(
      ExpandedSweep sweep,
      ParseAndExpandSweep("name: p\nenv: smax\nalgorithms: [bc]\nseeds: [0]\n"
                          "train_tasks: {plan: coverage}\n"
                          "dataset: {rollouts: 4}\ntrain: {batch_size: 64}\n",
                          "p.yaml", *catalog));
  const auto train = catalog->TasksOf("smax", "train");
  const auto test = catalog->TasksOf("smax", "test");
  ASSERT_EQ(sweep.num_train, static_cast<int>(train.size()));  // counts 1..M
  std::vector<coverage::Descriptor> all, tests;
  for (const auto* t : train) all.push_back(t->descriptor);
  for (const auto* t : test)
    all.push_back(t->descriptor), tests.push_back(t->descriptor);
  ASSERT_OK_AND_ASSIGN(auto normalized, coverage::NormalizeDescriptors(all));
  std::vector<coverage::Descriptor> norm_tests(
      normalized.begin() + train.size(), normalized.end());
  std::map<std::string, double> single_pc;
  for (size_t i = 0; i < train.size(); ++i) {
    ASSERT_OK_AND_ASSIGN(single_pc[train[i]->name],
                         coverage::ProxyCoverage({normalized[i]}, norm_tests));
  }
  double best = -1e9;
  for (const auto& [name, pc] : single_pc) best = std::max(best, pc);
  bool checked = false;
  for (const auto& cell : sweep.cells) {
    const auto& tasks = cell.params["train_tasks"];
    if (tasks.size() != 1) continue;
    EXPECT_DOUBLE_EQ(single_pc[tasks[0].get<std::string>()], best)
        << tasks.dump();
    checked = true;
  }
  EXPECT_TRUE(checked);
}

// Every paper sweep file parses at paper scale and at its cpu scale.
TEST(SweepScaleTest, PaperSweepFilesParseAtBothScales) {
  ASSERT_OK_AND_ASSIGN(const TaskCatalog* catalog, RegistryTaskCatalog());
  int files = 0;
  for (const auto& entry :
       std::filesystem::directory_iterator(SourceDir() + "/examples/paper")) {
    if (entry.path().extension() != ".yaml") continue;
    ++files;
    const std::string name = entry.path().filename().string();
    ASSERT_OK_AND_ASSIGN(std::string text, ReadFile(entry.path().string()));
    ASSERT_OK_AND_ASSIGN(ExpandedSweep paper,
                         ParseAndExpandSweep(text, name, *catalog));
    ASSERT_OK_AND_ASSIGN(std::string scaled,
                         ApplySweepScale(text, "cpu", name));
    ASSERT_OK_AND_ASSIGN(ExpandedSweep cpu,
                         ParseAndExpandSweep(scaled, name, *catalog));
    EXPECT_GT(paper.num_train, 0) << name;
    EXPECT_GT(cpu.num_train, 0) << name;
    EXPECT_THAT(text, HasSubstr("GPU-hours"))
        << name << " must state its paper-scale cost";
    for (const auto& cell : cpu.cells) {
      EXPECT_LE(cell.params["train"]["updates"].get<int>(), 1000) << name;
    }
  }
  EXPECT_GE(files, 15);
}

// At paper scale every paper file's datasets have the paper's sizes per task:
// RWARE 122 / 244 / 610 rollouts x 128 = 15,616 / 31,232 / 78,080 episodes;
// Connector 50 x 160 x 1,280 = 10.24 M transitions; SMAX ~49.5 M; LBF
// ~3.99 M (the paper's dataset tables).
TEST(SweepScaleTest, PaperFilesAtPaperScaleHaveThePapersDatasetSizes) {
  ASSERT_OK_AND_ASSIGN(const TaskCatalog* catalog, RegistryTaskCatalog());
  int files = 0;
  for (const auto& entry :
       std::filesystem::directory_iterator(SourceDir() + "/examples/paper")) {
    if (entry.path().extension() != ".yaml") continue;
    ++files;
    const std::string name = entry.path().filename().string();
    ASSERT_OK_AND_ASSIGN(std::string text, ReadFile(entry.path().string()));
    ASSERT_OK_AND_ASSIGN(ExpandedSweep paper,
                         ParseAndExpandSweep(text, name, *catalog));
    const std::vector<DatasetPlan> plans = PlanDatasets(paper, *catalog);
    ASSERT_EQ(static_cast<int>(plans.size()), paper.num_collect) << name;
    ASSERT_FALSE(plans.empty()) << name;
    for (const DatasetPlan& d : plans) {
      SCOPED_TRACE(name + " " + d.task);
      if (paper.env == "rware") {
        EXPECT_EQ(d.steps_per_rollout, 0);
        EXPECT_TRUE(d.rollouts == 122 || d.rollouts == 244 || d.rollouts == 610)
            << d.rollouts;
        EXPECT_EQ(d.episodes, d.rollouts == 122   ? 15616
                              : d.rollouts == 244 ? 31232
                                                  : 78080);
        // Upper bound: episodes x 500 steps; the paper's tiny-2ag holds
        // 7,493,913 steps in its 15,616 episodes.
        EXPECT_EQ(d.transitions, d.episodes * 500);
      } else {
        const double want = paper.env == "connector" ? 10.24e6
                            : paper.env == "smax"    ? 49.5e6
                                                     : 3.99e6;
        EXPECT_FALSE(d.transitions_upper_bound);
        EXPECT_NEAR(static_cast<double>(d.transitions), want, 1e-3 * want);
        if (paper.env == "connector") {
          EXPECT_EQ(d.rollouts, 50);  // the paper's 50 checkpoints
          EXPECT_EQ(d.episodes_per_rollout, 160);
          EXPECT_EQ(d.transitions, 50 * 160 * 1280);
          // No Connector episode is longer than G^2 steps.
          const int g = std::stoi(d.task.substr(d.task.find('/') + 1));
          EXPECT_EQ(d.min_episodes, 50 * ((204800 + g * g - 1) / (g * g)));
        }
      }
    }
    // The cpu scale stays small (no step budget, a few episodes a rollout).
    ASSERT_OK_AND_ASSIGN(std::string scaled,
                         ApplySweepScale(text, "cpu", name));
    ASSERT_OK_AND_ASSIGN(ExpandedSweep cpu,
                         ParseAndExpandSweep(scaled, name, *catalog));
    for (const DatasetPlan& d : PlanDatasets(cpu, *catalog)) {
      EXPECT_EQ(d.steps_per_rollout, 0) << name;
      EXPECT_LE(d.episodes, 30 * 8) << name;
    }
  }
  EXPECT_GE(files, 15);
}

// The issue-16 measurement record's sweep files stay valid: the after files
// have the defaults and three single changes (items 2, 4, 5), the before
// files the same cells without them.
TEST(SweepScaleTest, FidelityRecordSweepFilesParse) {
  ASSERT_OK_AND_ASSIGN(const TaskCatalog* catalog, RegistryTaskCatalog());
  for (const char* env : {"lbf", "rware"}) {
    const std::string dir = SourceDir() + "/docs/results/fidelity-cpu/";
    ASSERT_OK_AND_ASSIGN(std::string after,
                         ReadFile(dir + env + "-after.yaml"));
    ASSERT_OK_AND_ASSIGN(std::string before,
                         ReadFile(dir + env + "-before.yaml"));
    ASSERT_OK_AND_ASSIGN(ExpandedSweep a,
                         ParseAndExpandSweep(after, "after.yaml", *catalog));
    ASSERT_OK_AND_ASSIGN(ExpandedSweep b,
                         ParseAndExpandSweep(before, "before.yaml", *catalog));
    EXPECT_EQ(a.num_train, 2 * 3 * 4) << env;
    EXPECT_EQ(b.num_train, 2 * 3) << env;
    // Same datasets in both runs.
    std::set<std::string> ca, cb;
    for (const auto& d : PlanDatasets(a, *catalog)) ca.insert(d.job_id);
    for (const auto& d : PlanDatasets(b, *catalog)) cb.insert(d.job_id);
    EXPECT_EQ(ca, cb) << env;
    EXPECT_FALSE(b.cells[0].params["ablations"].contains("agent_id"));
  }
}

}  // namespace
}  // namespace mtmarl::sweep

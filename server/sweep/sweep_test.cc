#include "server/sweep/sweep.h"

#include <set>
#include <string>

#include "common/sha256.h"
#include "common/status_matchers.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"

namespace mtmarl::sweep {
namespace {

using ::mtmarl::testing::StatusIs;
using ::testing::HasSubstr;

// A catalog with the LBF tasks of the paper and two RWARE tasks.
const TaskCatalog& Catalog() {
  static const StaticTaskCatalog catalog({
      {"lbf/8x8-2p-2f", "train"},
      {"lbf/10x10-3p-3f", "train"},
      {"lbf/15x15-3p-5f", "train"},
      {"lbf/15x15-4p-5f", "train"},
      {"lbf/16x16-5p-6f", "train"},
      {"lbf/12x12-4p-5f", "test"},
      {"lbf/14x14-3p-3f", "test"},
      {"lbf/17x17-6p-8f", "test"},
      {"lbf/17x17-8p-10f", "test"},
      {"rware/tiny-2ag", "train"},
      {"rware/tiny-4ag", "test"},
      // LBF's grid-observation twins (an observation variant: found by
      // name, not listed by TasksOf).
      {"lbf/8x8-2p-2f-grid", "train", {}, 0, "grid"},
      {"lbf/10x10-3p-3f-grid", "train", {}, 0, "grid"},
      {"lbf/12x12-4p-5f-grid", "test", {}, 0, "grid"},
      {"lbf/14x14-3p-3f-grid", "test", {}, 0, "grid"},
      {"lbf/17x17-6p-8f-grid", "test", {}, 0, "grid"},
      {"lbf/17x17-8p-10f-grid", "test", {}, 0, "grid"},
  });
  return catalog;
}

const char* kIssueSweep = R"(name: lbf-task-diversity
env: lbf
algorithms: [oryx, cql, bc]
seeds: [0, 1, 2]
train_tasks:
  pool: [8x8-2p-2f, 10x10-3p-3f, 15x15-3p-5f, 15x15-4p-5f, 16x16-5p-6f]
  counts: [1, 2, 3, 4, 5]
test_tasks: [12x12-4p-5f, 14x14-3p-3f, 17x17-6p-8f, 17x17-8p-10f]
dataset: {rollouts: [122, 244, 610], quality: all}
model: {embed_dim: [64, 128, 256, 512], heads: 4, blocks: 1}
train: {updates: 60000, batch_size: 480, seq_len: 20, eval_every: 100, eval_episodes: 32}
eval: {episodes: 320, checkpoint: best, on: [train, test]}
grid: {train.lr: [1e-3, 3e-4]}
ablations: {hl_gauss: true, shuffle_agents: true, balanced_batching: true}
resources: {train: gpu, eval: cpu, collect: cpu}
)";

TEST(SweepTest, IssueExampleExpandsToTheProductOfItsAxes) {
  ASSERT_OK_AND_ASSIGN(ExpandedSweep sweep,
                       ParseAndExpandSweep(kIssueSweep, "s.yaml", Catalog()));
  EXPECT_EQ(sweep.name, "lbf-task-diversity");
  EXPECT_EQ(sweep.env, "lbf");
  const int cells = 3 * 3 * 5 * 3 * 4 * 2;
  EXPECT_EQ(sweep.cells.size(), cells);
  EXPECT_EQ(sweep.num_train, cells);
  EXPECT_EQ(sweep.num_eval, cells);
  // 5 pool tasks x 3 rollouts, shared by every cell that needs them.
  EXPECT_EQ(sweep.num_collect, 15);
  EXPECT_EQ(sweep.jobs.size(), 15 + 2 * cells);
  EXPECT_THAT(sweep.axes,
              ::testing::ElementsAre("algorithm", "seed", "train_tasks",
                                     "dataset.rollouts", "model.embed_dim",
                                     "train.lr"));
  std::set<std::string> ids;
  for (const auto& j : sweep.jobs) EXPECT_TRUE(ids.insert(j.id).second) << j.id;
  // Topological order: every dependency precedes its dependent.
  std::set<std::string> seen;
  for (const auto& j : sweep.jobs) {
    for (const auto& d : j.depends_on)
      EXPECT_TRUE(seen.count(d)) << j.id << " <- " << d;
    seen.insert(j.id);
  }
  // A 3-task cell trains on the first three pool tasks and needs 3 collect
  // jobs.
  for (const auto& j : sweep.jobs) {
    if (j.kind != JobKind::kTrain || j.axes["train_tasks"] != 3) continue;
    EXPECT_EQ(j.depends_on.size(), 3);
    EXPECT_EQ(j.queue, "gpu");
    EXPECT_EQ(j.payload["train_tasks"][2], "lbf/15x15-3p-5f");
    EXPECT_EQ(j.payload["test_tasks"].size(), 4);
    break;
  }
}

TEST(SweepTest, IdsAreDeterministicAndContentAddressed) {
  ASSERT_OK_AND_ASSIGN(ExpandedSweep a,
                       ParseAndExpandSweep(kIssueSweep, "a.yaml", Catalog()));
  ASSERT_OK_AND_ASSIGN(ExpandedSweep b,
                       ParseAndExpandSweep(kIssueSweep, "b.yaml", Catalog()));
  EXPECT_EQ(a.spec_hash, b.spec_hash);
  ASSERT_EQ(a.jobs.size(), b.jobs.size());
  for (size_t i = 0; i < a.jobs.size(); ++i)
    EXPECT_EQ(a.jobs[i].id, b.jobs[i].id);
  // 1e-3 and 0.001 are the same value, so the same cells.
  std::string respelled = kIssueSweep;
  respelled.replace(respelled.find("1e-3"), 4, "0.001");
  ASSERT_OK_AND_ASSIGN(ExpandedSweep c,
                       ParseAndExpandSweep(respelled, "c.yaml", Catalog()));
  EXPECT_EQ(a.spec_hash, c.spec_hash);
  // Adding a seed adds cells but keeps the existing ones.
  std::string more = kIssueSweep;
  more.replace(more.find("seeds: [0, 1, 2]"), 16, "seeds: [0, 1, 2, 3]");
  ASSERT_OK_AND_ASSIGN(ExpandedSweep d,
                       ParseAndExpandSweep(more, "d.yaml", Catalog()));
  std::set<std::string> d_ids;
  for (const auto& j : d.jobs) d_ids.insert(j.id);
  for (const auto& j : a.jobs) EXPECT_TRUE(d_ids.count(j.id)) << j.id;
  EXPECT_EQ(d.cells.size(), a.cells.size() * 4 / 3);
  EXPECT_EQ(d.num_collect, a.num_collect);  // seeds do not change datasets
}

TEST(SweepTest, MinimalSweepUsesDefaults) {
  ASSERT_OK_AND_ASSIGN(ExpandedSweep s,
                       ParseAndExpandSweep(R"(name: tiny
env: lbf
algorithms: oryx
train_tasks: [8x8-2p-2f]
dataset: {rollouts: 10}
)",
                                           "t.yaml", Catalog()));
  ASSERT_EQ(s.cells.size(), 1);
  EXPECT_EQ(s.jobs.size(), 3);
  const auto& p = s.cells[0].params;
  EXPECT_EQ(p["train"]["batch_size"], 480);
  EXPECT_EQ(p["model"]["embed_dim"], 512);
  EXPECT_EQ(p["test_tasks"].size(), 4);  // default: the env's test split
  EXPECT_EQ(p["collect"]["episodes_per_rollout"], 128);  // one evaluation
  EXPECT_FALSE(p["collect"].contains("steps_per_rollout"));
  const auto& eval = s.jobs[2];
  EXPECT_EQ(eval.kind, JobKind::kEval);
  EXPECT_EQ(eval.payload["episodes"], 320);
  EXPECT_EQ(eval.payload["tasks"].size(), 5);  // 1 train + 4 test
  EXPECT_EQ(eval.depends_on[0], s.jobs[1].id);
}

// A sweep of LBF grid-observation tasks: its default test tasks are the
// test split's grid twins, its collect jobs collect grid datasets; a sweep
// that mixes observations is refused where the odd task is named.
TEST(SweepTest, ObservationVariantIsOnePerSweep) {
  ASSERT_OK_AND_ASSIGN(ExpandedSweep s,
                       ParseAndExpandSweep(R"(name: grid
env: lbf
algorithms: bc
train_tasks: [8x8-2p-2f-grid, 10x10-3p-3f-grid]
dataset: {rollouts: 10}
)",
                                           "g.yaml", Catalog()));
  ASSERT_EQ(s.cells.size(), 1);
  const auto& p = s.cells[0].params;
  EXPECT_EQ(p["test_tasks"],
            nlohmann::json({"lbf/12x12-4p-5f-grid", "lbf/14x14-3p-3f-grid",
                            "lbf/17x17-6p-8f-grid", "lbf/17x17-8p-10f-grid"}));
  ASSERT_EQ(s.jobs[0].kind, JobKind::kCollect);
  EXPECT_EQ(s.jobs[0].payload["task"], "lbf/8x8-2p-2f-grid");
  // The paper's tasks keep their defaults (no variant leaks into TasksOf).
  ASSERT_OK_AND_ASSIGN(ExpandedSweep paper,
                       ParseAndExpandSweep(R"(name: paper
env: lbf
algorithms: bc
dataset: {rollouts: 10}
)",
                                           "p.yaml", Catalog()));
  EXPECT_EQ(paper.cells[0].params["train_tasks"].size(), 5);
  EXPECT_EQ(paper.cells[0].params["test_tasks"][0], "lbf/12x12-4p-5f");

  auto mixed = ParseAndExpandSweep(R"(name: mixed
env: lbf
algorithms: bc
train_tasks: [8x8-2p-2f-grid, 10x10-3p-3f]
dataset: {rollouts: 10}
)",
                                   "m.yaml", Catalog());
  EXPECT_THAT(mixed,
              StatusIs(absl::StatusCode::kInvalidArgument,
                       HasSubstr("m.yaml:4:31: train_tasks: task "
                                 "'10x10-3p-3f' has the paper's observation "
                                 "but lbf/8x8-2p-2f-grid has the 'grid' "
                                 "observation")));
  auto planned = ParseAndExpandSweep(R"(name: p
env: lbf
algorithms: bc
train_tasks: {plan: coverage}
test_tasks: [12x12-4p-5f-grid]
dataset: {rollouts: 10}
)",
                                     "p.yaml", Catalog());
  EXPECT_THAT(planned, StatusIs(absl::StatusCode::kInvalidArgument,
                                HasSubstr("p.yaml:4:21: train_tasks.plan: "
                                          "lbf/12x12-4p-5f-grid has the "
                                          "'grid' observation")));
  auto test_only = ParseAndExpandSweep(R"(name: t
env: lbf
algorithms: bc
test_tasks: [12x12-4p-5f-grid]
dataset: {rollouts: 10}
)",
                                       "t.yaml", Catalog());
  EXPECT_THAT(test_only,
              StatusIs(absl::StatusCode::kInvalidArgument,
                       HasSubstr("t.yaml:4:13: test_tasks: "
                                 "lbf/12x12-4p-5f-grid has the 'grid' "
                                 "observation, but train_tasks defaults")));
}

TEST(SweepTest, ZipListSubsetsAndExclude) {
  ASSERT_OK_AND_ASSIGN(ExpandedSweep s,
                       ParseAndExpandSweep(R"(name: zl
env: lbf
algorithms: [oryx, bc]
seeds: [0, 1]
train_tasks:
  subsets: [[8x8-2p-2f], [8x8-2p-2f, 10x10-3p-3f]]
dataset: {rollouts: 5}
zip: {train.lr: [1e-3, 3e-4, 1e-4], model.embed_dim: [64, 128, 256]}
list:
  - {train.updates: 10, train.seq_len: 5}
  - {train.updates: 20, train.seq_len: 10}
exclude:
  - {algorithm: bc, model.embed_dim: [128, 256]}
)",
                                           "z.yaml", Catalog()));
  // 2 algos x 2 seeds x 2 subsets x 3 zip points x 2 list points = 48; bc
  // keeps 1 of 3 zip points: 48 - 2*2*2*2*2 = 32.
  EXPECT_EQ(s.cells.size(), 32);
  EXPECT_EQ(s.num_collect, 2);
  for (const auto& c : s.cells) {
    if (c.axes["model.embed_dim"] == 64) {
      EXPECT_DOUBLE_EQ(c.params["train"]["lr"], 1e-3);
    }
    if (c.axes["model.embed_dim"] == 128) {
      EXPECT_DOUBLE_EQ(c.params["train"]["lr"], 3e-4);
    }
    EXPECT_EQ(c.params["train"]["updates"] == 10,
              c.params["train"]["seq_len"] == 5);
    if (c.axes["algorithm"] == "bc") {
      EXPECT_EQ(c.axes["model.embed_dim"], 64);
    }
  }
}

TEST(SweepTest, EvalAxesShareTheTrainJob) {
  ASSERT_OK_AND_ASSIGN(ExpandedSweep s,
                       ParseAndExpandSweep(R"(name: ev
env: lbf
algorithms: oryx
train_tasks: [8x8-2p-2f]
dataset: {rollouts: 5}
eval: {checkpoint: [best, latest]}
)",
                                           "e.yaml", Catalog()));
  EXPECT_EQ(s.cells.size(), 1);
  EXPECT_EQ(s.num_train, 1);
  EXPECT_EQ(s.num_eval, 2);
}

// Every problem is reported with file:line:col, and nothing is expanded.
TEST(SweepTest, MalformedFileListsEveryProblem) {
  const char* bad = R"(name: bad
env: lbf
algorithms: [oryx, cqll]
seeds: []
train_tasks:
  pool: [8x8-2p-2f, 9x9-2p-2f, rware/tiny-2ag]
  counts: [1, 2]
test_tasks: [12x12-4p-5f, rware/tiny-4ag]
dataset: {rollouts: 10, qualty: all}
model: {embed_dimm: 64}
train: {batch_size: 1}
eval: {env: rware}
)";
  std::vector<SweepProblem> problems;
  auto result = ParseAndExpandSweep(bad, "bad.yaml", Catalog(), {}, &problems);
  ASSERT_THAT(result, StatusIs(absl::StatusCode::kInvalidArgument));
  const std::string msg(result.status().message());
  EXPECT_THAT(
      msg,
      HasSubstr("bad.yaml:3:20: algorithms: 'cqll' is not one of oryx, cql, bc "
                "(did you mean 'cql'?)"));
  EXPECT_THAT(msg, HasSubstr("bad.yaml:4:8: empty axis 'seeds'"));
  EXPECT_THAT(
      msg,
      HasSubstr("bad.yaml:6:21: train_tasks.pool: unknown task '9x9-2p-2f'"));
  EXPECT_THAT(
      msg,
      HasSubstr(
          "bad.yaml:6:32: train_tasks.pool: task 'rware/tiny-2ag' belongs to "
          "env 'rware'"));
  EXPECT_THAT(
      msg,
      HasSubstr(
          "bad.yaml:8:27: test_tasks: task 'rware/tiny-4ag' belongs to env"));
  EXPECT_THAT(
      msg,
      HasSubstr("bad.yaml:9:25: unknown key 'dataset.qualty' (did you mean "
                "'quality'?)"));
  EXPECT_THAT(
      msg,
      HasSubstr("bad.yaml:10:9: unknown key 'model.embed_dimm' (did you mean "
                "'embed_dim'?)"));
  EXPECT_THAT(
      msg,
      HasSubstr("bad.yaml:12:13: eval.env 'rware' differs from env 'lbf'"));
  EXPECT_THAT(msg, HasSubstr("nothing was created"));
  EXPECT_GE(problems.size(), 8);
}

TEST(SweepTest, BatchSmallerThanTaskCountIsRejected) {
  auto result = ParseAndExpandSweep(R"(name: b
env: lbf
algorithms: oryx
train_tasks:
  pool: [8x8-2p-2f, 10x10-3p-3f, 15x15-3p-5f]
  counts: [1, 3]
dataset: {rollouts: 5}
train: {batch_size: 2}
)",
                                    "b.yaml", Catalog());
  ASSERT_THAT(
      result,
      StatusIs(
          absl::StatusCode::kInvalidArgument,
          HasSubstr("b.yaml:8:21: train.batch_size 2 is smaller than the 3 "
                    "train tasks")));
}

TEST(SweepTest, OtherValidationErrors) {
  struct Case {
    const char* yaml;
    const char* expected;
  } cases[] = {
      {"name: x\nenv: lbff\nalgorithms: oryx\n",
       "2:6: unknown env 'lbff' (did you mean 'lbf'?)"},
      {"name: x\nenv: lbf\nalgorithms: oryx\ndataset: {rollouts: 1}\nseedz: "
       "[1]\n",
       "5:1: unknown key 'seedz' (did you mean 'seeds'?)"},
      {"name: x\nenv: lbf\nalgorithms: oryx\ndataset: {rollouts: 1}\ngrid: "
       "{train.lrr: [1]}\n",
       "5:8: unknown parameter 'train.lrr' (did you mean 'lr'?)"},
      {"name: x\nenv: lbf\nalgorithms: oryx\ndataset: {rollouts: 1}\ngrid: "
       "{train.lr: []}\n",
       "empty axis 'grid.train.lr'"},
      {"name: x\nenv: lbf\nalgorithms: oryx\ndataset: {rollouts: 1}\n"
       "zip: {train.lr: [1, 2], model.heads: [1]}\n",
       "zipped lists must be equally long"},
      {"name: x\nenv: lbf\nalgorithms: oryx\ndataset: {rollouts: 1}\ntrain: "
       "{updates: ten}\n",
       "5:18: train.updates: expected an integer, got 'ten'"},
      {"name: x\nenv: lbf\nalgorithms: oryx\ndataset: {rollouts: 1}\n"
       "train_tasks: [8x8-2p-2f, 12x12-4p-5f]\n",
       "'12x12-4p-5f' is also a test task"},
      {"name: x\nenv: lbf\nalgorithms: oryx\n",
       "'dataset.rollouts' is required"},
      {"name: x\nenv: lbf\nalgorithms: [oryx]\ndataset: {rollouts: 1}\n"
       "exclude: [{algorithm: bc}]\n",
       "exclude: this rule matches no cell"},
      {"name: x\nenv: lbf\nalgorithms: [oryx, oryx]\ndataset: {rollouts: 1}\n",
       "lists oryx twice"},
      {"name: x\nenv: lbf\nalgorithms: oryx\ndataset: {rollouts: 1}\ngrid: "
       "{train.lr: [1, 2]}\n"
       "train: {lr: [3, 4]}\n",
       "axis 'train.lr' is given twice"},
      // Cells are validated by the job parser the worker runs: the shape
      // rule points at the key's line and column, also inside an axis.
      {"name: x\nenv: lbf\nalgorithms: oryx\ndataset: {rollouts: 1}\n"
       "model: {embed_dim: 30, heads: 4}\n",
       "5:20: model.embed_dim: 30 must be divisible by heads^2 (4^2 = 16)"},
      {"name: x\nenv: lbf\nalgorithms: oryx\ndataset: {rollouts: 1}\n"
       "model: {embed_dim: [64, 30], heads: 4}\n",
       "5:25: model.embed_dim: 30 must be divisible by heads^2"},
      {"name: x\nenv: lbf\nalgorithms: oryx\ndataset: {rollouts: 1}\n"
       "train: {tau: 0}\n",
       "5:14: train.tau: must be in (0, 1]"},
      {"name: x\nenv: [lbf\n", "YAML syntax error"},
      {"- a\n- b\n", "must be a mapping"},
      {"", "the sweep file is empty"},
  };
  for (const auto& c : cases) {
    auto result = ParseAndExpandSweep(c.yaml, "f.yaml", Catalog());
    EXPECT_THAT(result, StatusIs(absl::StatusCode::kInvalidArgument,
                                 HasSubstr(c.expected)))
        << c.yaml;
  }
}

TEST(SweepTest, OversizedSweepIsRejectedBeforeExpansion) {
  ExpandOptions options;
  options.max_jobs = 100;
  auto result = ParseAndExpandSweep(
      "name: big\nenv: lbf\nalgorithms: oryx\ndataset: {rollouts: 1}\n"
      "seeds: [0,1,2,3,4,5,6,7,8,9]\ngrid: {train.lr: "
      "[1,2,3,4,5,6,7,8,9,10]}\n",
      "big.yaml", Catalog(), options);
  EXPECT_THAT(result, StatusIs(absl::StatusCode::kInvalidArgument,
                               HasSubstr("more than the limit")));
}

// With the real task registry (when this build has one), the issue's example
// validates against the paper's 62 tasks.
TEST(SweepTest, IssueExampleAgainstTheTaskRegistry) {
  auto catalog = RegistryTaskCatalog();
  if (!catalog.ok()) GTEST_SKIP() << catalog.status();
  ASSERT_OK_AND_ASSIGN(ExpandedSweep sweep,
                       ParseAndExpandSweep(kIssueSweep, "s.yaml", **catalog));
  EXPECT_EQ(sweep.cells.size(), 1080);
  EXPECT_EQ(sweep.num_collect, 15);
}

// The batching mix and the agent-id switch are optional ablation keys: a file
// without them has no such payload keys (its job ids do not change), and the
// three mixes are an axis like any other.
TEST(SweepTest, TaskSamplingAndAgentIdAblations) {
  const std::string base = R"(name: mix
env: lbf
algorithms: oryx
train_tasks: [8x8-2p-2f, 10x10-3p-3f]
dataset: {rollouts: 10}
)";
  ASSERT_OK_AND_ASSIGN(ExpandedSweep plain,
                       ParseAndExpandSweep(base, "m.yaml", Catalog()));
  EXPECT_FALSE(plain.cells[0].params["ablations"].contains("task_sampling"));
  EXPECT_FALSE(plain.cells[0].params["ablations"].contains("agent_id"));
  ASSERT_OK_AND_ASSIGN(
      ExpandedSweep mixes,
      ParseAndExpandSweep(base +
                              "ablations: {task_sampling: [balanced, one_task, "
                              "proportional], agent_id: true, "
                              "obs_standardisation: true}\n",
                          "m.yaml", Catalog()));
  ASSERT_EQ(mixes.cells.size(), 3u);
  std::set<std::string> seen;
  for (const auto& cell : mixes.cells) {
    seen.insert(cell.params["ablations"]["task_sampling"].get<std::string>());
    EXPECT_EQ(cell.params["ablations"]["agent_id"], true);
    EXPECT_EQ(cell.params["ablations"]["obs_standardisation"], true);
  }
  EXPECT_EQ(seen.size(), 3u);
  EXPECT_THAT(
      ParseAndExpandSweep(base + "ablations: {task_sampling: mixed}\n",
                          "m.yaml", Catalog())
          .status(),
      StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("task_sampling")));
}

// train.execution is optional too: absent from the payload unless the file
// sets it (job ids of existing files stay), and an axis when listed.
TEST(SweepTest, ExecutionKeyIsOptional) {
  const std::string base = R"(name: exec
env: lbf
algorithms: oryx
train_tasks: [8x8-2p-2f, 10x10-3p-3f]
dataset: {rollouts: 10}
)";
  ASSERT_OK_AND_ASSIGN(ExpandedSweep plain,
                       ParseAndExpandSweep(base, "e.yaml", Catalog()));
  EXPECT_FALSE(plain.cells[0].params["train"].contains("execution"));
  ASSERT_OK_AND_ASSIGN(
      ExpandedSweep both,
      ParseAndExpandSweep(base + "train: {execution: [packed, padded]}\n",
                          "e.yaml", Catalog()));
  ASSERT_EQ(both.cells.size(), 2u);
  EXPECT_NE(both.cells[0].params["train"]["execution"],
            both.cells[1].params["train"]["execution"]);
  EXPECT_THAT(
      ParseAndExpandSweep(base + "train: {execution: dense}\n", "e.yaml",
                          Catalog())
          .status(),
      StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("execution")));
}

TEST(DigestTest, KnownVectors) {
  EXPECT_EQ(Sha256Hex(""),
            "e3b0c44298fc1c149afbf4c8996fb92427ae41e4649b934ca495991b7852b855");
  EXPECT_EQ(Sha256Hex("abc"),
            "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad");
  EXPECT_TRUE(IsValidDigest(ArtifactDigest("abc")));
  EXPECT_FALSE(IsValidDigest("sha256:abc"));
  Sha256Hasher h;
  h.Update("a");
  h.Update("bc");
  EXPECT_EQ(h.FinishHex(), Sha256Hex("abc"));
}

}  // namespace
}  // namespace mtmarl::sweep

// Tests of dataset collection and statistics (toy tasks with a scripted
// expert).
#include "worker/data/collect.h"

#include <sys/stat.h>

#include <cmath>
#include <string>
#include <vector>

#include "common/file_util.h"
#include "common/logging.h"
#include "common/provenance.h"
#include "common/status_matchers.h"
#include "envs/registry/registry.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "worker/data/dataset.h"
#include "worker/data/stats.h"
#include "worker/data/test_tasks_for_test.h"

namespace mtmarl::data {
namespace {

using ::mtmarl::testing::IsOk;
using ::mtmarl::testing::StatusIs;
using ::testing::HasSubstr;

bool Exists(const std::string& path) {
  struct stat st;
  return ::stat(path.c_str(), &st) == 0;
}

class CollectTest : public ::testing::Test {
 protected:
  void SetUp() override {
    auto d = MakeTempDir("mtdata_collect_test");
    ASSERT_TRUE(d.ok());
    tmp_ = *d;
  }
  void TearDown() override { (void)RemoveAll(tmp_); }

  CollectConfig Config(const std::string& task, const std::string& name) const {
    CollectConfig c;
    c.task = task;
    c.out_dir = tmp_ + "/" + name;
    c.seed = 17;
    c.rollouts = 4;
    c.episodes_per_rollout = 6;
    c.reference_episodes = 20;
    c.chunk_target_bytes = 1024;  // many small chunks crossing rollouts
    c.show_progress = false;
    c.resolve_task = data::testing::ToyResolver();
    return c;
  }
  std::string tmp_;
};

TEST_F(CollectTest, DeterministicWhateverTheThreadCount) {
  CollectConfig c1 = Config("toy/b", "one");
  c1.threads = 1;
  CollectConfig c3 = Config("toy/b", "three");
  c3.threads = 3;
  ASSERT_OK_AND_ASSIGN(CollectSummary s1, CollectDataset(c1));
  ASSERT_OK_AND_ASSIGN(CollectSummary s3, CollectDataset(c3));
  EXPECT_GT(s1.manifest.chunk_sha256.size(), 8u);
  EXPECT_EQ(s1.manifest.chunk_sha256, s3.manifest.chunk_sha256);
  EXPECT_EQ(s1.manifest.reference.mean, s3.manifest.reference.mean);
  EXPECT_EQ(s1.manifest.timesteps, s3.manifest.timesteps);
  // The manifest names the binary that collected it.
  const nlohmann::json prov =
      s1.manifest.collection.value("provenance", nlohmann::json::object());
  EXPECT_EQ(prov.value("commit", ""), BuildProvenance().commit) << prov;
  EXPECT_EQ(prov.value("build_type", ""), BuildProvenance().build_type);
  // A different seed gives different data.
  CollectConfig other = Config("toy/b", "other");
  other.seed = 18;
  ASSERT_OK_AND_ASSIGN(CollectSummary so, CollectDataset(other));
  EXPECT_NE(so.manifest.chunk_sha256, s1.manifest.chunk_sha256);
  // ... but the same reference return: its seed is fixed per task.
  EXPECT_EQ(so.manifest.reference.mean, s1.manifest.reference.mean);
  EXPECT_FALSE(Exists(c1.out_dir + ".partial"));
}

TEST_F(CollectTest, InterruptedCollectionResumesToTheSameDataset) {
  CollectConfig full = Config("toy/d", "full");
  ASSERT_OK_AND_ASSIGN(CollectSummary ref, CollectDataset(full));

  CollectConfig c = Config("toy/d", "resumed");
  int calls = 0;
  auto stop_after_two = [&](const CollectProgress& p) {
    ++calls;
    EXPECT_EQ(p.rollouts_done, calls);
    EXPECT_EQ(p.rollouts_total, 4);
    return p.rollouts_done < 2;
  };
  EXPECT_THAT(CollectDataset(c, stop_after_two).status(),
              StatusIs(absl::StatusCode::kCancelled, HasSubstr("resume")));
  EXPECT_FALSE(Exists(c.out_dir));
  EXPECT_TRUE(Exists(c.out_dir + ".partial"));
  EXPECT_THAT(ReadManifest(c.out_dir).status(),
              StatusIs(absl::StatusCode::kFailedPrecondition,
                       HasSubstr("interrupted")));

  // A different configuration must not silently reuse the partial data.
  CollectConfig changed = c;
  changed.rollouts = 5;
  EXPECT_THAT(
      CollectDataset(changed).status(),
      StatusIs(absl::StatusCode::kFailedPrecondition, HasSubstr("different")));

  ASSERT_OK_AND_ASSIGN(CollectSummary resumed, CollectDataset(c));
  EXPECT_EQ(resumed.resumed_from_rollout, 2);
  EXPECT_EQ(resumed.manifest.chunk_sha256, ref.manifest.chunk_sha256);
  EXPECT_EQ(resumed.manifest.timesteps, ref.manifest.timesteps);
  ASSERT_EQ(resumed.manifest.checkpoints.size(), 4u);
  for (int j = 0; j < 4; ++j) {
    EXPECT_EQ(resumed.manifest.checkpoints[j].return_mean,
              ref.manifest.checkpoints[j].return_mean);
  }
  EXPECT_FALSE(Exists(c.out_dir + ".partial"));
  ASSERT_OK_AND_ASSIGN(auto reader, DatasetReader::Open(c.out_dir));
  EXPECT_OK(reader->VerifyAll());
}

TEST_F(CollectTest, RestartDiscardsAPartialCollection) {
  CollectConfig c = Config("toy/a", "restart");
  EXPECT_THAT(
      CollectDataset(c, [](const CollectProgress&) { return false; }).status(),
      StatusIs(absl::StatusCode::kCancelled));
  CollectConfig changed = c;
  changed.rollouts = 2;
  changed.resume = false;
  ASSERT_OK_AND_ASSIGN(CollectSummary s, CollectDataset(changed));
  EXPECT_EQ(s.resumed_from_rollout, 0);
  EXPECT_EQ(s.manifest.rollouts, 2);
}

// Where collection's resume and ReadManifest used to disagree: the resume
// read the state's checkpoint list without checking it, so a list that does
// not match the rollouts done (here one entry short) was resumed from and the
// finished dataset was one that ReadManifest rejects. Now it is refused up
// front, and nothing is finished.
TEST_F(CollectTest, ResumeStateWithACheckpointListShortOfTheRolloutsIsCorrupt) {
  CollectConfig c = Config("toy/d", "short");
  EXPECT_THAT(
      CollectDataset(
          c, [](const CollectProgress& p) { return p.rollouts_done < 2; })
          .status(),
      StatusIs(absl::StatusCode::kCancelled));
  const std::string state = c.out_dir + ".partial/.collect_state.json";
  ASSERT_OK_AND_ASSIGN(std::string text, ReadFile(state));
  nlohmann::json j = nlohmann::json::parse(text);
  ASSERT_EQ(j["rollouts_done"], 2);
  ASSERT_EQ(j["checkpoints"].size(), 2u);
  j["checkpoints"].erase(1);
  ASSERT_OK(WriteFileAtomic(state, j.dump()));
  EXPECT_THAT(CollectDataset(c).status(),
              StatusIs(absl::StatusCode::kDataLoss,
                       HasSubstr("1 checkpoints listed for 2 rollouts")));
  EXPECT_FALSE(Exists(c.out_dir));
  // --restart still recovers.
  c.resume = false;
  ASSERT_OK(CollectDataset(c).status());
  EXPECT_OK(ReadManifest(c.out_dir).status());
}

// A kill while the partial directory was being made (before its marker)
// leaves only `<out>.partial.new`; the next run removes it and collects.
TEST_F(CollectTest, AKillWhileMakingThePartialDirectoryDoesNotBlockReruns) {
  CollectConfig c = Config("toy/a", "made");
  ASSERT_OK(MakeDirs(c.out_dir + ".partial.new"));
  ASSERT_OK(WriteFileAtomic(c.out_dir + ".partial.new/half", "x"));
  ASSERT_OK_AND_ASSIGN(CollectSummary s, CollectDataset(c));
  EXPECT_EQ(s.manifest.rollouts, 4);
  EXPECT_FALSE(Exists(c.out_dir + ".partial.new"));
  EXPECT_FALSE(Exists(c.out_dir + ".partial"));
  // An unmarked `.partial` is still someone else's and is refused.
  CollectConfig other = Config("toy/a", "foreign");
  ASSERT_OK(MakeDirs(other.out_dir + ".partial"));
  EXPECT_THAT(CollectDataset(other).status(),
              StatusIs(absl::StatusCode::kFailedPrecondition,
                       HasSubstr("not made by mtdata collect")));
}

TEST_F(CollectTest, RecordsEveryStepConsistently) {
  CollectConfig c = Config("toy/d", "data");  // N=3, A=3, time limit 4
  c.rollouts = 3;
  ASSERT_OK_AND_ASSIGN(CollectSummary s, CollectDataset(c));
  const DatasetManifest& m = s.manifest;
  EXPECT_EQ(m.task, "toy/d");
  EXPECT_EQ(m.episodes, 18);
  EXPECT_EQ(m.reference.episodes, 20);
  EXPECT_EQ(m.reference.seed, kReferenceSeed);
  ASSERT_OK_AND_ASSIGN(auto r, DatasetReader::Open(c.out_dir));
  const int64_t T = r->rows();
  ASSERT_EQ(T, m.timesteps);
  const int N = 3, O = 4, A = 3;
  std::vector<float> obs(T * N * O), rewards(T * N), team(T);
  std::vector<int32_t> actions(T * N), rollout(T);
  std::vector<uint8_t> legal(T * N * A), term(T), trunc(T);
  ASSERT_OK(r->array(kObservations).ReadRows(0, T, obs.data()));
  ASSERT_OK(r->array(kActions).ReadRows(0, T, actions.data()));
  ASSERT_OK(r->array(kLegal).ReadRows(0, T, legal.data()));
  ASSERT_OK(r->array(kRewards).ReadRows(0, T, rewards.data()));
  ASSERT_OK(r->array(kTeamRewards).ReadRows(0, T, team.data()));
  ASSERT_OK(r->array(kTerminated).ReadRows(0, T, term.data()));
  ASSERT_OK(r->array(kTruncated).ReadRows(0, T, trunc.data()));
  ASSERT_OK(r->array(kRollout).ReadRows(0, T, rollout.data()));
  int64_t episodes = 0, step_in_episode = 0, truncations = 0;
  for (int64_t t = 0; t < T; ++t) {
    // The toy observation's first feature is the step count: observations
    // are recorded before the step's action.
    EXPECT_EQ(obs[t * N * O], static_cast<float>(step_in_episode))
        << "row " << t;
    float sum = 0;
    for (int i = 0; i < N; ++i) {
      const int32_t a = actions[t * N + i];
      ASSERT_GE(a, 0);
      ASSERT_LT(a, A);
      EXPECT_EQ(legal[(t * N + i) * A + a], 1)
          << "illegal action recorded at row " << t;
      EXPECT_EQ(rewards[t * N + i],
                static_cast<float>(a));  // toy reward = own action
      sum += rewards[t * N + i];
    }
    EXPECT_EQ(team[t], sum);
    EXPECT_FALSE(term[t] && trunc[t]);
    const int64_t first = m.checkpoints[rollout[t]].first_row;
    EXPECT_GE(t, first);
    EXPECT_LT(t, first + m.checkpoints[rollout[t]].timesteps);
    ++step_in_episode;
    if (term[t] || trunc[t]) {
      ++episodes;
      truncations += trunc[t];
      EXPECT_LE(step_in_episode, 4);  // time limit
      step_in_episode = 0;
    }
  }
  EXPECT_EQ(step_in_episode, 0);
  EXPECT_EQ(episodes, m.episodes);
  EXPECT_GT(truncations, 0);  // lengths 2..6 with a limit of 4
}

TEST_F(CollectTest, QualityRisesFromRandomToExpert) {
  EXPECT_EQ(RolloutQuality(0, 122, 1.0), 0.0);
  EXPECT_EQ(RolloutQuality(121, 122, 1.0), 1.0);
  EXPECT_DOUBLE_EQ(RolloutQuality(61, 123, 1.0), 0.5);
  EXPECT_DOUBLE_EQ(RolloutQuality(61, 123, 0.5), std::sqrt(0.5));
  EXPECT_EQ(RolloutQuality(0, 1, 1.0), 1.0);
  CollectConfig c = Config("toy/a", "quality");
  c.rollouts = 3;
  c.episodes_per_rollout = 40;
  ASSERT_OK_AND_ASSIGN(CollectSummary s, CollectDataset(c));
  const auto& cps = s.manifest.checkpoints;
  ASSERT_EQ(cps.size(), 3u);
  EXPECT_EQ(cps[0].quality, 0.0);
  EXPECT_EQ(cps[1].quality, 0.5);
  EXPECT_EQ(cps[2].quality, 1.0);
  // The toy expert earns the largest reward per step; random play less.
  EXPECT_LT(cps[0].return_mean, cps[2].return_mean);
  EXPECT_LT(cps[0].return_mean, s.manifest.reference.mean);
}

TEST_F(CollectTest, StatsAgreeWithTheCollector) {
  CollectConfig c = Config("toy/d", "stats");
  c.rollouts = 3;
  ASSERT_OK_AND_ASSIGN(CollectSummary s, CollectDataset(c));
  ASSERT_OK_AND_ASSIGN(DatasetStats st, ComputeStats(c.out_dir));
  EXPECT_EQ(st.all.episodes, 18);
  EXPECT_EQ(st.all.timesteps, s.manifest.timesteps);
  EXPECT_EQ(st.all.terminated + st.all.truncated, 18);
  EXPECT_EQ(st.low.episodes, 12);  // rollouts 0, 1
  EXPECT_EQ(st.high.episodes, 6);  // rollout 2
  ASSERT_EQ(st.checkpoints.size(), 3u);
  for (int j = 0; j < 3; ++j) {
    const CheckpointStats& want = s.manifest.checkpoints[j];
    const ReturnSummary& got = st.checkpoints[j].returns;
    EXPECT_EQ(got.episodes, want.episodes);
    EXPECT_EQ(got.timesteps, want.timesteps);
    EXPECT_NEAR(got.mean, want.return_mean, 1e-9);
    EXPECT_NEAR(got.min, want.return_min, 1e-9);
    EXPECT_NEAR(got.max, want.return_max, 1e-9);
    EXPECT_LE(got.p25, got.median);
    EXPECT_LE(got.median, got.p75);
    EXPECT_NEAR(got.normalised_mean,
                want.return_mean / s.manifest.reference.mean, 1e-9);
  }
  const nlohmann::json j = StatsToJson(st);
  EXPECT_EQ(j["subsets"]["high"]["episodes"], 6);
  EXPECT_THAT(StatsToTable(st), HasSubstr("toy/d"));
}

// The collector reuses one env per worker thread (Seed + Reset); the data
// must not depend on which thread ran which episode for any real family.
TEST_F(CollectTest, RegisteredFamiliesAreDeterministicAcrossThreadCounts) {
  for (const std::string& family : envs::Families()) {
    const std::vector<const envs::Task*> tasks =
        envs::TasksOf(family, envs::Split::kTrain);
    if (tasks.empty()) continue;
    SCOPED_TRACE(tasks[0]->name);
    CollectConfig c1 = Config(tasks[0]->name, family + "_1");
    c1.resolve_task = {};  // the registry
    c1.rollouts = 2;
    c1.episodes_per_rollout = 3;
    c1.reference_episodes = 2;
    c1.chunk_target_bytes = 1 << 16;
    c1.threads = 1;
    CollectConfig c2 = c1;
    c2.out_dir = tmp_ + "/" + family + "_2";
    c2.threads = 2;
    ASSERT_OK_AND_ASSIGN(CollectSummary s1, CollectDataset(c1));
    ASSERT_OK_AND_ASSIGN(CollectSummary s2, CollectDataset(c2));
    EXPECT_EQ(s1.manifest.timesteps, s2.manifest.timesteps);
    EXPECT_EQ(s1.manifest.chunk_sha256, s2.manifest.chunk_sha256);
    EXPECT_EQ(s1.manifest.task_config, tasks[0]->config);
  }
}

// A step budget per rollout: every rollout keeps the shortest prefix of its
// episodes that reaches the budget (waves of episodes_per_rollout), the same
// episodes a large fixed-episode collection starts with, whatever the thread
// count; the manifest and the stats count the episodes actually recorded.
TEST_F(CollectTest, StepBudgetKeepsTheShortestPrefixOfEpisodes) {
  CollectConfig wide = Config("toy/b", "wide");
  wide.rollouts = 2;
  wide.episodes_per_rollout = 40;  // more than the budget needs
  ASSERT_OK_AND_ASSIGN(CollectSummary all, CollectDataset(wide));
  const int64_t rollout0_steps = all.manifest.checkpoints[0].timesteps;
  ASSERT_GT(rollout0_steps, 40);
  const int64_t budget = rollout0_steps / 3;

  // Per-episode lengths of rollout 0 from the wide collection.
  ASSERT_OK_AND_ASSIGN(auto reader, DatasetReader::Open(wide.out_dir));
  std::vector<uint8_t> term(all.manifest.timesteps),
      trunc(all.manifest.timesteps);
  ASSERT_OK(reader->array(kTerminated)
                .ReadRows(0, all.manifest.timesteps, term.data()));
  ASSERT_OK(reader->array(kTruncated)
                .ReadRows(0, all.manifest.timesteps, trunc.data()));
  int64_t steps = 0, want_episodes = 0, want_steps = 0;
  for (int64_t r = 0; r < rollout0_steps && want_steps == 0; ++r) {
    ++steps;
    if (term[r] || trunc[r]) {
      ++want_episodes;
      if (steps >= budget) want_steps = steps;
    }
  }
  ASSERT_GT(want_episodes, 5);  // several waves of 4 below

  for (int threads : {1, 3}) {
    CollectConfig c = Config("toy/b", "budget" + std::to_string(threads));
    c.rollouts = 2;
    c.episodes_per_rollout = 4;  // the wave
    c.steps_per_rollout = budget;
    c.threads = threads;
    ASSERT_OK_AND_ASSIGN(CollectSummary s, CollectDataset(c));
    ASSERT_EQ(s.manifest.checkpoints.size(), 2u);
    const CheckpointStats& cp = s.manifest.checkpoints[0];
    EXPECT_EQ(cp.episodes, want_episodes) << threads;
    EXPECT_EQ(cp.timesteps, want_steps) << threads;
    EXPECT_GE(s.manifest.checkpoints[1].timesteps, budget);
    EXPECT_EQ(s.manifest.episodes,
              cp.episodes + s.manifest.checkpoints[1].episodes);
    // Rollout 0's rows are the wide collection's first rows.
    ASSERT_OK_AND_ASSIGN(auto r2, DatasetReader::Open(c.out_dir));
    std::vector<int32_t> a1(static_cast<size_t>(want_steps) * 3),
        a2(static_cast<size_t>(want_steps) * 3);
    ASSERT_OK(reader->array(kActions).ReadRows(0, want_steps, a1.data()));
    ASSERT_OK(r2->array(kActions).ReadRows(0, want_steps, a2.data()));
    EXPECT_EQ(a1, a2);
    ASSERT_OK_AND_ASSIGN(DatasetStats st, ComputeStats(c.out_dir));
    EXPECT_EQ(st.all.episodes, s.manifest.episodes);
  }
  CollectConfig bad = Config("toy/b", "bad");
  bad.steps_per_rollout = -1;
  EXPECT_THAT(CollectDataset(bad).status(),
              StatusIs(absl::StatusCode::kInvalidArgument,
                       HasSubstr("steps-per-rollout")));
}

TEST(StatsSummaryTest, QuantilesInterpolateLikeNumpy) {
  ReturnSummary s = Summarise({4, 1, 3, 2}, 10, 2.0);
  EXPECT_EQ(s.min, 1);
  EXPECT_EQ(s.max, 4);
  EXPECT_DOUBLE_EQ(s.mean, 2.5);
  EXPECT_DOUBLE_EQ(s.median, 2.5);
  EXPECT_DOUBLE_EQ(s.p25, 1.75);
  EXPECT_DOUBLE_EQ(s.p75, 3.25);
  EXPECT_DOUBLE_EQ(s.std, std::sqrt(1.25));
  EXPECT_DOUBLE_EQ(s.normalised_mean, 1.25);
}

TEST_F(CollectTest, BadInputIsAClearErrorAndWritesNothing) {
  struct Case {
    std::function<void(CollectConfig*)> edit;
    absl::StatusCode code;
    std::string message;
  };
  const std::vector<Case> cases = {
      {[](CollectConfig* c) { c->task = "toy/zzz"; },
       absl::StatusCode::kNotFound, "toy/zzz"},
      {[](CollectConfig* c) { c->rollouts = 0; },
       absl::StatusCode::kInvalidArgument, "rollouts"},
      {[](CollectConfig* c) { c->episodes_per_rollout = 0; },
       absl::StatusCode::kInvalidArgument, "episodes-per-rollout"},
      {[](CollectConfig* c) { c->threads = 0; },
       absl::StatusCode::kInvalidArgument, "threads"},
      {[](CollectConfig* c) { c->quality_exponent = -1; },
       absl::StatusCode::kInvalidArgument, "exponent"},
      {[](CollectConfig* c) { c->task = "toy/noexpert"; },
       absl::StatusCode::kFailedPrecondition, "expert"},
      {[](CollectConfig* c) { c->task = ""; },
       absl::StatusCode::kInvalidArgument, "task"},
  };
  for (const Case& k : cases) {
    CollectConfig c = Config("toy/a", "bad/nested/out");
    k.edit(&c);
    EXPECT_THAT(CollectDataset(c).status(),
                StatusIs(k.code, HasSubstr(k.message)));
    EXPECT_FALSE(Exists(tmp_ + "/bad")) << k.message;
  }
  // An existing output is never overwritten.
  ASSERT_OK(MakeDirs(tmp_ + "/exists"));
  CollectConfig c = Config("toy/a", "exists");
  EXPECT_THAT(CollectDataset(c).status(),
              StatusIs(absl::StatusCode::kAlreadyExists, HasSubstr("exists")));
  EXPECT_FALSE(Exists(tmp_ + "/exists.partial"));
  // A foreign directory in the way of the staging directory is left alone.
  ASSERT_OK(MakeDirs(tmp_ + "/foreign.partial"));
  c = Config("toy/a", "foreign");
  EXPECT_THAT(CollectDataset(c).status(),
              StatusIs(absl::StatusCode::kFailedPrecondition,
                       HasSubstr("not made by")));
}

}  // namespace
}  // namespace mtmarl::data

// Tests of the multi-task sampler on collected toy datasets.
#include "worker/data/sampler.h"

#include <fstream>
#include <map>
#include <set>
#include <string>
#include <vector>

#include "common/file_util.h"
#include "common/logging.h"
#include "common/status_matchers.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "worker/data/collect.h"
#include "worker/data/test_tasks_for_test.h"

namespace mtmarl::data {
namespace {

using ::mtmarl::testing::IsOk;
using ::mtmarl::testing::StatusIs;
using ::testing::HasSubstr;

class SamplerTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    auto d = MakeTempDir("mtdata_sampler_test");
    MT_CHECK(d.ok());
    tmp_ = new std::string(*d);
    dirs_ = new std::map<std::string, std::string>();
    // toy/a N=2 A=3; toy/b N=3 A=4; toy/c N=1 A=2; toy/d N=3 A=3; other/x.
    int k = 0;
    for (const char* task : {"toy/a", "toy/b", "toy/c", "toy/d", "other/x"}) {
      CollectConfig c;
      c.task = task;
      c.out_dir = *tmp_ + "/" + std::to_string(k);
      c.seed = 5 + k;
      c.rollouts = 3;
      c.episodes_per_rollout = 12;
      c.reference_episodes = 4;
      c.show_progress = false;
      // Both read paths: mmap (uncompressed) and the decoded-chunk cache.
      c.compressor = (k % 2 == 0) ? Compressor::kZstd : Compressor::kNone;
      c.chunk_target_bytes = 1024;
      c.resolve_task = data::testing::ToyResolver();
      auto s = CollectDataset(c);
      MT_CHECK(s.ok()) << s.status();
      (*dirs_)[task] = c.out_dir;
      ++k;
    }
  }
  static void TearDownTestSuite() {
    (void)RemoveAll(*tmp_);
    delete tmp_;
    delete dirs_;
  }

  static SamplerConfig Config() {
    SamplerConfig c;
    c.batch_size = 24;
    c.seq_len = 8;
    c.seed = 3;
    c.prefetch = 0;
    c.layout_scope = SamplerConfig::LayoutScope::kDatasets;
    c.resolve_task = data::testing::ToyResolver();
    // The id block tags each agent, which several tests read (off by
    // default).
    c.with_agent_id = true;
    return c;
  }
  static std::vector<std::string> Dirs(std::vector<std::string> tasks) {
    std::vector<std::string> out;
    for (const auto& t : tasks) out.push_back(dirs_->at(t));
    return out;
  }

  static std::string* tmp_;
  static std::map<std::string, std::string>* dirs_;
};
std::string* SamplerTest::tmp_ = nullptr;
std::map<std::string, std::string>* SamplerTest::dirs_ = nullptr;

TEST_F(SamplerTest, TaskBalancedCountsFollowTheQuotaAndRotation) {
  const std::vector<std::string> all = {"toy/a", "toy/b", "toy/c", "toy/d"};
  for (int M = 1; M <= 4; ++M) {
    for (int B : {4, 5, 7, 10, 23, 480}) {
      if (B < M) continue;
      SCOPED_TRACE(::testing::Message() << "B=" << B << " M=" << M);
      SamplerConfig c = Config();
      c.batch_size = B;
      c.prefetch = (B % 2);  // both the synchronous and the prefetching path
      ASSERT_OK_AND_ASSIGN(
          auto s, Sampler::Create(c, Dirs({all.begin(), all.begin() + M})));
      Batch batch;
      int counter = 0;  // independent model of task balancing
      for (int update = 0; update < 2 * M + 1; ++update) {
        ASSERT_OK(s->Next(&batch));
        ASSERT_EQ(batch.batch_size, B);
        std::vector<int> got(M, 0);
        for (int b = 0; b < B; ++b) {
          ++got[batch.task_index[b]];
          if (b > 0) {
            EXPECT_LE(batch.task_index[b - 1], batch.task_index[b]);  // grouped
          }
          EXPECT_EQ(batch.num_valid_agents[b],
                    s->task(batch.task_index[b]).spec.num_agents);
        }
        const int q = B / M, r = B % M;
        for (int m = 0; m < M; ++m) {
          const bool extra = ((m - counter) % M + M) % M < r;
          EXPECT_EQ(got[m], q + (extra ? 1 : 0))
              << "task " << m << " update " << update;
        }
        counter = (counter + r) % M;
      }
    }
  }
}

TEST_F(SamplerTest, ProportionalSamplingWhenBalancingIsOff) {
  SamplerConfig c = Config();
  c.task_sampling = TaskSampling::kProportional;
  c.batch_size = 200;
  ASSERT_OK_AND_ASSIGN(auto s, Sampler::Create(c, Dirs({"toy/a", "toy/c"})));
  const double w0 = static_cast<double>(s->num_windows(0));
  const double share = w0 / (w0 + s->num_windows(1));
  Batch batch;
  int64_t n0 = 0, total = 0;
  for (int u = 0; u < 20; ++u) {
    ASSERT_OK(s->Next(&batch));
    for (int b = 0; b < batch.batch_size; ++b) n0 += batch.task_index[b] == 0;
    total += batch.batch_size;
  }
  const double sd = std::sqrt(share * (1 - share) / total);
  EXPECT_NEAR(static_cast<double>(n0) / total, share, 4 * sd);
}

// The paper's batching ablation: every update draws one task uniformly and
// fills the whole batch from it.
TEST_F(SamplerTest, OneTaskPerUpdateFillsTheBatchFromOneUniformTask) {
  SamplerConfig c = Config();
  c.task_sampling = TaskSampling::kOneTask;
  c.batch_size = 3;  // fewer sequences than tasks is fine: one task a batch
  ASSERT_OK_AND_ASSIGN(
      auto s, Sampler::Create(c, Dirs({"toy/a", "toy/b", "toy/c", "toy/d"})));
  Batch batch;
  std::vector<int> updates_of(4, 0);
  const int kUpdates = 400;
  for (int u = 0; u < kUpdates; ++u) {
    ASSERT_OK(s->Next(&batch));
    const int m = batch.task_index[0];
    for (int b = 0; b < batch.batch_size; ++b) {
      ASSERT_EQ(batch.task_index[b], m) << "update " << u;
      EXPECT_EQ(batch.num_valid_agents[b], s->task(m).spec.num_agents);
    }
    ++updates_of[m];
  }
  // Uniform over tasks (not over windows): 100 each, binomial sd ~8.7.
  for (int m = 0; m < 4; ++m) EXPECT_NEAR(updates_of[m], 100, 35) << m;
  EXPECT_STREQ(TaskSamplingName(TaskSampling::kOneTask), "one_task");
  EXPECT_OK(ParseTaskSampling("proportional").status());
  EXPECT_THAT(
      ParseTaskSampling("mixed").status(),
      StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("one_task")));
}

// Observation standardisation: statistics of the padded real-agent rows of
// every task, tasks weighted equally (checked against a direct pass over all
// rows), id columns untouched; the sampler applies them to real rows only,
// so pads stay exactly zero and the windows are the same.
TEST_F(SamplerTest, ObsStandardisationZScoresRealRowsOnly) {
  SamplerConfig c = Config();
  const std::vector<std::string> tasks = {"toy/a", "toy/b", "toy/c"};
  ASSERT_OK_AND_ASSIGN(auto raw, Sampler::Create(c, Dirs(tasks)));
  ASSERT_OK_AND_ASSIGN(ObsStandardisation st,
                       raw->ComputeObsStandardisation(1 << 20));
  const int O = raw->layout().obs_width(), N = raw->layout().max_agents();
  ASSERT_EQ(st.width(), O);
  // Direct: per task mean of every feature over all rows and agents, then
  // the mean over tasks; the mixture's second moment likewise.
  std::vector<double> mean(O, 0), m2(O, 0);
  for (int m = 0; m < 3; ++m) {
    auto r = DatasetReader::Open(dirs_->at(tasks[m]));
    ASSERT_TRUE(r.ok());
    const DatasetManifest& man = (*r)->manifest();
    std::vector<float> all(man.timesteps * man.num_agents * man.obs_dim);
    ASSERT_OK(
        (*r)->array(kObservations).ReadRows(0, man.timesteps, all.data()));
    std::vector<double> sum(O, 0), sq(O, 0);
    std::vector<float> row(O);
    const int64_t count = man.timesteps * man.num_agents;
    for (int64_t k = 0; k < count; ++k) {
      raw->layout().PadObservation(
          raw->layout().IndexOf(&raw->task(m)), k % man.num_agents,
          absl::MakeConstSpan(all.data() + k * man.obs_dim, man.obs_dim),
          absl::MakeSpan(row));
      for (int f = 0; f < O; ++f) sum[f] += row[f], sq[f] += row[f] * row[f];
    }
    for (int f = 0; f < O; ++f) {
      mean[f] += sum[f] / count / 3;
      m2[f] += sq[f] / count / 3;
    }
  }
  for (int f = 0; f < O; ++f) {
    if (f < N) {  // agent-id columns are left as they are
      EXPECT_EQ(st.mean[f], 0.f);
      EXPECT_EQ(st.stddev[f], 1.f);
      continue;
    }
    EXPECT_NEAR(st.mean[f], mean[f], 1e-4) << f;
    const double sd = std::sqrt(std::max(0.0, m2[f] - mean[f] * mean[f]));
    EXPECT_NEAR(st.stddev[f], sd > 1e-6 ? sd : 1.0, 1e-4) << f;
  }

  SamplerConfig cs = c;
  cs.obs_standardisation = st;
  ASSERT_OK_AND_ASSIGN(auto scaled, Sampler::Create(cs, Dirs(tasks)));
  Batch x, y;
  ASSERT_OK(raw->Next(&x));
  ASSERT_OK(scaled->Next(&y));
  ASSERT_EQ(x.start_row, y.start_row);
  int pads = 0;
  for (size_t slot = 0; slot < x.agent_mask.size(); ++slot) {
    const float* a = x.obs.data() + slot * O;
    const float* b = y.obs.data() + slot * O;
    for (int f = 0; f < O; ++f) {
      const float want =
          x.agent_mask[slot] ? (a[f] - st.mean[f]) / st.stddev[f] : 0.f;
      ASSERT_FLOAT_EQ(b[f], want) << "slot " << slot << " feature " << f;
    }
    pads += x.agent_mask[slot] == 0;
  }
  EXPECT_GT(pads, 0);  // toy/c (1 agent) and toy/a (2) are padded to 3
  cs.obs_standardisation.mean.pop_back();
  EXPECT_THAT(Sampler::Create(cs, Dirs(tasks)).status(),
              StatusIs(absl::StatusCode::kInvalidArgument,
                       HasSubstr("obs_standardisation")));
}

// Reads the native rows of a window straight from the dataset.
struct Native {
  std::vector<float> obs;
  std::vector<int32_t> actions;
  std::vector<uint8_t> legal, term, trunc;
  std::vector<float> team;
};
Native ReadNative(const std::string& dir, int64_t start, int T) {
  auto r = DatasetReader::Open(dir);
  MT_CHECK(r.ok());
  const DatasetManifest& m = (*r)->manifest();
  Native n;
  n.obs.resize(T * m.num_agents * m.obs_dim);
  n.actions.resize(T * m.num_agents);
  n.legal.resize(T * m.num_agents * m.num_actions);
  n.team.resize(T);
  n.term.resize(T);
  n.trunc.resize(T);
  MT_CHECK((*r)->array(kObservations).ReadRows(start, T, n.obs.data()).ok());
  MT_CHECK((*r)->array(kActions).ReadRows(start, T, n.actions.data()).ok());
  MT_CHECK((*r)->array(kLegal).ReadRows(start, T, n.legal.data()).ok());
  MT_CHECK((*r)->array(kTeamRewards).ReadRows(start, T, n.team.data()).ok());
  MT_CHECK((*r)->array(kTerminated).ReadRows(start, T, n.term.data()).ok());
  MT_CHECK((*r)->array(kTruncated).ReadRows(start, T, n.trunc.data()).ok());
  return n;
}

TEST_F(SamplerTest, PaddingIsInvisibleAndRealAgentsAreUnchanged) {
  SamplerConfig c = Config();
  c.shuffle_agents = false;
  const std::vector<std::string> tasks = {"toy/a", "toy/b", "toy/c"};
  ASSERT_OK_AND_ASSIGN(auto s, Sampler::Create(c, Dirs(tasks)));
  // Layout: N_max = 3, A_max = 4, blocks self (1 x 2) and others (2 x 1, pad
  // -1).
  const int N = 3, A = 4, O = 3 + 2 + 2;
  ASSERT_EQ(s->layout().max_agents(), N);
  ASSERT_EQ(s->layout().max_actions(), A);
  ASSERT_EQ(s->layout().obs_width(), O);
  Batch batch;
  ASSERT_OK(s->Next(&batch));
  const int T = batch.seq_len;
  for (int b = 0; b < batch.batch_size; ++b) {
    const int m = batch.task_index[b];
    const envs::EnvSpec& spec = s->task(m).spec;
    const int n = spec.num_agents, a = spec.num_actions, o = spec.obs_dim;
    // The same window through a single-task sampler without ids: native rows.
    SamplerConfig single = Config();
    single.shuffle_agents = false;
    single.with_agent_id = false;
    ASSERT_OK_AND_ASSIGN(auto one, Sampler::Create(single, Dirs({tasks[m]})));
    Batch ref;
    ref.Resize(1, T, n, o, a);
    ASSERT_OK(one->ReadWindow(0, batch.start_row[b], &ref, 0));
    const Native raw = ReadNative(dirs_->at(tasks[m]), batch.start_row[b], T);
    EXPECT_EQ(ref.obs, raw.obs);  // single-task, no ids: exactly the dataset
    for (int t = 0; t < T; ++t) {
      const size_t bt = static_cast<size_t>(b) * T + t;
      EXPECT_EQ(batch.terminated[bt], raw.term[t]);
      EXPECT_EQ(batch.truncated[bt], raw.trunc[t]);
      for (int i = 0; i < N; ++i) {
        const float* row = batch.obs.data() + (bt * N + i) * O;
        const uint8_t* legal = batch.legal.data() + (bt * N + i) * A;
        const size_t slot = bt * N + i;
        if (i < n) {
          const float* native =
              ref.obs.data() + (static_cast<size_t>(t) * n + i) * o;
          for (int k = 0; k < N; ++k)
            EXPECT_EQ(row[k], k == i ? 1.f : 0.f);  // id
          EXPECT_EQ(row[3], native[0]);             // self
          EXPECT_EQ(row[4], native[1]);
          for (int e = 0; e < 2;
               ++e) {  // others: native, then the absent value -1
            EXPECT_EQ(row[5 + e], e < n - 1 ? native[2 + e] : -1.f);
          }
          for (int k = 0; k < A; ++k) {
            EXPECT_EQ(legal[k], k < a ? ref.legal[(t * n + i) * a + k] : 0);
          }
          EXPECT_EQ(batch.actions[slot], ref.actions[t * n + i]);
          EXPECT_EQ(batch.rewards[slot], raw.team[t]);
          EXPECT_EQ(batch.agent_mask[slot], 1);
        } else {
          for (int k = 0; k < O; ++k)
            EXPECT_EQ(row[k], 0.f) << "padded obs not zero";
          for (int k = 0; k < A; ++k) EXPECT_EQ(legal[k], k == 0 ? 1 : 0);
          EXPECT_EQ(batch.actions[slot], 0);
          EXPECT_EQ(batch.rewards[slot], 0.f);
          EXPECT_EQ(batch.agent_mask[slot], 0);
        }
      }
    }
  }
  // Ablation: masking off marks padded slots as valid (data still zero).
  SamplerConfig nomask = Config();
  nomask.shuffle_agents = false;
  nomask.mask_padding = false;
  ASSERT_OK_AND_ASSIGN(auto s2, Sampler::Create(nomask, Dirs(tasks)));
  Batch b2;
  ASSERT_OK(s2->Next(&b2));
  for (uint8_t v : b2.agent_mask) EXPECT_EQ(v, 1);
  EXPECT_EQ(b2.obs, batch.obs);
}

// Source agent of an output row from its one-hot id block; -1 for padding.
int SourceAgent(const float* row, int N) {
  for (int k = 0; k < N; ++k) {
    if (row[k] == 1.f) return k;
  }
  return -1;
}

TEST_F(SamplerTest, ShufflingMovesWholeAgentsWithOnePermutationPerBatch) {
  const std::vector<std::string> tasks = {"toy/a", "toy/b", "toy/c"};
  SamplerConfig on = Config();
  SamplerConfig off = Config();
  off.shuffle_agents = false;
  ASSERT_OK_AND_ASSIGN(auto s_on, Sampler::Create(on, Dirs(tasks)));
  ASSERT_OK_AND_ASSIGN(auto s_off, Sampler::Create(off, Dirs(tasks)));
  const int N = 3, O = s_on->layout().obs_width(), A = 4;
  std::set<std::vector<int>> perms_seen;
  Batch x, y;
  for (int update = 0; update < 12; ++update) {
    ASSERT_OK(s_on->Next(&x));
    ASSERT_OK(s_off->Next(&y));
    ASSERT_EQ(x.start_row,
              y.start_row);  // same windows: shuffling uses its own stream
    ASSERT_EQ(x.task_index, y.task_index);
    const int T = x.seq_len;
    std::vector<int> perm(N, -2);  // slot -> source agent, shared by the batch
    for (int b = 0; b < x.batch_size; ++b) {
      const int n = x.num_valid_agents[b];
      for (int t = 0; t < T; ++t) {
        const size_t bt = static_cast<size_t>(b) * T + t;
        int real = 0;
        for (int k = 0; k < N; ++k) {
          const size_t slot = bt * N + k;
          const int src = SourceAgent(x.obs.data() + slot * O, N);
          if (src < 0) {
            EXPECT_EQ(x.agent_mask[slot], 0);
            continue;
          }
          ++real;
          ASSERT_LT(src, n);
          if (perm[k] == -2) perm[k] = src;
          EXPECT_EQ(perm[k], src) << "permutation differs within the batch";
          const size_t from = bt * N + src;
          EXPECT_TRUE(std::equal(x.obs.begin() + slot * O,
                                 x.obs.begin() + (slot + 1) * O,
                                 y.obs.begin() + from * O));
          EXPECT_TRUE(std::equal(x.legal.begin() + slot * A,
                                 x.legal.begin() + (slot + 1) * A,
                                 y.legal.begin() + from * A));
          EXPECT_EQ(x.actions[slot], y.actions[from]);
          EXPECT_EQ(x.rewards[slot], y.rewards[from]);
          EXPECT_EQ(x.agent_mask[slot], 1);
        }
        EXPECT_EQ(real, n);
      }
    }
    perms_seen.insert(perm);
  }
  EXPECT_GT(perms_seen.size(), 1u) << "the permutation never changed";

  // pads_last: real agents shuffled within the first n slots, pads stay last.
  SamplerConfig last = Config();
  last.pads_last = true;
  ASSERT_OK_AND_ASSIGN(auto s_last, Sampler::Create(last, Dirs(tasks)));
  ASSERT_OK_AND_ASSIGN(auto s_ref, Sampler::Create(off, Dirs(tasks)));
  ASSERT_OK(s_last->Next(&x));
  ASSERT_OK(s_ref->Next(&y));
  ASSERT_EQ(x.start_row, y.start_row);
  bool moved = false;
  for (int b = 0; b < x.batch_size; ++b) {
    const int n = x.num_valid_agents[b];
    for (int t = 0; t < x.seq_len; ++t) {
      const size_t bt = static_cast<size_t>(b) * x.seq_len + t;
      for (int k = 0; k < N; ++k) {
        const size_t slot = bt * N + k;
        EXPECT_EQ(x.agent_mask[slot], k < n ? 1 : 0);
        const int src = SourceAgent(x.obs.data() + slot * O, N);
        if (k >= n) {
          EXPECT_EQ(src, -1);
          continue;
        }
        ASSERT_GE(src, 0);
        moved |= src != k;
        const size_t from = bt * N + src;
        EXPECT_EQ(x.actions[slot], y.actions[from]);
        EXPECT_TRUE(std::equal(x.obs.begin() + slot * O,
                               x.obs.begin() + (slot + 1) * O,
                               y.obs.begin() + from * O));
      }
    }
  }
  EXPECT_TRUE(moved);
}

TEST_F(SamplerTest, QualitySubsetsAndRolloutLimitSelectTheRightRollouts) {
  const std::string dir = dirs_->at("toy/b");
  ASSERT_OK_AND_ASSIGN(auto reader, DatasetReader::Open(dir));
  const int64_t rows = reader->rows();
  std::vector<int32_t> rollout(rows);
  ASSERT_OK(reader->array(kRollout).ReadRows(0, rows, rollout.data()));
  struct Case {
    QualityFilter q;
    int max_rollouts;
    std::set<int> want;
  };
  for (const Case& k : std::vector<Case>{{QualityFilter::kAll, 0, {0, 1, 2}},
                                         {QualityFilter::kLow, 0, {0, 1}},
                                         {QualityFilter::kHigh, 0, {2}},
                                         {QualityFilter::kAll, 2, {0, 2}},
                                         {QualityFilter::kAll, 1, {2}},
                                         {QualityFilter::kLow, 2, {0}}}) {
    SCOPED_TRACE(::testing::Message()
                 << QualityFilterName(k.q) << " max " << k.max_rollouts);
    SamplerConfig c = Config();
    c.quality = k.q;
    c.max_rollouts = k.max_rollouts;
    c.batch_size = 64;
    ASSERT_OK_AND_ASSIGN(auto s, Sampler::Create(c, {dir}));
    const std::vector<int>& sel = s->selected_rollouts(0);
    EXPECT_EQ(std::set<int>(sel.begin(), sel.end()), k.want);
    int64_t rows_want = 0;
    for (int j : k.want)
      rows_want += reader->manifest().checkpoints[j].timesteps;
    EXPECT_EQ(s->selected_rows(0), rows_want);
    std::set<int> seen;
    Batch batch;
    for (int u = 0; u < 10; ++u) {
      ASSERT_OK(s->Next(&batch));
      for (int b = 0; b < batch.batch_size; ++b) {
        const int first = rollout[batch.start_row[b]];
        for (int t = 0; t < c.seq_len; ++t) {
          const int j = rollout[batch.start_row[b] + t];
          EXPECT_TRUE(k.want.count(j)) << "window uses rollout " << j;
          // Windows never jump over an unselected rollout.
          EXPECT_TRUE(j == first ||
                      (j == first + 1 && k.want.count(first + 1)));
          seen.insert(j);
        }
      }
    }
    EXPECT_EQ(seen, k.want);
  }
}

TEST_F(SamplerTest, DeterministicForASeedWithOrWithoutPrefetch) {
  const std::vector<std::string> tasks = {"toy/a", "toy/b", "toy/d"};
  SamplerConfig sync = Config();
  SamplerConfig async = Config();
  async.prefetch = 3;
  ASSERT_OK_AND_ASSIGN(auto s1, Sampler::Create(sync, Dirs(tasks)));
  ASSERT_OK_AND_ASSIGN(auto s2, Sampler::Create(async, Dirs(tasks)));
  SamplerConfig other = Config();
  other.seed = 4;
  ASSERT_OK_AND_ASSIGN(auto s3, Sampler::Create(other, Dirs(tasks)));
  Batch a, b, c;
  for (int u = 0; u < 5; ++u) {
    ASSERT_OK(s1->Next(&a));
    ASSERT_OK(s2->Next(&b));
    ASSERT_OK(s3->Next(&c));
    EXPECT_EQ(a.obs, b.obs);
    EXPECT_EQ(a.actions, b.actions);
    EXPECT_EQ(a.legal, b.legal);
    EXPECT_EQ(a.rewards, b.rewards);
    EXPECT_EQ(a.terminated, b.terminated);
    EXPECT_EQ(a.agent_mask, b.agent_mask);
    EXPECT_EQ(a.start_row, b.start_row);
    EXPECT_NE(a.start_row, c.start_row);
  }
}

TEST_F(SamplerTest, CorruptedChunkIsDataLossNamingTheFile) {
  for (const char* task :
       {"toy/a", "toy/b"}) {  // zstd, then uncompressed (mmap)
    SCOPED_TRACE(task);
    auto copy = MakeTempDir("mtdata_corrupt");
    ASSERT_TRUE(copy.ok());
    const std::string dir = *copy + "/ds";
    ASSERT_EQ(std::system(("cp -r " + dirs_->at(task) + " " + dir).c_str()), 0);
    const std::string chunk = dir + "/observations/0.0.0";
    {
      std::fstream f(chunk, std::ios::in | std::ios::out | std::ios::binary);
      ASSERT_TRUE(f.good());
      f.seekp(20);
      f.put('\x7f');
    }
    for (int prefetch : {0, 2}) {
      SamplerConfig c = Config();
      c.prefetch = prefetch;
      ASSERT_OK_AND_ASSIGN(auto s, Sampler::Create(c, {dir}));
      Batch batch;
      absl::Status st;
      for (int u = 0; u < 20 && st.ok(); ++u) st = s->Next(&batch);
      EXPECT_THAT(st, StatusIs(absl::StatusCode::kDataLoss, HasSubstr(chunk)));
      EXPECT_THAT(s->Next(&batch),
                  StatusIs(absl::StatusCode::kDataLoss));  // sticky
    }
    (void)RemoveAll(*copy);
  }
}

TEST_F(SamplerTest, BadInputIsAClearError) {
  SamplerConfig c = Config();
  EXPECT_THAT(Sampler::Create(c, {}).status(),
              StatusIs(absl::StatusCode::kInvalidArgument));
  EXPECT_THAT(Sampler::Create(c, {*tmp_ + "/missing"}).status(),
              StatusIs(absl::StatusCode::kNotFound, HasSubstr("missing")));
  auto foreign = MakeTempDir("mtdata_foreign");
  ASSERT_TRUE(foreign.ok());
  EXPECT_THAT(Sampler::Create(c, {*foreign}).status(),
              StatusIs(absl::StatusCode::kInvalidArgument,
                       HasSubstr("not an mtmarl dataset")));
  (void)RemoveAll(*foreign);
  EXPECT_THAT(
      Sampler::Create(c, Dirs({"toy/a", "other/x"})).status(),
      StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("one env")));
  EXPECT_THAT(
      Sampler::Create(c, {dirs_->at("toy/a"), dirs_->at("toy/a")}).status(),
      StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("twice")));
  SamplerConfig small = Config();
  small.batch_size = 2;
  EXPECT_THAT(
      Sampler::Create(small, Dirs({"toy/a", "toy/b", "toy/c"})).status(),
      StatusIs(absl::StatusCode::kInvalidArgument,
               HasSubstr("batch_size 2 < 3 tasks")));
  small.task_sampling =
      TaskSampling::kProportional;  // without quotas a small batch is fine
  EXPECT_OK(Sampler::Create(small, Dirs({"toy/a", "toy/b", "toy/c"})).status());
  EXPECT_THAT(ParseQualityFilter("medium").status(),
              StatusIs(absl::StatusCode::kInvalidArgument,
                       HasSubstr("all, low or high")));
  SamplerConfig longer = Config();
  longer.seq_len = 100000;
  EXPECT_THAT(
      Sampler::Create(longer, Dirs({"toy/a"})).status(),
      StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("no window")));
  SamplerConfig zero = Config();
  zero.batch_size = 0;
  EXPECT_THAT(
      Sampler::Create(zero, Dirs({"toy/a"})).status(),
      StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("batch_size")));
  // A task whose registered spec changed since collection.
  SamplerConfig changed = Config();
  static const envs::Task bigger =
      data::testing::ToyTaskWithExpert("a", 3, 3, 100);
  changed.resolve_task =
      [](const std::string&) -> absl::StatusOr<const envs::Task*> {
    return &bigger;
  };
  EXPECT_THAT(
      Sampler::Create(changed, Dirs({"toy/a"})).status(),
      StatusIs(absl::StatusCode::kFailedPrecondition, HasSubstr("recollect")));
  // Unknown family for the default (whole-env) layout scope.
  SamplerConfig family = Config();
  family.layout_scope = SamplerConfig::LayoutScope::kFamily;
  EXPECT_THAT(
      Sampler::Create(family, Dirs({"toy/a"})).status(),
      StatusIs(absl::StatusCode::kFailedPrecondition, HasSubstr("kDatasets")));
}

TEST_F(SamplerTest, ExtraLayoutTasksWidenTheLayout) {
  SamplerConfig c = Config();
  ASSERT_OK_AND_ASSIGN(auto narrow, Sampler::Create(c, Dirs({"toy/a"})));
  EXPECT_EQ(narrow->layout().max_agents(), 2);
  c.extra_layout_tasks = {"toy/b"};  // e.g. a test task with more agents
  ASSERT_OK_AND_ASSIGN(auto wide, Sampler::Create(c, Dirs({"toy/a"})));
  EXPECT_EQ(wide->layout().max_agents(), 3);
  EXPECT_EQ(wide->layout().max_actions(), 4);
  Batch batch;
  ASSERT_OK(wide->Next(&batch));
  EXPECT_EQ(batch.num_agents, 3);
  EXPECT_EQ(batch.obs.size(), static_cast<size_t>(batch.batch_size) *
                                  batch.seq_len * 3 *
                                  wide->layout().obs_width());
}

}  // namespace
}  // namespace mtmarl::data

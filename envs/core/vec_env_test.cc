#include "envs/core/vec_env.h"

#include <algorithm>
#include <atomic>
#include <chrono>
#include <thread>
#include <vector>

#include "common/status_matchers.h"
#include "envs/core/alloc_counter_for_test.h"
#include "envs/core/toy_env_for_test.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"

namespace mtmarl::envs {
namespace {

using ::mtmarl::testing::StatusIs;
using toy::MakeToyTask;
using toy::ToyEnv;

// Batch buffers for a layout and batch size.
struct Buffers {
  Buffers(const FamilyLayout& l, int b)
      : obs(b * l.max_agents() * l.obs_width()),
        masks(b * l.max_agents() * l.max_actions()),
        rewards(b * l.max_agents()),
        team(b),
        term(b),
        trunc(b) {}
  VecStepBuffers View() {
    return {absl::MakeSpan(obs),     absl::MakeSpan(masks),
            absl::MakeSpan(rewards), absl::MakeSpan(team),
            absl::MakeSpan(term),    absl::MakeSpan(trunc)};
  }
  std::vector<float> obs;
  std::vector<uint8_t> masks;
  std::vector<float> rewards, team;
  std::vector<uint8_t> term, trunc;
};

class VecEnvTest : public ::testing::Test {
 protected:
  VecEnvTest()
      : small_(MakeToyTask("s", 2, 3, 4)), big_(MakeToyTask("b", 4, 5, 100)) {
    std::vector<const Task*> tasks = {&small_, &big_};
    layout_ = *FamilyLayout::Create(tasks, true);
  }
  std::unique_ptr<VecEnv> Make(
      int batch, int threads, bool auto_reset = true, bool persist = false,
      int spin_microseconds = VecEnvConfig{}.spin_microseconds) {
    std::vector<const Task*> inst;
    for (int b = 0; b < batch; ++b)
      inst.push_back(b % 2 == 0 ? &small_ : &big_);
    VecEnvConfig config;
    config.seed = 42;
    config.num_threads = threads;
    config.auto_reset = auto_reset;
    config.buffers_persist = persist;
    config.spin_microseconds = spin_microseconds;
    auto vec = VecEnv::Create(layout_, inst, config);
    EXPECT_TRUE(vec.ok()) << vec.status();
    return std::move(vec).value();
  }
  // Deterministic pseudo-random actions (legal or not, incl. padded ones).
  static void Actions(int step, std::vector<int32_t>* a) {
    for (size_t k = 0; k < a->size(); ++k)
      (*a)[k] = static_cast<int32_t>((step * 7 + k * 3) % 6);
  }
  Task small_, big_;
  FamilyLayout layout_;
};

TEST_F(VecEnvTest, PaddingIsInvisible) {
  auto vec = Make(4, 1);
  Buffers buf(layout_, 4);
  vec->ResetAll(buf.View());
  std::vector<int32_t> actions(4 * layout_.max_agents());
  const int w = layout_.obs_width(), n_max = layout_.max_agents(),
            a_max = layout_.max_actions();
  for (int step = 0; step < 20; ++step) {
    Actions(step, &actions);
    vec->Step(actions, buf.View());
    for (int b = 0; b < 4; ++b) {
      const EnvSpec& spec = vec->env(b).spec();
      std::vector<float> native(spec.num_agents * spec.obs_dim);
      vec->env(b).WriteObservations(absl::MakeSpan(native));
      std::vector<uint8_t> mask(spec.num_agents * spec.num_actions);
      vec->env(b).WriteActionMasks(absl::MakeSpan(mask));
      for (int i = 0; i < n_max; ++i) {
        const float* row = buf.obs.data() + (b * n_max + i) * w;
        const uint8_t* m = buf.masks.data() + (b * n_max + i) * a_max;
        if (i >= spec.num_agents) {
          for (int k = 0; k < w; ++k) ASSERT_EQ(row[k], 0.f);
          ASSERT_EQ(m[0], 1);
          for (int k = 1; k < a_max; ++k) ASSERT_EQ(m[k], 0);
          ASSERT_EQ(buf.rewards[b * n_max + i], 0.f);
          continue;
        }
        for (int k = 0; k < n_max; ++k) ASSERT_EQ(row[k], k == i ? 1.f : 0.f);
        // Native features appear unchanged: self block, then others + pads.
        ASSERT_EQ(row[n_max + 0], native[i * spec.obs_dim + 0]);
        ASSERT_EQ(row[n_max + 1], native[i * spec.obs_dim + 1]);
        for (int k = 0; k < n_max - 1; ++k) {
          const float expect =
              k < spec.num_agents - 1 ? native[i * spec.obs_dim + 2 + k] : -1.f;
          ASSERT_EQ(row[n_max + 2 + k], expect);
        }
        for (int k = 0; k < a_max; ++k) {
          ASSERT_EQ(m[k],
                    k < spec.num_actions ? mask[i * spec.num_actions + k] : 0);
        }
      }
    }
  }
}

TEST_F(VecEnvTest, SameResultsWithOneOrTwoThreads) {
  auto one = Make(7, 1);
  auto two = Make(7, 2);
  Buffers b1(layout_, 7), b2(layout_, 7);
  one->ResetAll(b1.View());
  two->ResetAll(b2.View());
  std::vector<int32_t> actions(7 * layout_.max_agents());
  int ends = 0;
  for (int step = 0; step < 200; ++step) {
    Actions(step, &actions);
    one->Step(actions, b1.View());
    two->Step(actions, b2.View());
    ASSERT_EQ(b1.obs, b2.obs) << "step " << step;
    ASSERT_EQ(b1.masks, b2.masks);
    ASSERT_EQ(b1.rewards, b2.rewards);
    ASSERT_EQ(b1.team, b2.team);
    ASSERT_EQ(b1.term, b2.term);
    ASSERT_EQ(b1.trunc, b2.trunc);
    for (uint8_t t : b1.term) ends += t;
  }
  EXPECT_GT(ends, 50);  // many auto-resets happened along the way
}

// The pool's two wait paths (spin only, block at once) and more threads than
// cores give the one-thread results, step for step.
TEST_F(VecEnvTest, SameResultsForEveryThreadCountAndSpin) {
  const int batch = 9;
  auto reference = Make(batch, 1);
  Buffers want(layout_, batch);
  reference->ResetAll(want.View());
  struct Run {
    std::unique_ptr<VecEnv> vec;
    std::unique_ptr<Buffers> buf;
  };
  std::vector<Run> runs;
  for (int threads : {2, 4}) {
    for (int spin : {0, 2000}) {
      auto vec = Make(batch, threads, /*auto_reset=*/true,
                      /*persist=*/spin > 0, spin);
      auto buf = std::make_unique<Buffers>(layout_, batch);
      vec->ResetAll(buf->View());
      runs.push_back({std::move(vec), std::move(buf)});
    }
  }
  std::vector<int32_t> actions(batch * layout_.max_agents());
  for (int step = 0; step < 300; ++step) {
    Actions(step, &actions);
    reference->Step(actions, want.View());
    for (size_t r = 0; r < runs.size(); ++r) {
      runs[r].vec->Step(actions, runs[r].buf->View());
      ASSERT_EQ(runs[r].buf->obs, want.obs) << "run " << r << " step " << step;
      ASSERT_EQ(runs[r].buf->masks, want.masks);
      ASSERT_EQ(runs[r].buf->rewards, want.rewards);
      ASSERT_EQ(runs[r].buf->team, want.team);
      ASSERT_EQ(runs[r].buf->term, want.term);
      ASSERT_EQ(runs[r].buf->trunc, want.trunc);
    }
  }
  for (int b = 0; b < batch; ++b) {
    EXPECT_EQ(runs[0].vec->episodes_finished(b),
              reference->episodes_finished(b));
  }
}

// buffers_persist writes only the real agents' native data per Step; the
// buffers must still equal the full rewrite's, step for step, through
// auto-resets, a ResetInstance, and a switch to other (dirty) buffers.
TEST_F(VecEnvTest, PersistentBuffersMatchFullRewrite) {
  for (int threads : {1, 2}) {
    auto full = Make(5, threads);
    auto inc = Make(5, threads, true, /*persist=*/true);
    Buffers bf(layout_, 5), bi(layout_, 5), other(layout_, 5);
    full->ResetAll(bf.View());
    inc->ResetAll(bi.View());
    std::vector<int32_t> actions(5 * layout_.max_agents());
    int ends = 0;
    for (int step = 0; step < 200; ++step) {
      Actions(step, &actions);
      if (step == 60) {  // a reset of one instance into the same buffers
        full->ResetInstance(3, bf.View());
        inc->ResetInstance(3, bi.View());
      }
      if (step == 100) {
        // Other buffers holding garbage: the next Step must write them all.
        std::fill(other.obs.begin(), other.obs.end(), 7.f);
        std::fill(other.masks.begin(), other.masks.end(), uint8_t{9});
        std::fill(other.rewards.begin(), other.rewards.end(), 7.f);
      }
      Buffers& target = step >= 100 && step < 120 ? other : bi;
      if (step == 120) {  // back to bi, which is stale by now
        std::fill(bi.obs.begin(), bi.obs.end(), 5.f);
      }
      full->Step(actions, bf.View());
      inc->Step(actions, target.View());
      ASSERT_EQ(bf.obs, target.obs) << "step " << step;
      ASSERT_EQ(bf.masks, target.masks) << "step " << step;
      ASSERT_EQ(bf.rewards, target.rewards) << "step " << step;
      ASSERT_EQ(bf.team, target.team);
      ASSERT_EQ(bf.term, target.term);
      ASSERT_EQ(bf.trunc, target.trunc);
      for (uint8_t t : bf.term) ends += t;
    }
    EXPECT_GT(ends, 50) << threads << " threads";
  }
}

TEST_F(VecEnvTest, AutoResetWritesFirstObservationOfNextEpisode) {
  auto vec = Make(2, 1);
  Buffers buf(layout_, 2);
  vec->ResetAll(buf.View());
  const auto& toy = static_cast<const ToyEnv&>(vec->env(0));
  const int drawn = toy.episode_length();
  const int length = std::min(drawn, 4);  // the small task truncates at 4
  std::vector<int32_t> actions(2 * layout_.max_agents(), 2);
  const int w = layout_.obs_width(), n_max = layout_.max_agents();
  for (int t = 1; t <= length; ++t) {
    vec->Step(actions, buf.View());
    if (t < length) {
      ASSERT_EQ(buf.term[0] + buf.trunc[0], 0);
      ASSERT_EQ(buf.obs[n_max], static_cast<float>(t));  // step_count feature
    }
  }
  EXPECT_EQ(buf.term[0] + buf.trunc[0], 1);
  EXPECT_EQ(buf.trunc[0], drawn > 4 ? 1 : 0);
  EXPECT_EQ(buf.team[0], 4.f);  // reward of the final step (2 agents x 2)
  EXPECT_EQ(buf.rewards[0], 2.f);
  EXPECT_EQ(buf.obs[n_max], 0.f);  // first observation of the next episode
  EXPECT_EQ(buf.obs[n_max + 2],
            1.f);  // other's last action reset to 0 -> 0 + 1
  EXPECT_EQ(vec->env(0).step_count(), 0);
  EXPECT_EQ(vec->episodes_finished(0), 1);
  EXPECT_EQ(vec->last_episode_length(0), length);
  EXPECT_DOUBLE_EQ(vec->last_episode_return(0), 4.0 * length);
  EXPECT_EQ(vec->last_episode_info(0).deliveries,
            2);  // make_env + ResetAll reset once each
  (void)w;
}

TEST_F(VecEnvTest, WithoutAutoResetStaysTerminalUntilResetInstance) {
  auto vec = Make(2, 2, /*auto_reset=*/false);
  Buffers buf(layout_, 2);
  vec->ResetAll(buf.View());
  std::vector<int32_t> actions(2 * layout_.max_agents(), 1);
  for (int t = 0; t < 10; ++t) vec->Step(actions, buf.View());
  EXPECT_EQ(buf.term[0] + buf.trunc[0], 1);
  EXPECT_EQ(buf.team[0], 0.f);
  EXPECT_GT(vec->env(0).step_count(), 0);
  vec->ResetInstance(0, buf.View());
  EXPECT_EQ(buf.term[0] + buf.trunc[0], 0);
  EXPECT_EQ(vec->env(0).step_count(), 0);
}

TEST_F(VecEnvTest, ResetAllReseeds) {
  auto vec = Make(3, 1);
  Buffers buf(layout_, 3);
  std::vector<int32_t> actions(3 * layout_.max_agents(), 0);
  std::vector<std::vector<uint8_t>> runs;
  for (int rep = 0; rep < 2; ++rep) {
    vec->ResetAll(buf.View());
    std::vector<uint8_t> ends;
    for (int t = 0; t < 30; ++t) {
      vec->Step(actions, buf.View());
      ends.insert(ends.end(), buf.term.begin(), buf.term.end());
    }
    runs.push_back(ends);
  }
  EXPECT_EQ(runs[0], runs[1]);
}

TEST_F(VecEnvTest, StepsWithoutHeapAllocation) {
  {
    alloc_test::AllocationCounter check;  // the counter itself works
    void* p = ::operator new(16);
    ::operator delete(p);
    ASSERT_EQ(check.count(), 1);
  }
  for (int threads : {1, 3}) {
    auto vec = Make(6, threads);
    Buffers buf(layout_, 6);
    vec->ResetAll(buf.View());
    std::vector<int32_t> actions(6 * layout_.max_agents());
    alloc_test::AllocationCounter counter;
    for (int step = 0; step < 100; ++step) {  // includes many auto-resets
      Actions(step, &actions);
      vec->Step(actions, buf.View());
    }
    EXPECT_EQ(counter.count(), 0) << threads << " threads";
  }
}

// Records which thread stepped each instance, and in which order; instance 0
// (the first of the caller's slice) holds its step until another thread has
// stepped an instance of the caller's slice, i.e. until one was stolen.
struct StealLog {
  static constexpr int kBatch = 32;  // slices [0, 16) caller, [16, 32) worker
  std::atomic<int> seq{0};
  std::atomic<bool> stolen{false};
  std::thread::id caller;
  std::thread::id stepped_by[kBatch];
  int order[kBatch] = {};
};

class StealRecordingEnv : public ToyEnv {
 public:
  StealRecordingEnv(StealLog* log, int instance)
      : ToyEnv(2, 3, 100), log_(log), instance_(instance) {}
  void Step(absl::Span<const int32_t> actions, absl::Span<float> rewards,
            StepResult* result) override {
    log_->stepped_by[instance_] = std::this_thread::get_id();
    log_->order[instance_] = log_->seq.fetch_add(1);
    if (instance_ < StealLog::kBatch / 2 &&
        std::this_thread::get_id() != log_->caller) {
      log_->stolen.store(true);
    }
    if (instance_ == 0) {
      const auto deadline =
          std::chrono::steady_clock::now() + std::chrono::seconds(10);
      while (!log_->stolen.load() &&
             std::chrono::steady_clock::now() < deadline) {
        std::this_thread::sleep_for(std::chrono::microseconds(100));
      }
    }
    ToyEnv::Step(actions, rewards, result);
  }

 private:
  StealLog* log_;
  int instance_;
};

TEST(VecEnvStealTest, IdleThreadStealsFromTheBackOfASlowSlice) {
  StealLog log;
  log.caller = std::this_thread::get_id();
  Task task = MakeToyTask("steal", 2, 3);
  task.make_env = [&log](uint64_t seed,
                         uint64_t instance) -> std::unique_ptr<Env> {
    auto env =
        std::make_unique<StealRecordingEnv>(&log, static_cast<int>(instance));
    env->Seed(seed, instance);
    env->Reset();
    return env;
  };
  std::vector<const Task*> tasks = {&task};
  FamilyLayout layout = *FamilyLayout::Create(tasks, false);
  VecEnvConfig config;
  config.num_threads = 2;
  std::vector<const Task*> inst(StealLog::kBatch, &task);
  auto vec = VecEnv::Create(layout, inst, config);
  ASSERT_TRUE(vec.ok()) << vec.status();
  Buffers buf(layout, StealLog::kBatch);
  (*vec)->ResetAll(buf.View());
  std::vector<int32_t> actions(StealLog::kBatch * layout.max_agents(), 1);
  (*vec)->Step(actions, buf.View());

  ASSERT_TRUE(log.stolen.load()) << "no instance of the held slice was stolen";
  EXPECT_EQ(log.seq.load(), StealLog::kBatch);  // each instance stepped once
  // The first instance stolen from the caller's slice is from its back half
  // (a thief taking from the front would start right after instance 0's
  // chunk), and the worker stepped its own slice. (Instance 0 itself is
  // usually the caller's, but a caller descheduled right after publishing
  // the step may find every chunk of its slice stolen.)
  int first_stolen = -1;
  for (int b = 0; b < StealLog::kBatch / 2; ++b) {
    if (log.stepped_by[b] == log.caller) continue;
    if (first_stolen < 0 || log.order[b] < log.order[first_stolen])
      first_stolen = b;
  }
  ASSERT_GE(first_stolen, 0);
  EXPECT_GE(first_stolen, StealLog::kBatch / 4) << "stolen from the front";
  for (int b = StealLog::kBatch / 2; b < StealLog::kBatch; ++b)
    EXPECT_NE(log.stepped_by[b], log.caller) << "instance " << b;
}

TEST_F(VecEnvTest, RejectsTasksOutsideTheLayout) {
  Task stranger = MakeToyTask("x", 2, 3);
  std::vector<const Task*> inst = {&small_, &stranger};
  EXPECT_THAT(VecEnv::Create(layout_, inst, VecEnvConfig()),
              StatusIs(absl::StatusCode::kInvalidArgument));
  VecEnvConfig bad;
  bad.num_threads = 0;
  std::vector<const Task*> ok = {&small_};
  EXPECT_THAT(VecEnv::Create(layout_, ok, bad),
              StatusIs(absl::StatusCode::kInvalidArgument));
}

}  // namespace
}  // namespace mtmarl::envs

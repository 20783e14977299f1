// Held-out-style trials (docs/reliability.md R8): one real collect -> train ->
// eval sweep runs while its workers are SIGKILLed at random moments (half of
// the restarts with a fresh cache, the others reusing their journal and
// partial work) and the coordinator is SIGKILLed and restarted on the same
// address and data dir. Afterwards every job succeeded exactly once, there
// is one result row per (eval job, task, metric), `mtcoord check` passes,
// and the results equal those of an undisturbed run of the same sweep on a
// second coordinator. CI: >= 10 worker kills and 3 coordinator kills;
// MTMARL_REL_SCALE=slow (label slow): >= 50 worker kills and 6 coordinator
// kills. Real processes over 127.0.0.1, real SQLite.
#include <signal.h>

#include <chrono>
#include <cstdlib>
#include <fstream>
#include <map>
#include <memory>
#include <set>
#include <thread>

#include "common/rng.h"
#include "gtest/gtest.h"
#include "tests/reliability/rel_fixture.h"
#include "tests/reliability/rel_util.h"

namespace mtmarl::rel {
namespace {

using json = nlohmann::json;

bool Slow() {
  const char* s = std::getenv("MTMARL_REL_SCALE");
  return s != nullptr && std::string(s) == "slow";
}

// Two datasets x two seeds = 4 cells: 2 collect, 4 train, 4 eval jobs (slow:
// three datasets x four seeds = 12 cells, so that 50 kills keep hitting
// running jobs).
std::string Sweep() {
  return std::string("name: chaos\nenv: lbf\nalgorithms: [bc]\n") +
         (Slow() ? "seeds: [0, 1, 2, 3]\n" : "seeds: [0, 1]\n") +
         "train_tasks: [8x8-2p-2f]\ntest_tasks: [12x12-4p-5f]\n" +
         (Slow() ? "dataset: {rollouts: [24, 28, 32], quality: all}\n"
                 : "dataset: {rollouts: [24, 28], quality: all}\n") +
         "collect: {episodes_per_rollout: 2}\n"
         "model: {embed_dim: 16, heads: 1, blocks: 1}\n" +
         "train: {updates: 600, batch_size: 16, seq_len: 10, eval_every: 30, "
         "eval_episodes: 2, checkpoint_every: 30}\n"
         "eval: {episodes: 64, checkpoint: best, on: [test]}\n"
         "retries: {errors: 0, lost: 1000}\n";
}

// "eval job, task, metric" -> value. Job ids are content-addressed, so both
// runs name the same jobs.
using Results = std::map<std::string, double>;

Results RawResults(const std::string& addr, const std::string& sweep,
                   int* rows) {
  Results out;
  json raw = CtlAt(addr, {"results", "--sweep", sweep, "--raw"});
  *rows = raw.is_array() ? static_cast<int>(raw.size()) : -1;
  if (!raw.is_array()) return out;
  for (const auto& r : raw) {
    for (const char* metric : {"return", "normalized"}) {
      out[r.value("job", "") + " " + r.value("task", "") + " " + metric] =
          r.value(metric, NAN);
    }
  }
  return out;
}

class ChaosTest : public CoordinatorTest {
 protected:
  void SetUp() override {
    ASSERT_NO_FATAL_FAILURE(MakeRoot("rel-chaos"));
    ASSERT_NO_FATAL_FAILURE(StartCoordinator());
  }
  void TearDown() override {
    for (auto& w : workers_) w->Signal(SIGKILL);
    calm_worker_.Signal(SIGKILL);
    calm_coord_.Signal(SIGTERM);
    calm_coord_.Wait(10);
    CoordinatorTest::TearDown();
  }

  std::string Submit(const std::string& addr) {
    const std::string file = root_ + "/sweep.yaml";
    std::ofstream(file) << Sweep();
    json sub = CtlAt(addr, {"submit", file});
    return sub.is_object() ? sub.value("sweep_id", "") : "";
  }
  bool AllSucceeded(const std::string& addr, const std::string& sweep) {
    auto states = JobStates(addr, sweep);
    if (states.empty()) return false;
    for (const auto& [id, state] : states)
      if (state != "SUCCEEDED") return false;
    return true;
  }
  void StartSlot(int i, bool fresh_cache) {
    if (fresh_cache) ++generation_[i];
    const std::string name = "w" + std::to_string(i);
    ASSERT_TRUE(StartWorker(
        workers_[i].get(), addr_, name,
        root_ + "/cache-" + name + "-" + std::to_string(generation_[i]),
        root_ + "/" + name + ".log", "gpu,cpu", {"--device", "cpu"}));
  }

  std::vector<std::unique_ptr<Child>> workers_;
  std::vector<int> generation_;
  Child calm_coord_, calm_worker_;
};

TEST_F(ChaosTest, WorkerAndCoordinatorKillsLeaveTheUndisturbedResults) {
  const int worker_kills = Slow() ? 50 : 10;
  const int coordinator_kills = Slow() ? 6 : 3;
  Rng rng(Slow() ? 2027 : 11, 3);

  // The undisturbed run: a second coordinator, one worker, no kills.
  const std::string calm_addr =
      StartCoord(&calm_coord_, root_ + "/calm-coord", "127.0.0.1:0",
                 root_ + "/calm-coord.log", FastCoordFlags());
  ASSERT_FALSE(calm_addr.empty()) << Tail(root_ + "/calm-coord.log");
  const std::string calm_sweep = Submit(calm_addr);
  ASSERT_FALSE(calm_sweep.empty());
  ASSERT_TRUE(StartWorker(&calm_worker_, calm_addr, "calm",
                          root_ + "/cache-calm", root_ + "/calm.log", "gpu,cpu",
                          {"--device", "cpu"}));

  // The disturbed run, at the same time.
  const std::string sweep = Submit(addr_);
  ASSERT_FALSE(sweep.empty());
  for (int i = 0; i < 2; ++i) {
    workers_.push_back(std::make_unique<Child>());
    generation_.push_back(0);
    ASSERT_NO_FATAL_FAILURE(StartSlot(i, false));
  }
  const int total = worker_kills + coordinator_kills;
  std::set<int> coordinator_turns;  // spread over the plan
  for (int k = 1; k <= coordinator_kills; ++k)
    coordinator_turns.insert(k * total / (coordinator_kills + 1));
  int worker_killed = 0, coordinator_killed = 0, killed_while_running = 0;
  for (int turn = 0; turn < total; ++turn) {
    std::this_thread::sleep_for(std::chrono::milliseconds(
        static_cast<int>((0.3 + rng.Uniform() * 2.2) * 1000)));
    if (coordinator_turns.count(turn)) {
      coord_.Signal(SIGKILL);
      ++coordinator_killed;
      std::this_thread::sleep_for(
          std::chrono::milliseconds(static_cast<int>(rng.Uniform() * 1500)));
      const std::string again =
          StartCoord(&coord_, root_ + "/coord", addr_, root_ + "/coord.log",
                     FastCoordFlags());
      ASSERT_EQ(again, addr_) << Tail(root_ + "/coord.log");
      continue;
    }
    // Kill a worker that runs a job when there is one (jobs are short: a
    // blind pick often hits an idle worker), else any.
    json running =
        CtlAt(addr_, {"jobs", "--sweep", sweep, "--state", "running"});
    std::vector<int> busy;
    for (const auto& j : running.is_array() ? running : json::array()) {
      for (int w = 0; w < static_cast<int>(workers_.size()); ++w) {
        if (j.value("worker", "") == "w" + std::to_string(w)) busy.push_back(w);
      }
    }
    const int i = busy.empty() ? static_cast<int>(rng.Below(workers_.size()))
                               : busy[rng.Below(busy.size())];
    for (int w : busy) killed_while_running += w == i;
    workers_[i]->Signal(SIGKILL);
    ++worker_killed;
    ASSERT_NO_FATAL_FAILURE(StartSlot(i, rng.Bernoulli(0.5)));
  }
  ASSERT_TRUE(e2e::WaitFor([&] { return AllSucceeded(addr_, sweep); }, 600))
      << CtlAt(addr_, {"jobs", "--sweep", sweep}).dump()
      << Tail(root_ + "/w0.log");
  ASSERT_TRUE(
      e2e::WaitFor([&] { return AllSucceeded(calm_addr, calm_sweep); }, 600))
      << CtlAt(calm_addr, {"jobs", "--sweep", calm_sweep}).dump()
      << Tail(root_ + "/calm.log");
  EXPECT_GE(worker_killed, worker_kills);
  EXPECT_EQ(coordinator_killed, coordinator_kills);
  // Kills must hit running jobs (collect, train, eval) for the trial to
  // mean anything.
  EXPECT_GE(killed_while_running, 3);

  const int lost =
      ExpectExactlyOnce(addr_, sweep, {"collect", "train", "eval"});
  int rows = 0, calm_rows = 0;
  const Results results = RawResults(addr_, sweep, &rows);
  const Results calm = RawResults(calm_addr, calm_sweep, &calm_rows);
  // One raw row per (eval job, task): a cell has 1 test task; no duplicates.
  const int cells = Slow() ? 12 : 4;
  EXPECT_EQ(rows, cells);
  EXPECT_EQ(calm_rows, cells);
  EXPECT_EQ(results, calm);
  std::printf(
      "chaos: %d worker kills (%d with a job running), %d coordinator kills, "
      "%d LOST attempts, %zu result values compared with the undisturbed run\n",
      worker_killed, killed_while_running, coordinator_killed, lost,
      results.size());
  RecordProperty("worker_kills", worker_killed);
  RecordProperty("coordinator_kills", coordinator_killed);
  RecordProperty("lost_attempts", lost);

  StopCoordinatorAndCheck();
}

}  // namespace
}  // namespace mtmarl::rel

// R1 (docs/reliability.md): mtworker processes are killed with SIGKILL at
// random moments (right after start, while collecting, while uploading, while
// reporting, while idle) and restarted, over many trials; afterwards every
// job has ended SUCCEEDED exactly once (one EXITED_OK attempt, one output)
// and nothing FAILED. Real mtcoord / mtworker / mtctl processes, 127.0.0.1,
// real SQLite. Also: a worker stalled (SIGSTOP) past its lease TTL loses
// the job without a double write. MTMARL_REL_SCALE=slow (ctest label slow) runs
// more jobs and kills.
#include <signal.h>

#include <chrono>
#include <cstdlib>
#include <fstream>
#include <memory>
#include <set>
#include <thread>

#include "envs/common/file_util.h"
#include "envs/common/rng.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "tests/reliability/rel_util.h"

namespace mtmarl::rel {
namespace {

using json = nlohmann::json;

bool Slow() {
  const char* s = std::getenv("MTMARL_REL_SCALE");
  return s != nullptr && std::string(s) == "slow";
}

// `collect_jobs` collect jobs on LBF 8x8-2p-2f (one per dataset size), each
// a couple of seconds of work; train/eval of the same cells are tiny.
std::string Sweep(const std::string& name, int collect_jobs, int base = 30) {
  std::string rollouts;
  for (int i = 0; i < collect_jobs; ++i)
    rollouts += (i ? ", " : "") + std::to_string(base + 4 * i);
  return "name: " + name +
         "\nenv: lbf\nalgorithms: [bc]\nseeds: [0]\n"
         "train_tasks: [8x8-2p-2f]\ntest_tasks: [12x12-4p-5f]\n"
         "dataset: {rollouts: [" +
         rollouts +
         "], quality: all}\n"
         "collect: {episodes_per_rollout: 2}\n"
         "model: {embed_dim: 16, heads: 1, blocks: 1}\n"
         "train: {updates: 40, batch_size: 8, seq_len: 10, eval_every: 20, "
         "eval_episodes: 2, checkpoint_every: 10}\n"
         "eval: {episodes: 4, checkpoint: best, on: [test]}\n"
         "retries: {errors: 10, lost: 200}\n";
}

class WorkerKillTest : public ::testing::Test {
 protected:
  void SetUp() override {
    auto dir = MakeTempDir("rel-r1");
    ASSERT_TRUE(dir.ok());
    root_ = *dir;
    ::setenv("HOME", root_.c_str(), 1);
    addr_ = StartCoord(&coord_, root_ + "/coord", "127.0.0.1:0",
                       root_ + "/coord.log", FastCoordFlags());
    ASSERT_FALSE(addr_.empty()) << Tail(root_ + "/coord.log");
  }
  void TearDown() override {
    for (auto& w : workers_) w->Signal(SIGKILL);
    coord_.Signal(SIGTERM);
    coord_.Wait(10);
    if (!HasFailure()) (void)RemoveAll(root_);
  }

  std::string Submit(const std::string& yaml) {
    const std::string file = root_ + "/sweep.yaml";
    std::ofstream(file) << yaml;
    e2e::RunResult raw;
    json sub = CtlAt(addr_, {"submit", file}, &raw);
    EXPECT_TRUE(sub.is_object()) << raw.err;
    return sub.is_object() ? sub["sweep_id"].get<std::string>() : "";
  }

  void StartWorkerSlot(int i, bool fresh_cache) {
    if (fresh_cache) ++generation_[i];
    const std::string name = "w" + std::to_string(i);
    const std::string cache =
        root_ + "/cache-" + name + "-" + std::to_string(generation_[i]);
    ASSERT_TRUE(StartWorker(workers_[i].get(), addr_, name, cache,
                            root_ + "/" + name + ".log", "gpu,cpu",
                            {"--device", "cpu"}));
    started_[i] = std::chrono::steady_clock::now();
  }

  // Kills a random worker at random moments `kills` times (restarting it,
  // half the time with a fresh cache), then lets the workers finish until
  // every job of `kinds` in `sweep` SUCCEEDED. Returns false on timeout.
  bool RunWithKills(const std::string& sweep,
                    const std::set<std::string>& kinds, int kills,
                    double finish_timeout_s, uint64_t seed) {
    Rng rng(seed, 1);
    for (int i = 0; i < kSlots; ++i) {
      workers_.push_back(std::make_unique<Child>());
      generation_.push_back(0);
      started_.emplace_back();
      StartWorkerSlot(i, false);
    }
    for (int k = 0; k < kills; ++k) {
      // Mostly short delays, so startup and mid-job moments are both hit.
      const double delay =
          rng.Bernoulli(0.3) ? rng.Uniform() * 0.4 : 0.2 + rng.Uniform() * 2.5;
      std::this_thread::sleep_for(
          std::chrono::milliseconds(static_cast<int>(delay * 1000)));
      const int i = static_cast<int>(rng.Below(kSlots));
      const std::string name = "w" + std::to_string(i);
      const double age = std::chrono::duration<double>(
                             std::chrono::steady_clock::now() - started_[i])
                             .count();
      // What was it doing? (best effort: the coordinator's view)
      json jobs =
          CtlAt(addr_, {"jobs", "--sweep", sweep, "--state", "leased,running"});
      std::string moment = age < 0.5 ? "startup" : "idle";
      if (jobs.is_array()) {
        for (const auto& j : jobs) {
          if (j["worker"] == name)
            moment = "mid-" + j["kind"].get<std::string>();
        }
      }
      workers_[i]->Signal(SIGKILL);
      ++kill_moments_[moment];
      ++total_kills_;
      StartWorkerSlot(i, rng.Bernoulli(0.5));
      if (AllSucceeded(sweep, kinds)) break;
    }
    return e2e::WaitFor([&] { return AllSucceeded(sweep, kinds); },
                        finish_timeout_s);
  }

  bool AllSucceeded(const std::string& sweep,
                    const std::set<std::string>& kinds) {
    json jobs = CtlAt(addr_, {"jobs", "--sweep", sweep});
    if (!jobs.is_array() || jobs.empty()) return false;
    for (const auto& j : jobs) {
      if (kinds.count(j["kind"]) && j["state"] != "SUCCEEDED") return false;
    }
    return true;
  }

  // Every job of `kinds`: SUCCEEDED, exactly one EXITED_OK attempt, the
  // other attempts LOST (never a second success, never FAILED).
  void CheckExactlyOnce(const std::string& sweep,
                        const std::set<std::string>& kinds, int* lost) {
    json jobs = CtlAt(addr_, {"jobs", "--sweep", sweep});
    ASSERT_TRUE(jobs.is_array());
    for (const auto& j : jobs) {
      if (!kinds.count(j["kind"])) continue;
      const std::string id = j["job"];
      EXPECT_EQ(j["state"], "SUCCEEDED") << id;
      json detail = CtlAt(addr_, {"job", id});
      ASSERT_TRUE(detail.is_object()) << id;
      int ok = 0;
      for (const auto& a : detail["attempts"]) {
        const std::string outcome = a["outcome"];
        if (outcome == "EXITED_OK") ++ok;
        if (outcome == "LOST") ++*lost;
        EXPECT_THAT(outcome, ::testing::AnyOf("EXITED_OK", "LOST", "PREEMPTED"))
            << id << " attempt " << a["attempt"];
      }
      EXPECT_EQ(ok, 1) << id << ": " << detail["attempts"].dump();
      if (j["kind"] == "collect") {
        ASSERT_EQ(detail["outputs"].size(), 1u) << id;
        EXPECT_EQ(detail["outputs"][0]["name"], "dataset");
      }
    }
  }

  std::string Report() const {
    std::string s = "kills " + std::to_string(total_kills_) + " (";
    for (const auto& [m, n] : kill_moments_)
      s += m + " " + std::to_string(n) + ", ";
    return s + ")";
  }

  static constexpr int kSlots = 2;
  std::string root_, addr_;
  Child coord_;
  std::vector<std::unique_ptr<Child>> workers_;
  std::vector<int> generation_;
  std::vector<std::chrono::steady_clock::time_point> started_;
  std::map<std::string, int> kill_moments_;
  int total_kills_ = 0;
};

TEST_F(WorkerKillTest, CollectJobsSucceedExactlyOnceUnderRandomKills) {
  const int jobs = Slow() ? 48 : 8;
  const int kills = Slow() ? 80 : 14;
  const std::string sweep = Submit(Sweep("r1-collect", jobs));
  ASSERT_FALSE(sweep.empty());
  const bool done = RunWithKills(sweep, {"collect"}, kills, 180, 20261212);
  ASSERT_TRUE(done) << JobStates(addr_, sweep).size() << " jobs; "
                    << CtlAt(addr_, {"jobs", "--sweep", sweep}).dump()
                    << Tail(root_ + "/w0.log");
  int lost = 0;
  CheckExactlyOnce(sweep, {"collect"}, &lost);
  std::printf("R1 collect: %d jobs, %s, %d LOST attempts\n", jobs,
              Report().c_str(), lost);
  RecordProperty("kills", total_kills_);
  RecordProperty("lost_attempts", lost);
  // Kills did land on running jobs (the test would be empty otherwise).
  EXPECT_GT(kill_moments_["mid-collect"], 0) << Report();
  EXPECT_GT(lost, 0) << Report();
  // The index is intact.
  coord_.Signal(SIGTERM);
  ASSERT_EQ(coord_.Wait(20), 0);
  e2e::RunResult check = e2e::RunProgram(
      {e2e::Bin("mtcoord"), "check", "--data-dir", root_ + "/coord"});
  EXPECT_EQ(check.exit_code, 0) << check.out << check.err;
}

// Stalled worker (orchestration.md §3 "network partition"): a worker holding
// a job is SIGSTOPped for longer than the lease TTL; the lease is LOST and
// the job re-leased to another worker; after SIGCONT the stalled worker's
// late calls are stale (FAILED_PRECONDITION): it abandons the job, reports
// nothing, and keeps serving. The job ends with exactly one success.
TEST_F(WorkerKillTest, StalledWorkerLosesItsLeaseAndDoesNotWriteTwice) {
  const std::string sweep = Submit(Sweep("r1-stall", 2, 300));
  ASSERT_FALSE(sweep.empty());
  for (int i = 0; i < 2; ++i) {
    workers_.push_back(std::make_unique<Child>());
    generation_.push_back(0);
    started_.emplace_back();
  }
  StartWorkerSlot(0, false);
  std::string job;
  ASSERT_TRUE(e2e::WaitFor(
      [&] {
        json j = CtlAt(addr_, {"jobs", "--sweep", sweep, "--state", "running"});
        if (!j.is_array() || j.empty()) return false;
        job = j[0]["job"];
        return j[0]["worker"] == "w0";
      },
      60));
  ASSERT_TRUE(workers_[0]->Signal(SIGSTOP));
  StartWorkerSlot(1, false);
  // Re-leased to w1 after the TTL.
  const bool moved = e2e::WaitFor(
      [&] {
        json d = CtlAt(addr_, {"job", job});
        return d.is_object() && d["job"]["worker_id"] == "w1";
      },
      60);
  ::kill(workers_[0]->pid(), SIGCONT);
  ASSERT_TRUE(moved) << CtlAt(addr_, {"job", job}).dump();
  ASSERT_TRUE(
      e2e::WaitFor([&] { return AllSucceeded(sweep, {"collect"}); }, 120))
      << CtlAt(addr_, {"jobs", "--sweep", sweep}).dump();
  json d = CtlAt(addr_, {"job", job});
  ASSERT_TRUE(d.is_object());
  int ok = 0;
  std::string w0_outcome;
  for (const auto& a : d["attempts"]) {
    if (a["outcome"] == "EXITED_OK") {
      ++ok;
      EXPECT_EQ(a["worker_id"], "w1") << d["attempts"].dump();
    }
    if (a["worker_id"] == "w0") w0_outcome = a["outcome"];
  }
  EXPECT_EQ(ok, 1) << d["attempts"].dump();
  EXPECT_EQ(w0_outcome, "LOST") << d["attempts"].dump();
  EXPECT_EQ(d["outputs"].size(), 1u) << d["outputs"].dump();
  // The stalled worker survived and is back in the pool.
  std::this_thread::sleep_for(std::chrono::seconds(2));
  EXPECT_TRUE(workers_[0]->Alive()) << Tail(root_ + "/w0.log");
}

// Mid-train and mid-eval kills: needs an mtworker that runs train and eval
// jobs (docs/local-cluster.md "Job kinds"); skipped while it does not.
TEST_F(WorkerKillTest, TrainAndEvalSucceedExactlyOnceAndResultsMatchCells) {
  const int cells = Slow() ? 4 : 2;
  const std::string sweep = Submit(Sweep("r1-train-eval", cells));
  ASSERT_FALSE(sweep.empty());
  // Collect without kills first, then see whether a worker takes train jobs.
  workers_.push_back(std::make_unique<Child>());
  generation_.push_back(0);
  started_.emplace_back();
  StartWorkerSlot(0, false);
  ASSERT_TRUE(
      e2e::WaitFor([&] { return AllSucceeded(sweep, {"collect"}); }, 120));
  const bool takes_train = e2e::WaitFor(
      [&] {
        json t = CtlAt(addr_, {"jobs", "--sweep", sweep, "--kind", "train"});
        if (!t.is_array()) return false;
        for (const auto& j : t)
          if (j["state"] != "QUEUED") return true;
        return false;
      },
      10);
  workers_[0]->Signal(SIGKILL);
  workers_.clear();
  generation_.clear();
  started_.clear();
  if (!takes_train) {
    GTEST_SKIP() << "this mtworker does not run train jobs yet";
  }
  const bool done = RunWithKills(sweep, {"collect", "train", "eval"},
                                 Slow() ? 60 : 12, 300, 7);
  ASSERT_TRUE(done) << CtlAt(addr_, {"jobs", "--sweep", sweep}).dump();
  int lost = 0;
  CheckExactlyOnce(sweep, {"collect", "train", "eval"}, &lost);
  std::printf("R1 train+eval: %d cells, %s, %d LOST attempts\n", cells,
              Report().c_str(), lost);
  // One result row per cell (held-out task, metric return), no duplicates.
  json raw = CtlAt(
      addr_, {"results", "--sweep", sweep, "--raw", "--metric", "return"});
  ASSERT_TRUE(raw.is_array());
  std::set<std::string> evals;
  for (const auto& r : raw) evals.insert(r.value("job", ""));
  EXPECT_EQ(raw.size(), static_cast<size_t>(cells)) << raw.dump();
  EXPECT_EQ(evals.size(), static_cast<size_t>(cells));
}

}  // namespace
}  // namespace mtmarl::rel

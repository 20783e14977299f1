// R1 (docs/reliability.md): mtworker processes are killed with SIGKILL at
// random moments (right after start, while collecting, while uploading, while
// reporting, while idle) and restarted, over many trials; afterwards every
// job has ended SUCCEEDED exactly once (one EXITED_OK attempt, one output)
// and nothing FAILED. Real mtcoord / mtworker / mtctl processes, 127.0.0.1,
// real SQLite. Also: a worker stalled (SIGSTOP) past its lease TTL loses
// the job without a double write. MTMARL_REL_SCALE=slow (ctest label slow) runs
// more jobs and kills.
#include <dirent.h>
#include <signal.h>
#include <sys/stat.h>

#include <chrono>
#include <cstdlib>
#include <fstream>
#include <memory>
#include <set>
#include <thread>

#include "common/file_util.h"
#include "common/rng.h"
#include "gmock/gmock.h"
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

// `collect_jobs` collect jobs on LBF 8x8-2p-2f (one per dataset size), each
// a couple of seconds of work; train/eval of the same cells are tiny.
std::string Sweep(const std::string& name, int collect_jobs, int base = 30,
                  int eval_episodes = 4, int updates = 40) {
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
         "train: {updates: " +
         std::to_string(updates) +
         ", batch_size: 8, seq_len: 10, eval_every: " +
         std::to_string(updates / 2) +
         ", eval_episodes: 2, checkpoint_every: " +
         std::to_string(updates / 4) +
         "}\n"
         "eval: {episodes: " +
         std::to_string(eval_episodes) +
         ", checkpoint: best, on: [test]}\n"
         "retries: {errors: 10, lost: 200}\n";
}

class WorkerKillTest : public CoordinatorTest {
 protected:
  void SetUp() override {
    ASSERT_NO_FATAL_FAILURE(MakeRoot("rel-r1"));
    ASSERT_NO_FATAL_FAILURE(StartCoordinator());
  }
  void TearDown() override {
    for (auto& w : workers_) w->Signal(SIGKILL);
    CoordinatorTest::TearDown();
  }

  std::string Submit(const std::string& yaml) {
    const std::string file = root_ + "/sweep.yaml";
    std::ofstream(file) << yaml;
    e2e::RunResult raw;
    json sub = CtlAt(addr_, {"submit", file}, &raw);
    EXPECT_TRUE(sub.is_object()) << raw.err;
    return sub.is_object() ? sub["sweep_id"].get<std::string>() : "";
  }

  void AddSlots(int n) {
    for (int i = 0; i < n; ++i) {
      workers_.push_back(std::make_unique<Child>());
      generation_.push_back(0);
      started_.emplace_back();
      started_wall_ns_.push_back(0);
      cache_.emplace_back();
    }
  }

  void StartWorkerSlot(int i, bool fresh_cache) {
    if (fresh_cache) ++generation_[i];
    const std::string name = "w" + std::to_string(i);
    cache_[i] = root_ + "/cache-" + name + "-" + std::to_string(generation_[i]);
    ASSERT_TRUE(StartWorker(workers_[i].get(), addr_, name, cache_[i],
                            root_ + "/" + name + ".log", "gpu,cpu",
                            {"--device", "cpu"}));
    started_[i] = std::chrono::steady_clock::now();
    started_wall_ns_[i] =
        std::chrono::duration_cast<std::chrono::nanoseconds>(
            std::chrono::system_clock::now().time_since_epoch())
            .count();
  }

  double Age(int i) const {
    return std::chrono::duration<double>(std::chrono::steady_clock::now() -
                                         started_[i])
        .count();
  }

  // Jobs of `sweep` the coordinator sees LEASED / RUNNING on our slots.
  struct Held {
    std::string job, kind, state, worker, progress;
    int slot = -1;
  };
  std::vector<Held> HeldJobs(const std::string& sweep) {
    std::vector<Held> out;
    json jobs =
        CtlAt(addr_, {"jobs", "--sweep", sweep, "--state", "leased,running"});
    if (!jobs.is_array()) return out;
    for (const auto& j : jobs) {
      Held h;
      h.job = j.value("job", "");
      h.kind = j.value("kind", "");
      h.state = j.value("state", "");
      h.worker = j.value("worker", "");
      h.progress = j.value("progress", "");
      for (int i = 0; i < static_cast<int>(workers_.size()); ++i)
        if (h.worker == "w" + std::to_string(i)) h.slot = i;
      if (h.slot >= 0) out.push_back(h);
    }
    return out;
  }

  // SIGKILLs slot i, counts the kill as `moment`, restarts it (half the time
  // with a fresh cache, otherwise its journal and partial work are reused).
  void KillAndRestart(int i, const std::string& moment, Rng& rng) {
    workers_[i]->Signal(SIGKILL);
    ++kill_moments_[moment];
    ++total_kills_;
    last_restarted_ = i;
    StartWorkerSlot(i, rng.Bernoulli(0.5));
  }

  // A random delay and slot, classified afterwards by what the coordinator
  // saw the worker doing.
  void KillRandom(const std::string& sweep, Rng& rng) {
    const double delay =
        rng.Bernoulli(0.3) ? rng.Uniform() * 0.4 : 0.2 + rng.Uniform() * 2.5;
    std::this_thread::sleep_for(
        std::chrono::milliseconds(static_cast<int>(delay * 1000)));
    const int i = static_cast<int>(rng.Below(workers_.size()));
    std::string moment = Age(i) < 0.5 ? "startup" : "idle";
    for (const auto& h : HeldJobs(sweep))
      if (h.slot == i && moment != "startup") moment = "mid-" + h.kind;
    KillAndRestart(i, moment, rng);
  }

  // Kills the slot restarted last 0.05-0.45 s after its start (restarting it
  // first if it is older than that).
  void KillAtStartup(const std::string& sweep, Rng& rng) {
    int i = last_restarted_ >= 0 ? last_restarted_
                                 : static_cast<int>(rng.Below(workers_.size()));
    if (Age(i) > 0.3) {
      workers_[i]->Signal(SIGKILL);
      ++unplanned_restarts_;
      StartWorkerSlot(i, rng.Bernoulli(0.5));
    }
    const double at = 0.05 + rng.Uniform() * 0.4;
    while (Age(i) < at)
      std::this_thread::sleep_for(std::chrono::milliseconds(5));
    ASSERT_LT(Age(i), 0.5);
    KillAndRestart(i, "startup", rng);
  }

  // Waits (up to timeout_s) until a `kind` job is RUNNING on one of our
  // slots (heartbeat received: the runner is at work; for collect / train
  // also with progress > 0), waits a random 0-0.3 s, confirms it still runs
  // there and kills that worker. False if the moment never came.
  bool KillMidJob(const std::string& sweep, const std::string& kind, Rng& rng,
                  double timeout_s) {
    const auto deadline =
        std::chrono::steady_clock::now() +
        std::chrono::milliseconds(static_cast<int64_t>(timeout_s * 1000));
    auto busy = [&](const Held& h) {
      if (h.kind != kind || h.state != "RUNNING" || Age(h.slot) < 0.5)
        return false;
      if (kind == "eval") return true;
      return !h.progress.empty() && h.progress.rfind("0/", 0) != 0;
    };
    while (std::chrono::steady_clock::now() < deadline) {
      std::vector<Held> cand;
      for (const auto& h : HeldJobs(sweep))
        if (busy(h)) cand.push_back(h);
      if (!cand.empty()) {
        const Held pick = cand[rng.Below(cand.size())];
        std::this_thread::sleep_for(
            std::chrono::milliseconds(static_cast<int>(rng.Uniform() * 300)));
        for (const auto& h : HeldJobs(sweep)) {
          if (h.job == pick.job && h.slot == pick.slot && busy(h)) {
            observed_.push_back(kind + " " + h.job.substr(0, 12) + " at " +
                                h.progress);
            KillAndRestart(h.slot, "mid-" + kind, rng);
            return true;
          }
        }
        continue;
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(100));
    }
    return false;
  }

  // Kills the worker that is packing / uploading / reporting a collected
  // dataset: its work/<job>/dataset.tar was written by the running process
  // (after its start) and the coordinator still has the job on it. Counts
  // whether upload bytes were in flight (a .part file on the coordinator).
  bool KillMidUpload(const std::string& sweep, Rng& rng, double timeout_s) {
    const auto deadline =
        std::chrono::steady_clock::now() +
        std::chrono::milliseconds(static_cast<int64_t>(timeout_s * 1000));
    std::vector<Held> held;
    auto refreshed = std::chrono::steady_clock::time_point();
    while (std::chrono::steady_clock::now() < deadline) {
      if (std::chrono::steady_clock::now() - refreshed >
          std::chrono::milliseconds(500)) {
        held = HeldJobs(sweep);
        refreshed = std::chrono::steady_clock::now();
      }
      for (const auto& h : held) {
        if (h.kind != "collect") continue;
        struct stat st;
        const std::string tar =
            cache_[h.slot] + "/work/" + h.job + "/dataset.tar";
        if (::stat(tar.c_str(), &st) != 0) continue;
        const int64_t mtime_ns =
            static_cast<int64_t>(st.st_mtim.tv_sec) * 1000000000 +
            st.st_mtim.tv_nsec;
        if (mtime_ns < started_wall_ns_[h.slot]) continue;
        const bool streaming = PartialUploadPresent();
        KillAndRestart(h.slot, "mid-upload", rng);
        if (streaming) ++uploads_cut_in_flight_;
        return true;
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(2));
    }
    return false;
  }

  bool PartialUploadPresent() const {
    DIR* d = ::opendir((root_ + "/coord/uploads").c_str());
    if (d == nullptr) return false;
    bool found = false;
    while (dirent* e = ::readdir(d)) {
      if (std::string(e->d_name).find(".part") != std::string::npos)
        found = true;
    }
    ::closedir(d);
    return found;
  }

  // Runs the plan of aimed kills (moments: "random", "startup",
  // "mid-collect", "mid-train", "mid-eval", "mid-upload"; cycled until
  // `kills` were attempted or every job of `kinds` SUCCEEDED), then lets the
  // workers finish. Returns false on timeout.
  bool RunWithKills(const std::string& sweep,
                    const std::set<std::string>& kinds,
                    const std::vector<std::string>& plan, int kills,
                    double finish_timeout_s, uint64_t seed) {
    Rng rng(seed, 1);
    const int first = static_cast<int>(workers_.size());
    AddSlots(kSlots - first);
    for (int i = first; i < kSlots; ++i) StartWorkerSlot(i, false);
    for (int k = 0; k < kills; ++k) {
      const std::string& aim = plan[k % plan.size()];
      if (aim == "random") {
        KillRandom(sweep, rng);
      } else if (aim == "startup") {
        KillAtStartup(sweep, rng);
      } else if (aim == "mid-upload") {
        if (!KillMidUpload(sweep, rng, 30)) ++missed_[aim];
      } else {
        if (!KillMidJob(sweep, aim.substr(4), rng, 120)) ++missed_[aim];
      }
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

  void CheckExactlyOnce(const std::string& sweep,
                        const std::set<std::string>& kinds, int* lost) {
    *lost += ExpectExactlyOnce(addr_, sweep, kinds);
  }

  std::string Report() const {
    std::string s = "kills " + std::to_string(total_kills_) + " (";
    for (const auto& [m, n] : kill_moments_)
      s += m + " " + std::to_string(n) + ", ";
    s += "uploads cut with bytes in flight " +
         std::to_string(uploads_cut_in_flight_) + ")";
    for (const auto& [m, n] : missed_)
      s += ", " + m + " not reached " + std::to_string(n) + "x";
    if (unplanned_restarts_ > 0)
      s += ", extra restarts before a startup kill " +
           std::to_string(unplanned_restarts_);
    return s;
  }

  static constexpr int kSlots = 2;
  std::vector<std::unique_ptr<Child>> workers_;
  std::vector<int> generation_;
  std::vector<std::chrono::steady_clock::time_point> started_;
  std::vector<int64_t> started_wall_ns_;
  std::vector<std::string> cache_;
  std::map<std::string, int> kill_moments_, missed_;
  std::vector<std::string> observed_;
  int total_kills_ = 0, uploads_cut_in_flight_ = 0, unplanned_restarts_ = 0;
  int last_restarted_ = -1;
};

TEST_F(WorkerKillTest, CollectJobsSucceedExactlyOnceUnderRandomKills) {
  const int jobs = Slow() ? 48 : 8;
  const int kills = Slow() ? 80 : 14;
  // 120+ rollouts per job: long enough that planned kills land mid-collect
  // even on an idle machine (30 was done before the kills on a quiet one).
  const std::string sweep = Submit(Sweep("r1-collect", jobs, 120));
  ASSERT_FALSE(sweep.empty());
  const bool done =
      RunWithKills(sweep, {"collect"},
                   {"random", "mid-upload", "startup", "mid-collect", "random"},
                   kills, 300, 20261212);
  ASSERT_TRUE(done) << JobStates(addr_, sweep).size() << " jobs; "
                    << CtlAt(addr_, {"jobs", "--sweep", sweep}).dump()
                    << Tail(root_ + "/w0.log");
  int lost = 0;
  CheckExactlyOnce(sweep, {"collect"}, &lost);
  std::printf("R1 collect: %d jobs, %s, %d LOST attempts\n", jobs,
              Report().c_str(), lost);
  RecordProperty("kills", total_kills_);
  RecordProperty("lost_attempts", lost);
  // Each moment was really hit (the test would be empty otherwise).
  EXPECT_GT(kill_moments_["mid-collect"], 0) << Report();
  EXPECT_GT(kill_moments_["mid-upload"], 0) << Report();
  EXPECT_GT(kill_moments_["startup"], 0) << Report();
  EXPECT_GT(lost, 0) << Report();
  // The index is intact.
  StopCoordinatorAndCheck();
}

// Stalled worker (a network partition; docs/reliability.md): a worker holding a
// job is SIGSTOPped for longer than the lease TTL; the lease is LOST and the
// job re-leased to another worker; after SIGCONT the stalled worker's late
// calls are stale (FAILED_PRECONDITION): it abandons the job, reports nothing,
// and keeps serving. The job ends with exactly one success.
TEST_F(WorkerKillTest, StalledWorkerLosesItsLeaseAndDoesNotWriteTwice) {
  const std::string sweep = Submit(Sweep("r1-stall", 2, 300));
  ASSERT_FALSE(sweep.empty());
  AddSlots(2);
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

// Mid-train and mid-eval kills (plus startup, mid-collect, mid-upload) on a
// sweep that runs collect -> train -> eval: each aimed moment is waited for
// (the job RUNNING on the killed worker, with progress for train) before the
// kill. Every job SUCCEEDED exactly once and the results table has one
// `return` row per cell. Needs an mtworker with the training core
// (docs/local-cluster.md "Job kinds"); skipped in a build without it, and a
// failure in a build with it when no train job is leased.
TEST_F(WorkerKillTest, TrainAndEvalSucceedExactlyOnceAndResultsMatchCells) {
  const int cells = Slow() ? 4 : 2;
  // Train (200 updates) and eval (3000 episodes) jobs long enough to be seen
  // RUNNING and killed (a few seconds each on an idle core).
  const std::string sweep =
      Submit(Sweep("r1-train-eval", cells, 30, 3000, 200));
  ASSERT_FALSE(sweep.empty());
  // Does this mtworker run train jobs? (one worker, no kills, until a train
  // job leaves QUEUED; collect jobs may run meanwhile)
  AddSlots(1);
  StartWorkerSlot(0, false);
  const bool takes_train = e2e::WaitFor(
      [&] {
        json t = CtlAt(addr_, {"jobs", "--sweep", sweep, "--kind", "train"});
        if (!t.is_array()) return false;
        for (const auto& j : t)
          if (j["state"] != "QUEUED" && j["state"] != "BLOCKED") return true;
        return false;
      },
      150);
  if (!takes_train) {
    const std::string jobs = CtlAt(addr_, {"jobs", "--sweep", sweep}).dump();
    workers_[0]->Signal(SIGKILL);
    // CMake knows whether mtworker was linked with the training core; only a
    // collect-only build may skip.
    if (MTMARL_WORKER_RUNS_TRAIN) {
      FAIL() << "this build's mtworker has the training core, but no train "
                "job was leased within 150 s: "
             << jobs << Tail(root_ + "/w0.log");
    }
    GTEST_SKIP() << "this build's mtworker does not run train jobs: " << jobs;
  }
  std::vector<std::string> plan = {"mid-train", "startup", "mid-train",
                                   "mid-eval",  "startup", "mid-eval"};
  if (Slow()) {
    plan = {"mid-train", "startup",   "mid-train", "random",  "mid-train",
            "startup",   "mid-train", "mid-eval",  "startup", "mid-eval",
            "random",    "mid-eval",  "mid-eval"};
  }
  const bool done = RunWithKills(sweep, {"collect", "train", "eval"}, plan,
                                 static_cast<int>(plan.size()), 400, 7);
  ASSERT_TRUE(done) << CtlAt(addr_, {"jobs", "--sweep", sweep}).dump()
                    << Report();
  int lost = 0;
  CheckExactlyOnce(sweep, {"collect", "train", "eval"}, &lost);
  std::printf("R1 train+eval: %d cells, %s, %d LOST attempts\n", cells,
              Report().c_str(), lost);
  for (const auto& o : observed_) std::printf("  killed while %s\n", o.c_str());
  EXPECT_GT(kill_moments_["mid-train"], 0) << Report();
  EXPECT_GT(kill_moments_["mid-eval"], 0) << Report();
  EXPECT_GT(kill_moments_["startup"], 0) << Report();
  RecordProperty("kills", total_kills_);
  RecordProperty("lost_attempts", lost);
  // One result row per cell (held-out task, metric return), no duplicates.
  json raw = CtlAt(
      addr_, {"results", "--sweep", sweep, "--raw", "--metric", "return"});
  ASSERT_TRUE(raw.is_array());
  std::set<std::string> evals;
  for (const auto& r : raw) evals.insert(r.value("job", ""));
  EXPECT_EQ(raw.size(), static_cast<size_t>(cells)) << raw.dump();
  EXPECT_EQ(evals.size(), static_cast<size_t>(cells));
  StopCoordinatorAndCheck();
}

}  // namespace
}  // namespace mtmarl::rel

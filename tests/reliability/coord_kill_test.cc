// R2 (docs/reliability.md): the coordinator is killed with SIGKILL at random
// moments of a running sweep and restarted on the same address and data dir.
// After every kill `mtcoord check` (PRAGMA quick_check) passes; no job is lost
// or duplicated (the job set is unchanged, finished jobs stay finished); the
// workers, never restarted, re-attach (their leases are honoured across the
// restart) and the sweep completes with exactly one successful attempt per
// job. Real processes, 127.0.0.1, real SQLite. MTMARL_REL_SCALE=slow: more
// jobs and kills.
#include <signal.h>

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
#include "tests/reliability/rel_util.h"

namespace mtmarl::rel {
namespace {

using json = nlohmann::json;
using ::testing::HasSubstr;

bool Slow() {
  const char* s = std::getenv("MTMARL_REL_SCALE");
  return s != nullptr && std::string(s) == "slow";
}

int64_t NowMs() {
  return std::chrono::duration_cast<std::chrono::milliseconds>(
             std::chrono::system_clock::now().time_since_epoch())
      .count();
}

// Collect jobs of `base`, `base` + 2, ... rollouts of 400 episodes: a second
// or two each, long enough to be seen holding a lease and to live through a
// restart (2-episode rollouts finished in milliseconds and the aimed kills
// missed). A different `base` gives different jobs (they are content-
// addressed: the same rollouts would be the jobs already done).
std::string Sweep(int collect_jobs, const std::string& name = "r2",
                  int base = 10) {
  std::string rollouts;
  for (int i = 0; i < collect_jobs; ++i)
    rollouts += (i ? ", " : "") + std::to_string(base + 2 * i);
  return "name: " + name +
         "\nenv: lbf\nalgorithms: [bc]\nseeds: [0]\n"
         "train_tasks: [8x8-2p-2f]\ntest_tasks: [12x12-4p-5f]\n"
         "dataset: {rollouts: [" +
         rollouts +
         "], quality: all}\ncollect: {episodes_per_rollout: 400}\n"
         "model: {embed_dim: 16, heads: 1, blocks: 1}\n"
         "train: {updates: 20, batch_size: 8, seq_len: 10, eval_every: 10, "
         "eval_episodes: 2, checkpoint_every: 10}\n"
         "eval: {episodes: 4, checkpoint: best, on: [test]}\n"
         "retries: {errors: 10, lost: 50}\n";
}

// Lease TTL 8 s: longer than a restart plus the workers' reconnect backoff,
// so live workers keep their leases.
std::vector<std::string> Flags() {
  return {"--heartbeat-ms",   "500", "--lease-ttl-ms",    "8000",
          "--reaper-ms",      "200", "--backoff-base-ms", "100",
          "--backoff-max-ms", "400", "--long-poll-ms",    "1000"};
}

TEST(CoordKillTest, SweepSurvivesCoordinatorKillsAndWorkersReattach) {
  auto dir = MakeTempDir("rel-r2");
  ASSERT_TRUE(dir.ok());
  const std::string root = *dir, data = root + "/coord",
                    log = root + "/coord.log";
  ::setenv("HOME", root.c_str(), 1);
  const int jobs = Slow() ? 24 : 8;
  // Even kills land at a random moment; odd ones are aimed: they wait (up to
  // 24 s) until a job holds a lease, so that kills with a job running and
  // leases spanning a restart happen on an idle and on a loaded machine
  // alike. An idle machine finishes the 8 collect jobs (~0.5 s each) before
  // the second kill, so an aimed kill first submits two more collect jobs
  // when none is left to run.
  const int kills = Slow() ? 12 : 4;
  Rng rng(Slow() ? 99 : 42, 2);

  Child coord;
  const std::string addr =
      StartCoord(&coord, data, "127.0.0.1:0", log, Flags());
  ASSERT_FALSE(addr.empty()) << Tail(log);
  const std::string sweep_file = root + "/sweep.yaml";
  std::ofstream(sweep_file) << Sweep(jobs);
  e2e::RunResult raw;
  json sub = CtlAt(addr, {"submit", sweep_file}, &raw);
  ASSERT_TRUE(sub.is_object()) << raw.err;
  const std::string sweep = sub["sweep_id"];
  const std::map<std::string, std::string> initial = JobStates(addr, sweep);
  ASSERT_EQ(initial.size(), static_cast<size_t>(3 * jobs));

  Child w[2];
  for (int i = 0; i < 2; ++i) {
    ASSERT_TRUE(StartWorker(&w[i], addr, "w" + std::to_string(i),
                            root + "/cache-" + std::to_string(i),
                            root + "/w" + std::to_string(i) + ".log"));
  }
  std::vector<std::pair<int64_t, int64_t>> outages;  // (kill, restart) ms
  int killed_with_running = 0, top_ups = 0;
  // A job holds a lease (LEASED: the worker is starting it; RUNNING).
  auto any_running = [](const std::map<std::string, std::string>& states) {
    for (const auto& [id, st] : states)
      if (st == "RUNNING" || st == "LEASED") return true;
    return false;
  };
  for (int k = 0; k < kills; ++k) {
    std::this_thread::sleep_for(std::chrono::milliseconds(
        static_cast<int>(700 + rng.Uniform() * 2500)));
    std::map<std::string, std::string> before = JobStates(addr, sweep);
    if (k % 2 == 1) {
      // An aimed kill. When every job that can run has finished (a fast
      // machine), a top-up sweep of two more collect jobs gives the workers
      // something to hold a lease on.
      std::map<std::string, std::string> all = JobStates(addr);
      bool pending = false;
      for (const auto& [id, st] : all)
        if (id.rfind("c-", 0) == 0 && st != "SUCCEEDED") pending = true;
      if (!pending) {
        const std::string more = root + "/more-" + std::to_string(k) + ".yaml";
        std::ofstream(more)
            << Sweep(2, "r2-more-" + std::to_string(k), 100 + 10 * k);
        ASSERT_TRUE(CtlAt(addr, {"submit", more}).is_object());
        ++top_ups;
      }
      for (int polls = 0; polls < 240 && !any_running(all); ++polls) {
        std::this_thread::sleep_for(std::chrono::milliseconds(100));
        all = JobStates(addr);
      }
      if (any_running(all)) ++killed_with_running;
    } else if (any_running(before)) {
      ++killed_with_running;
    }
    const int64_t kill_ms = NowMs();
    ASSERT_TRUE(coord.Signal(SIGKILL));
    // The index is consistent right after the crash.
    e2e::RunResult check =
        e2e::RunProgram({e2e::Bin("mtcoord"), "check", "--data-dir", data});
    EXPECT_EQ(check.exit_code, 0)
        << "after kill " << k << ": " << check.out << check.err;
    std::string again;
    for (int tries = 0; tries < 5 && again.empty(); ++tries) {
      again = StartCoord(&coord, data, addr, log, Flags());
      if (again.empty())
        std::this_thread::sleep_for(std::chrono::milliseconds(300));
    }
    ASSERT_EQ(again, addr) << Tail(log);
    outages.emplace_back(kill_ms, NowMs());
    // Nothing lost: the same jobs, and whatever had finished is still done.
    std::map<std::string, std::string> after = JobStates(addr, sweep);
    ASSERT_EQ(after.size(), initial.size());
    for (const auto& [id, st] : before) {
      ASSERT_TRUE(after.count(id)) << id;
      if (st == "SUCCEEDED") EXPECT_EQ(after[id], "SUCCEEDED") << id;
    }
  }
  const bool done = e2e::WaitFor(
      [&] {
        for (const auto& [id, st] : JobStates(addr))
          if (id.rfind("c-", 0) == 0 && st != "SUCCEEDED") return false;
        return true;
      },
      180);
  ASSERT_TRUE(done) << CtlAt(addr, {"jobs", "--sweep", sweep}).dump()
                    << Tail(root + "/w0.log");
  // The workers were never restarted and are known and alive.
  for (auto& c : w) EXPECT_TRUE(c.Alive());
  json workers = CtlAt(addr, {"workers"});
  ASSERT_TRUE(workers.is_array());
  std::set<std::string> names;
  for (const auto& x : workers) names.insert(x["worker"]);
  EXPECT_TRUE(names.count("w0") && names.count("w1")) << workers.dump();

  // Exactly one success per job; count leases that spanned a restart.
  int reattached = 0, lost = 0;
  for (const auto& [id, st] : JobStates(addr)) {
    if (id.rfind("c-", 0) != 0) continue;
    json d = CtlAt(addr, {"job", id});
    ASSERT_TRUE(d.is_object());
    int ok = 0;
    for (const auto& a : d["attempts"]) {
      const std::string outcome = a["outcome"];
      if (outcome == "LOST") ++lost;
      if (outcome != "EXITED_OK") continue;
      ++ok;
      const int64_t s = std::stoll(a["started_at_ms"].get<std::string>());
      const int64_t e = std::stoll(a["ended_at_ms"].get<std::string>());
      for (const auto& [kms, rms] : outages)
        if (s < kms && e > rms) {
          ++reattached;
          break;
        }
    }
    EXPECT_EQ(ok, 1) << id << " " << d["attempts"].dump();
  }
  // Re-submitting adds nothing (no duplicated cells or jobs).
  json resub = CtlAt(addr, {"submit", sweep_file});
  ASSERT_TRUE(resub.is_object());
  EXPECT_EQ(resub["new_jobs"], 0);
  std::printf(
      "R2: %d collect jobs (+%d top-up sweeps of 2), %d coordinator kills "
      "(%d with a job leased), %d successful attempts spanned a restart, %d "
      "LOST attempts\n",
      jobs, top_ups, kills, killed_with_running, reattached, lost);
  RecordProperty("kills", kills);
  RecordProperty("killed_with_running", killed_with_running);
  RecordProperty("reattached", reattached);
  // What the test is named for: every kill aimed at a running job landed
  // while one ran, and at least one of those attempts lived through the
  // restart on its original lease (a restart that dropped leases would make
  // every such attempt LOST and retried instead).
  EXPECT_GE(killed_with_running, kills / 2)
      << "kills that landed while a job was RUNNING";
  EXPECT_GE(reattached, 1)
      << "no successful attempt spanned a coordinator restart: leases were "
         "not honoured across it";
  for (auto& c : w) c.Signal(SIGKILL);
  coord.Signal(SIGTERM);
  EXPECT_EQ(coord.Wait(20), 0);
  e2e::RunResult check =
      e2e::RunProgram({e2e::Bin("mtcoord"), "check", "--data-dir", data});
  EXPECT_EQ(check.exit_code, 0) << check.out << check.err;
  if (!::testing::Test::HasFailure()) (void)RemoveAll(root);
}

}  // namespace
}  // namespace mtmarl::rel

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

#include "envs/common/file_util.h"
#include "envs/common/rng.h"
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

std::string Sweep(int collect_jobs) {
  std::string rollouts;
  for (int i = 0; i < collect_jobs; ++i)
    rollouts += (i ? ", " : "") + std::to_string(10 + 2 * i);
  return "name: r2\nenv: lbf\nalgorithms: [bc]\nseeds: [0]\n"
         "train_tasks: [8x8-2p-2f]\ntest_tasks: [12x12-4p-5f]\n"
         "dataset: {rollouts: [" +
         rollouts +
         "], quality: all}\ncollect: {episodes_per_rollout: 2}\n"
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
  const int kills = Slow() ? 12 : 3;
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
  int killed_with_running = 0;
  for (int k = 0; k < kills; ++k) {
    std::this_thread::sleep_for(std::chrono::milliseconds(
        static_cast<int>(700 + rng.Uniform() * 2500)));
    std::map<std::string, std::string> before = JobStates(addr, sweep);
    for (const auto& [id, st] : before)
      if (st == "RUNNING" || st == "LEASED") {
        ++killed_with_running;
        break;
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
        for (const auto& [id, st] : JobStates(addr, sweep))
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
  for (const auto& [id, st] : JobStates(addr, sweep)) {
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
      "R2: %d collect jobs, %d coordinator kills (%d with a job running), "
      "%d successful attempts spanned a restart, %d LOST attempts\n",
      jobs, kills, killed_with_running, reattached, lost);
  RecordProperty("kills", kills);
  RecordProperty("reattached", reattached);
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

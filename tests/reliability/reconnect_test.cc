// Reconnect (docs/local-cluster.md "Coordinator away"): a worker that has
// been retrying against a stopped coordinator for 30 s reconnects within
// about a second of the coordinator serving again on the same address (and
// then takes new work). Measured from the two processes' log timestamps
// (one host, one clock): the coordinator's "serving" line and the worker's
// "connected to the coordinator" line. With the former backoff (0.5 s
// doubling to 30 s) the worker slept 16-30 s at that point. Real mtcoord,
// mtworker, mtctl over 127.0.0.1.
#include <signal.h>

#include <chrono>
#include <ctime>
#include <fstream>
#include <sstream>
#include <thread>

#include "common/file_util.h"
#include "gtest/gtest.h"
#include "tests/reliability/rel_fixture.h"
#include "tests/reliability/rel_util.h"

namespace mtmarl::rel {
namespace {

using json = nlohmann::json;

// Seconds since the epoch of the last line of `log` containing `needle`,
// from the "I20261220 12:04:33.963684 ..." prefix; -1 if none.
double LastLogTime(const std::string& log, const std::string& needle) {
  std::istringstream in(ReadFile(log).value_or(""));
  double t = -1;
  for (std::string line; std::getline(in, line);) {
    if (line.find(needle) == std::string::npos || line.size() < 25) continue;
    std::tm tm = {};
    double sec = 0;
    if (std::sscanf(line.c_str() + 1, "%4d%2d%2d %2d:%2d:%lf", &tm.tm_year,
                    &tm.tm_mon, &tm.tm_mday, &tm.tm_hour, &tm.tm_min,
                    &sec) != 6) {
      continue;
    }
    tm.tm_year -= 1900;
    tm.tm_mon -= 1;
    tm.tm_isdst = -1;
    t = static_cast<double>(std::mktime(&tm)) + sec;
  }
  return t;
}

class ReconnectTest : public CoordinatorTest {
 protected:
  void SetUp() override {
    ASSERT_NO_FATAL_FAILURE(MakeRoot("rel-reconnect"));
    ASSERT_NO_FATAL_FAILURE(StartCoordinator());
  }
  void TearDown() override {
    worker_.Signal(SIGKILL);
    CoordinatorTest::TearDown();
  }
  Child worker_;
};

TEST_F(ReconnectTest, WorkerTakesWorkSoonAfterTheCoordinatorIsBack) {
  ASSERT_TRUE(
      StartWorker(&worker_, addr_, "w0", root_ + "/cache", root_ + "/w0.log"));
  // The worker is registered before the coordinator goes away.
  ASSERT_TRUE(e2e::WaitFor(
      [&] {
        json w = CtlAt(addr_, {"workers"});
        return w.is_array() && !w.empty();
      },
      30))
      << Tail(root_ + "/w0.log");
  coord_.Signal(SIGKILL);
  std::this_thread::sleep_for(std::chrono::seconds(30));
  ASSERT_TRUE(worker_.Alive()) << Tail(root_ + "/w0.log");
  // Same address and data dir.
  const std::string again = StartCoord(&coord_, root_ + "/coord", addr_,
                                       root_ + "/coord.log", FastCoordFlags());
  ASSERT_EQ(again, addr_) << Tail(root_ + "/coord.log");
  double serving = -1, connected = -1;
  ASSERT_TRUE(e2e::WaitFor(
      [&] {
        serving = LastLogTime(root_ + "/coord.log", "] serving (");
        connected =
            LastLogTime(root_ + "/w0.log", "connected to the coordinator");
        return serving > 0 && connected > serving;
      },
      60))
      << Tail(root_ + "/w0.log");
  std::printf("reconnect: %.2f s after the coordinator served again\n",
              connected - serving);
  // ~1 s of backoff at most, plus scheduling on a loaded CI machine.
  EXPECT_LT(connected - serving, 3.0);
  // And it takes work.
  const std::string file = root_ + "/sweep.yaml";
  std::ofstream(file) << "name: reconnect\nenv: lbf\nalgorithms: [bc]\n"
                         "seeds: [0]\ntrain_tasks: [8x8-2p-2f]\n"
                         "test_tasks: [12x12-4p-5f]\n"
                         "dataset: {rollouts: [4], quality: all}\n"
                         "collect: {episodes_per_rollout: 1}\n";
  json sub = CtlAt(addr_, {"submit", file});
  ASSERT_TRUE(sub.is_object());
  const std::string sweep = sub.value("sweep_id", "");
  EXPECT_TRUE(e2e::WaitFor(
      [&] {
        for (const auto& [id, state] : JobStates(addr_, sweep))
          if (state != "QUEUED" && state != "BLOCKED") return true;
        return false;
      },
      30))
      << Tail(root_ + "/w0.log");
}

}  // namespace
}  // namespace mtmarl::rel

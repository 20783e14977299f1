// File: server/console/console_fixture.h
//
// Test fixture of the console tests: fills a Store with two small sweeps,
// driven through the worker protocol as workers would.
//   "done": 2 collects, 1 train (metric train/loss at steps 0..4, two
//           checkpoints), 1 eval (return 3 and normalized_return 0.75 on
//           the train task, 1 and 0.25 on the test task):
//           every job SUCCEEDED.
//   "live": seeds 0 and 1, no retries; collects SUCCEEDED, the seed-0 train
//           RUNNING (train/loss at steps 0..2, log lines), the seed-1 train
//           FAILED after writing log lines ("boom" is its last), its eval
//           UPSTREAM_FAILED, the seed-0 eval BLOCKED.
// Not thread-safe (one test at a time).
#ifndef MTMARL_SERVER_CONSOLE_CONSOLE_FIXTURE_H_
#define MTMARL_SERVER_CONSOLE_CONSOLE_FIXTURE_H_

#include <memory>
#include <string>

#include "absl/status/statusor.h"
#include "server/store/store.h"

namespace mtmarl::console {

struct DemoJobs {
  std::string done_train, done_eval;
  std::string live_running_train, live_failed_train;
};

// Opens (creating) the index at db_path.
absl::StatusOr<std::unique_ptr<store::Store>> OpenDemoStore(
    const std::string& db_path);
// Submits and drives both sweeps.
absl::StatusOr<DemoJobs> PopulateDemo(store::Store* store);

}  // namespace mtmarl::console

#endif  // MTMARL_SERVER_CONSOLE_CONSOLE_FIXTURE_H_

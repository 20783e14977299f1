// File: tests/reliability/rel_util.h
//
// Process helpers for the reliability suite (docs/reliability.md): start the
// real mtcoord / mtworker binaries as background children with their output
// in a log file, kill them (SIGKILL or SIGTERM) by pid, restart them, read
// their peak RSS, and read the coordinator's job table through mtctl.
// Everything listens on 127.0.0.1. Not thread-safe; one instance per test.
#ifndef MTMARL_TESTS_RELIABILITY_REL_UTIL_H_
#define MTMARL_TESTS_RELIABILITY_REL_UTIL_H_

#include <sys/types.h>

#include <map>
#include <set>
#include <string>
#include <vector>

#include "nlohmann/json.hpp"
#include "tests/e2e/e2e_util.h"

namespace mtmarl::rel {

// A background child process. The destructor SIGKILLs it if still alive.
class Child {
 public:
  Child() = default;
  ~Child();
  Child(const Child&) = delete;
  Child& operator=(const Child&) = delete;

  // Starts argv (argv[0] absolute) with stdout+stderr appended to `log`.
  bool Start(const std::vector<std::string>& argv, const std::string& log);
  bool Alive();
  // Sends `sig`; for SIGKILL also reaps. Returns false if not running.
  bool Signal(int sig);
  // Waits up to timeout_s for exit (SIGKILL after). Returns the exit code, or
  // -signal.
  int Wait(double timeout_s);
  pid_t pid() const { return pid_; }
  const std::string& log() const { return log_; }

 private:
  pid_t pid_ = -1;
  bool reaped_ = true;
  int status_ = 0;
  std::string log_;
};

// Peak resident set (VmHWM) and current RSS of a pid in KiB (-1 if unknown).
int64_t PeakRssKib(pid_t pid);
int64_t RssKib(pid_t pid);

// The fast timings every test uses (lease TTL 2 s, heartbeats 0.5 s).
std::vector<std::string> FastCoordFlags();

// mtcoord on `data_dir`; `listen` "127.0.0.1:0" picks a port. Waits for the
// "mtcoord listening on" line and returns the address ("" on failure).
std::string StartCoord(Child* child, const std::string& data_dir,
                       const std::string& listen, const std::string& log,
                       const std::vector<std::string>& extra = {});

// mtworker on the cpu queue with its own cache dir.
bool StartWorker(Child* child, const std::string& addr, const std::string& name,
                 const std::string& cache_dir, const std::string& log,
                 const std::string& queue = "cpu",
                 const std::vector<std::string>& extra = {});

// `mtctl --coordinator addr --format json <args>` parsed (null on failure).
nlohmann::json CtlAt(const std::string& addr,
                     const std::vector<std::string>& args,
                     e2e::RunResult* raw = nullptr);

// Every job (mtctl jobs) as id -> state.
std::map<std::string, std::string> JobStates(const std::string& addr,
                                             const std::string& sweep = "");

// gtest expectations on every job of `kinds` ("collect", "train", "eval")
// in `sweep`: SUCCEEDED, exactly one EXITED_OK attempt, every other attempt
// LOST or PREEMPTED (never a second success, never FAILED); a collect job has
// one "dataset" output. Returns the number of LOST attempts.
int ExpectExactlyOnce(const std::string& addr, const std::string& sweep,
                      const std::set<std::string>& kinds);

// Last `n` bytes of a file (for failure messages).
std::string Tail(const std::string& path, size_t n = 3000);

}  // namespace mtmarl::rel

#endif  // MTMARL_TESTS_RELIABILITY_REL_UTIL_H_

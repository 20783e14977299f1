// File: client/ctl/local_cluster.h
//
// The embedded local cluster behind `mtctl up` / `mtctl down`: one mtcoord
// bound to 127.0.0.1 on a free port plus N local mtworker processes, all
// started as background daemons (own session, stdin /dev/null, stdout+stderr
// appended to a log file). Everything lives under the data dir D:
//
//   D/coordinator.addr        "127.0.0.1:PORT" (what later mtctl calls read)
//   D/cluster.json            address, and per process: name, pid, argv, log
//   D/pids/<name>.pid         one per process (mtcoord, mtworker-cpu-0, ...)
//   D/logs/<name>.log         stdout+stderr of each process
//   D/coord/                  the coordinator's data dir (SQLite, artifacts)
//   D/workers/<name>/cache/   each worker's content-addressed cache
//
// `Down` stops workers first (SIGTERM, so they checkpoint and report
// PREEMPTED to the still-running coordinator), waits up to the grace period,
// SIGKILLs what is left, then does the same for the coordinator. A pid is
// signalled only while /proc/<pid>/cmdline still names the program started
// (pid reuse never kills a stranger). Not thread-safe (one call at a time).
#ifndef MTMARL_CLIENT_CTL_LOCAL_CLUSTER_H_
#define MTMARL_CLIENT_CTL_LOCAL_CLUSTER_H_

#include <functional>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"

namespace mtmarl::ctl {

struct LocalClusterConfig {
  // Root of all files (see above). Required.
  std::string data_dir;
  // Workers serving the cpu queue (collect, eval) and the gpu queue (train).
  int cpu_workers = 2;
  int gpu_workers = 1;
  // Where mtcoord and mtworker are; default: the directory of this program.
  std::string bin_dir;
  // Extra arguments appended to the coordinator's / every worker's command.
  std::vector<std::string> coordinator_args;
  std::vector<std::string> worker_args;
  // Seconds to wait for the coordinator to answer before giving up.
  double ready_timeout_s = 30;
};

struct ProcessInfo {
  std::string name;  // "mtcoord", "mtworker-cpu-0", ...
  int pid = 0;
  std::vector<std::string> argv;
  std::string log;
  bool alive = false;
};

struct ClusterInfo {
  std::string data_dir;
  std::string address;
  // The coordinator's web console ("http://127.0.0.1:PORT/", mtcoord
  // --http-listen on a free loopback port; docs/console.md); empty when
  // coordinator_args pass their own --http-listen or the cluster was started
  // by an older mtctl.
  std::string console_url;
  std::vector<ProcessInfo> processes;
  bool already_running = false;
  // `up` on a cluster whose coordinator lives: the workers that had died and
  // were started again (same name, cache and arguments).
  std::vector<std::string> restarted;
};

// Answers OK once a coordinator at `address` serves requests.
using ReadyProbe = std::function<absl::Status(const std::string& address)>;

// Starts the cluster. When D already holds a cluster whose coordinator is
// alive and answers, returns it with already_running = true, starting again
// only the workers that died (listed in `restarted`); the coordinator and the
// live workers are left alone. Otherwise leftovers are stopped and a new
// cluster starts. On failure, whatever was started is stopped again and the
// error quotes the end of the failing log.
absl::StatusOr<ClusterInfo> StartLocalCluster(const LocalClusterConfig& config,
                                              const ReadyProbe& probe);

// Describes the cluster recorded in `data_dir` (alive flags refreshed).
// NOT_FOUND when none was started there.
absl::StatusOr<ClusterInfo> ReadLocalCluster(const std::string& data_dir);

// Stops the cluster in `data_dir` (see above) and removes its address and pid
// files; logs and data stay. Workers started by hand against the cluster's
// coordinator (an mtworker of this user whose command line names its address
// after --coordinator) are stopped too, after the cluster's own and before
// the coordinator; their pids go to `also_stopped` when given. OK when
// nothing is running.
absl::Status StopLocalCluster(const std::string& data_dir, double grace_s,
                              std::vector<int>* also_stopped = nullptr);

// Pids of this user's mtworker processes whose command line has
// `--coordinator ADDRESS` (or `--coordinator=ADDRESS`).
std::vector<int> FindWorkersOf(const std::string& address);

// ---- process helpers (exposed for tests) ----

// Starts argv[0] (an absolute path) detached, output appended to `log_path`.
// Returns the pid; an exec failure is reported as an error, not a pid.
absl::StatusOr<int> SpawnDaemon(const std::vector<std::string>& argv,
                                const std::string& log_path);

// True while `pid` runs (not a zombie) and, when `program` is non-empty, its
// argv[0] has that base name.
bool ProcessAlive(int pid, const std::string& program);

// SIGTERM, wait up to `grace_s`, then SIGKILL and wait. OK if already gone.
absl::Status StopProcess(int pid, const std::string& program, double grace_s);

// A TCP port on 127.0.0.1 that was free a moment ago.
absl::StatusOr<int> PickFreePort();

// The last `max_bytes` of a file (empty if unreadable).
std::string FileTail(const std::string& path, size_t max_bytes);

// Directory of the running executable.
std::string SelfDir();

}  // namespace mtmarl::ctl

#endif  // MTMARL_CLIENT_CTL_LOCAL_CLUSTER_H_

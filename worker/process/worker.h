// File: worker/process/worker.h
//
// The mtworker process core: pulls leases from the coordinator's
// WorkerService, runs each job with a JobRunner, heartbeats with progress,
// streams metrics and log lines, and reports the outcome.
//
// Protocol (proto/mtmarl/v1/worker.proto):
//   idle     Synchronize(no lease, max_wait) long-polls for an Assignment;
//   busy     Synchronize(lease, progress) every heartbeat interval; a Stop
//            reply (cancel / preempt) sets the job's stop flag; a
//            FAILED_PRECONDITION (stale lease) stops the job at once and
//            nothing more is reported for it;
//   finished ReportResult, retried with backoff until acknowledged
//            (idempotent on the server) and journalled on disk first, so a
//            worker restart re-sends it; finished work is never lost.
// SIGTERM (RequestShutdown): no new leases; the running job is asked to
// checkpoint and stop (PREEMPTED) within the preemption window.
// The coordinator being away: every call is retried with exponential
// backoff (rpc/retry.h: kReconnect for the lease loop, heartbeats and
// results, kTransfer for uploads and checkpoint commits); running jobs
// continue.
//
// One Worker runs `slots` independent lease loops (threads), each with its own
// worker id "<name>" (slot 0) or "<name>.<i>". Thread-safe: RequestShutdown
// may be called from a signal-handling thread; Run blocks.
#ifndef MTMARL_WORKER_PROCESS_WORKER_H_
#define MTMARL_WORKER_PROCESS_WORKER_H_

#include <atomic>
#include <condition_variable>
#include <functional>
#include <map>
#include <memory>
#include <mutex>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "mtmarl/v1/worker.grpc.pb.h"
#include "nlohmann/json.hpp"
#include "rpc/client.h"
#include "rpc/retry.h"
#include "worker/process/cache.h"

namespace mtmarl::worker {

struct WorkerConfig {
  std::string coordinator;          // host:port, required
  std::string token;                // bearer token (may be empty on loopback)
  std::string tls_ca_file;          // PEM; empty = plaintext
  std::vector<std::string> queues;  // "gpu" and/or "cpu"
  int slots = 1;                    // concurrent jobs
  std::string device = "auto";      // "auto" | "cpu" | "cuda"
  std::string cache_dir;  // content-addressed cache + work dirs, required
  std::string name;       // worker id; default "<host>-<pid>"
  double preempt_window_s =
      90;                    // SIGTERM -> checkpoint -> PREEMPTED within this
  int idle_wait_ms = 20000;  // long-poll hold asked of the server
  // Retry backoff cap: 0.1 s doubling to this, +-20 % jitter
  // (rpc::kReconnect). Short, so a restarted coordinator is picked up about
  // a second after it serves (a refused connection costs nothing);
  // docs/local-cluster.md.
  double max_backoff_s = rpc::kReconnect.max_s;
  int threads = 1;  // threads a job may use (collect/eval)
};

// What a runner hands back when a job ends.
struct JobOutcome {
  mtmarl::v1::ReportResultRequest::Outcome outcome =
      mtmarl::v1::ReportResultRequest::SUCCEEDED;
  bool retryable = true;  // FAILED only
  std::string message;
  std::vector<mtmarl::v1::ArtifactRef> outputs;
  std::vector<mtmarl::v1::ResultValue> results;
  nlohmann::json summary = nlohmann::json::object();

  static JobOutcome Failed(const absl::Status& status, bool retryable);
};

// Why a running job must stop.
enum class StopReason {
  kNone = 0,
  kCancelled = 1,
  kPreempt = 2,
  kLeaseLost = 3
};

// Everything a runner may use while its job runs. Thread-safe.
class JobContext {
 public:
  JobContext(const mtmarl::v1::Assignment& assignment, nlohmann::json payload,
             std::string work_dir, std::string device, int threads,
             ArtifactCache* cache, std::shared_ptr<rpc::Client> conn);

  const mtmarl::v1::Assignment& assignment() const { return assignment_; }
  const nlohmann::json& payload() const { return payload_; }
  const std::string& work_dir() const { return work_dir_; }
  // "cpu" or "cuda": where tensors go.
  const std::string& device() const { return device_; }
  int threads() const { return threads_; }
  ArtifactCache& cache() { return *cache_; }

  StopReason stop_reason() const {
    return static_cast<StopReason>(stop_.load());
  }
  bool ShouldStop() const { return stop_.load() != 0; }
  void RequestStop(StopReason r);

  void SetProgress(int64_t step, int64_t total, const std::string& phase,
                   const std::string& message = "");
  mtmarl::v1::JobProgress Progress() const;

  // Queued and sent with the next heartbeat.
  void Log(const std::string& line);
  void Metric(const std::string& key, int64_t step, double value);

  // Fetches an input artifact (verified) into the cache; errors name the
  // digest.
  absl::StatusOr<std::string> FetchFile(const mtmarl::v1::ArtifactRef& ref);
  // Fetches a tar artifact and unpacks it; returns the directory.
  absl::StatusOr<std::string> FetchDir(const mtmarl::v1::ArtifactRef& ref);
  // Uploads a file (or a directory, packed as a deterministic tar).
  absl::StatusOr<mtmarl::v1::ArtifactRef> Upload(const std::string& path,
                                                 const std::string& name,
                                                 const std::string& kind);
  // Uploads `path` and commits it as the job's checkpoint at `step`.
  absl::StatusOr<std::string> CommitCheckpoint(const std::string& path,
                                               int64_t step,
                                               const nlohmann::json& metrics,
                                               double score, bool has_score);

  // Drains the queued metrics / logs (for the heartbeat thread).
  std::vector<mtmarl::v1::Metric> TakeMetrics();
  std::vector<std::string> TakeLogs();

 private:
  mtmarl::v1::Assignment assignment_;
  nlohmann::json payload_;
  std::string work_dir_;
  std::string device_;
  int threads_;
  ArtifactCache* cache_;
  std::shared_ptr<rpc::Client> conn_;
  std::atomic<int> stop_{0};
  mutable std::mutex mu_;
  mtmarl::v1::JobProgress progress_;
  std::vector<mtmarl::v1::Metric> metrics_;
  std::vector<std::string> logs_;
};

// Runs one job kind. Must return promptly (PREEMPTED after a checkpoint,
// or CANCELLED) once ctx.ShouldStop().
using JobRunner = std::function<JobOutcome(JobContext& ctx)>;

class Worker {
 public:
  static absl::StatusOr<std::unique_ptr<Worker>> Create(
      const WorkerConfig& config,
      std::map<mtmarl::v1::JobKind, JobRunner> runners);
  ~Worker();

  // Blocks until shutdown completes. OK after a graceful shutdown.
  absl::Status Run();
  // Async-signal-unsafe; call from a normal thread (main uses sigwait).
  void RequestShutdown();
  // Sets the devices advertised and the device jobs use ("cpu" / "cuda").
  void SetDevices(std::vector<mtmarl::v1::Device> devices,
                  std::string effective);
  // The devices this worker advertises.
  const std::vector<mtmarl::v1::Device>& devices() const { return devices_; }
  const std::string& effective_device() const { return device_; }

 private:
  Worker() = default;
  void SlotLoop(int slot);
  // Runs one assignment to the end (heartbeats included).
  void Execute(int slot, const mtmarl::v1::Assignment& assignment);
  // Sends (and journals) a result until acknowledged or fenced off.
  void DeliverResult(const mtmarl::v1::ReportResultRequest& req);
  void ResendJournal();
  mtmarl::v1::WorkerInfo Info(int slot) const;
  // Sleeps up to `seconds`, waking early on shutdown. False if shutting down.
  bool SleepInterruptible(double seconds);
  double Backoff(int failures) const;

  WorkerConfig config_;
  std::map<mtmarl::v1::JobKind, JobRunner> runners_;
  std::shared_ptr<rpc::Client> conn_;
  std::unique_ptr<ArtifactCache> cache_;
  std::vector<mtmarl::v1::Device> devices_;
  std::string device_;
  std::string hostname_;
  std::string instance_id_;  // random per process (WorkerInfo.instance_id)
  std::atomic<bool> shutdown_{false};
  std::mutex mu_;
  std::condition_variable cv_;
  std::vector<JobContext*> running_;
};

// The lease-fencing check: FAILED_PRECONDITION from any lease-carrying call.
inline bool IsStaleLease(const grpc::Status& s) {
  return s.error_code() == grpc::StatusCode::FAILED_PRECONDITION;
}

}  // namespace mtmarl::worker

#endif  // MTMARL_WORKER_PROCESS_WORKER_H_

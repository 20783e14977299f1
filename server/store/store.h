// File: server/store/store.h
//
// Store: the coordinator's SQLite index and its job state machine
// (docs/coordinator.md, 'Worker protocol'). It owns one writer
// connection (guarded by a mutex; the only connection that ever writes or
// checkpoints the WAL) and a pool of read-only connections for list and
// query RPCs. Every state transition is one BEGIN IMMEDIATE transaction.
//
// Thread-safe: every public method may be called from any thread.
//
// Leases: a claim (atomic UPDATE ... RETURNING) issues (job, attempt, token);
// every worker write is checked against it (stale -> FAILED_PRECONDITION).
// ReapExpired() turns expired leases into attempt outcome LOST and re-queues
// (or fails) the job; the server calls it on its own timer.
//
// The implementation is split by responsibility over store*.cc (store.cc's
// top comment lists them); store_internal.h holds what they share.
#ifndef MTMARL_SERVER_STORE_STORE_H_
#define MTMARL_SERVER_STORE_STORE_H_

#include <condition_variable>
#include <cstdint>
#include <functional>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "mtmarl/v1/artifacts.pb.h"
#include "mtmarl/v1/coordinator.pb.h"
#include "mtmarl/v1/worker.pb.h"
#include "server/store/db.h"
#include "server/sweep/sweep.h"

namespace mtmarl::store {

struct StoreConfig {
  // SQLite file (created if missing).
  std::string db_path;
  // Serve an index on a read-only data dir (docs/reliability.md "Disk full
  // and read-only data dir"): every connection is opened read-only (immutable=1
  // when the WAL is empty), no migration runs (a schema other than the current
  // one is refused), in-flight leases get no restart grace; every write fails
  // with SQLite's "attempt to write a readonly database".
  bool read_only = false;
  int busy_timeout_ms = 5000;
  // "NORMAL" (default, WAL: durable across process crashes; the last
  // transactions may be lost on power failure) or "FULL".
  std::string synchronous = "NORMAL";
  // Read-only connections for queries.
  int read_connections = 4;
  // Lease timing (docs/coordinator.md, 'Worker protocol'): heartbeat every 10
  // s, TTL 60 s.
  int64_t heartbeat_interval_ms = 10000;
  int64_t lease_ttl_ms = 60000;
  // Retry backoff: base * 2^(n-1), capped.
  int64_t backoff_base_ms = 10000;
  int64_t backoff_max_ms = 300000;
  // Group-commit heartbeats and worker-row refreshes (see RunGrouped); false
  // = one transaction each (kept for coord_bench's before/after comparison).
  bool group_commit = true;
  // Clock in Unix milliseconds (tests inject a fake).
  std::function<int64_t()> clock;
};

// What Claim hands to the service.
struct ClaimedJob {
  v1::Assignment assignment;
};

// Counts for metrics.
struct StoreStats {
  std::map<std::string, int64_t> jobs_by_state;
  std::map<std::string, int64_t> queued_by_queue;  // leasable now
  int64_t workers_alive = 0;
};

class Store {
 public:
  // Opens/creates the database, runs migrations, and grants leases in flight
  // one TTL of grace (restart rule of docs/coordinator.md, 'Worker protocol').
  // With config.read_only: see StoreConfig::read_only.
  static absl::StatusOr<std::unique_ptr<Store>> Open(const StoreConfig& config);
  ~Store();

  const StoreConfig& config() const { return config_; }
  int64_t Now() const { return config_.clock(); }
  int schema_version() const { return schema_version_; }

  // ---- sweeps
  // Records an expanded sweep (see v1::SubmitRequest for request_id/extend).
  // Fills cells/jobs lists up to max_listed.
  absl::StatusOr<v1::SubmitResponse> Submit(const sweep::ExpandedSweep& sweep,
                                            const std::string& spec_yaml,
                                            const std::string& request_id,
                                            bool extend, int max_listed);
  // The response of an earlier Submit with this request id, if any.
  absl::StatusOr<std::optional<v1::SubmitResponse>> FindSubmitRequest(
      const std::string& request_id);
  absl::StatusOr<v1::Sweep> GetSweep(const std::string& id_or_name);
  absl::StatusOr<v1::ListSweepsResponse> ListSweeps(
      const v1::ListSweepsRequest& request);

  // ---- jobs
  absl::StatusOr<v1::ListJobsResponse> ListJobs(
      const v1::ListJobsRequest& request);
  absl::StatusOr<v1::JobDetail> GetJob(const std::string& job_id);
  absl::StatusOr<v1::ControlResponse> Cancel(const v1::ControlRequest& request);
  absl::StatusOr<v1::ControlResponse> SetPaused(
      const v1::ControlRequest& request, bool paused);
  absl::StatusOr<v1::ControlResponse> Retry(const v1::RetryRequest& request);

  // ---- worker protocol
  // Registers / refreshes a worker (last_seen).
  absl::Status TouchWorker(const v1::WorkerInfo& worker, bool draining);
  // Marks every lease held by `worker_id` LOST now (its process restarted;
  // counted against the jobs' LOST budgets), with `message` on the attempts.
  // Returns how many were released.
  absl::StatusOr<int> ReleaseWorkerLeases(const std::string& worker_id,
                                          const std::string& message);
  // Atomically claims the next leasable job of the worker's queues (in its
  // preference order); nullopt when there is none.
  absl::StatusOr<std::optional<v1::Assignment>> Claim(
      const v1::WorkerInfo& worker);
  // Heartbeat: validates and extends the lease, records progress, moves
  // LEASED -> RUNNING. Returns the job state (CANCELLING = stop).
  absl::StatusOr<v1::JobState> Heartbeat(const v1::Lease& lease,
                                         const v1::JobProgress& progress);
  absl::StatusOr<int> ReportMetrics(const v1::ReportMetricsRequest& request);
  absl::StatusOr<v1::CommitCheckpointResponse> CommitCheckpoint(
      const v1::CommitCheckpointRequest& request);
  absl::StatusOr<v1::ReportResultResponse> ReportResult(
      const v1::ReportResultRequest& request);
  absl::StatusOr<int> AppendLogs(const v1::AppendLogsRequest& request);
  // Expired leases -> LOST (re-queued with backoff, or FAILED when the LOST
  // budget is spent; CANCELLING -> CANCELLED). Returns how many expired.
  absl::StatusOr<int> ReapExpired();

  // ---- artifacts
  absl::Status RecordArtifact(const std::string& digest, int64_t size,
                              const std::string& kind,
                              const std::string& producer_job);
  // Size of a committed artifact, NOT_FOUND if unknown; `pinned` whether a
  // pending job needs it.
  absl::StatusOr<v1::StatArtifactResponse> StatArtifact(
      const std::string& digest);
  // GC phase 1: applies retention (best + latest committed checkpoint per
  // train job) and marks unreferenced artifacts 'deleting'; returns digests
  // in state 'deleting' (including leftovers of an earlier, interrupted GC).
  // dry_run: computes the same answer and rolls back (nothing changes).
  absl::StatusOr<std::vector<std::string>> MarkGarbage(int64_t min_age_ms,
                                                       int* checkpoints,
                                                       bool dry_run = false);
  // GC phase 2 (after the blob was deleted from storage): drops the rows.
  absl::Status ForgetArtifact(const std::string& digest);
  absl::StatusOr<v1::ListCheckpointsResponse> ListCheckpoints(
      const std::string& job_id);

  // ---- queries
  absl::StatusOr<v1::QueryResultsResponse> QueryResults(
      const v1::QueryResultsRequest& request);
  absl::StatusOr<v1::GetJobLogsResponse> GetJobLogs(
      const v1::GetJobLogsRequest& request);
  absl::StatusOr<v1::GetJobMetricsResponse> GetJobMetrics(
      const v1::GetJobMetricsRequest& request);
  absl::StatusOr<v1::ListWorkersResponse> ListWorkers(
      const v1::ListWorkersRequest& request);
  absl::StatusOr<StoreStats> Stats();

  // ---- operations
  // Online backup of the live database into `out_path` (SQLite backup API).
  absl::Status Backup(const std::string& out_path);
  // PRAGMA quick_check; OK when "ok".
  absl::Status QuickCheck();

  // Blocks until jobs may have become leasable or `deadline_ms` passes
  // (long-poll support). Returns early on Notify()/Shutdown().
  void WaitForWork(int64_t deadline_ms);
  void Notify();
  void Shutdown();

 private:
  Store() = default;
  // Open() with config.read_only.
  static absl::StatusOr<std::unique_ptr<Store>> OpenReadOnly(
      std::unique_ptr<Store> store);
  class ReadConn;
  ReadConn Reader();
  void ReleaseReader(std::unique_ptr<Db> db);

  // Takes the writer lock and runs `body` in one BEGIN IMMEDIATE transaction
  // on the writer: commits when it returns OK (unless `commit` is false: a
  // dry run, rolled back), rolls back when it returns an error (or BEGIN or
  // COMMIT fails, which is then the result).
  absl::Status WithWriteTxn(const std::function<absl::Status(Db*)>& body,
                            bool commit = true);
  // The same with mu_ already held (Claim holds it across its transactions).
  absl::Status WithWriteTxnLocked(const std::function<absl::Status(Db*)>& body,
                                  bool commit = true);

  // Helpers running inside the writer's transaction (mu_ held).
  absl::Status CheckLeaseLocked(const v1::Lease& lease, std::string* state_out);
  absl::Status PropagateFailureLocked(const std::string& job_id,
                                      const std::string& why);
  absl::Status UnblockDependentsLocked(const std::string& job_id);
  absl::StatusOr<std::vector<std::string>> ResolveTargetLocked(
      Db* db, const std::string& sweep,
      const google::protobuf::RepeatedPtrField<std::string>& ids,
      bool exclusive_to_sweep);
  absl::StatusOr<std::string> ResolveSweepId(Db* db,
                                             const std::string& id_or_name);
  // In one transaction: marks LOST (counted against the LOST budget) and
  // re-queues or fails every job `select_ids` (a SELECT of job ids, bound by
  // `bind`) returns; returns their ids. ReapExpired and ReleaseWorkerLeases.
  absl::StatusOr<std::vector<std::string>> LoseLeases(
      const std::string& select_ids, const std::function<void(Stmt&)>& bind,
      const std::string& message);
  absl::Status RequeueOrFailLocked(const std::string& job_id,
                                   const std::string& outcome_state,
                                   bool count_error, bool count_lost,
                                   bool non_retryable,
                                   const std::string& message);
  absl::StatusOr<v1::Sweep> GetSweepWith(Db* db, const std::string& sweep_id,
                                         bool with_spec);
  int64_t Backoff(int n) const;

  // Group commit for the small, frequent worker writes (heartbeats, worker
  // rows): each caller queues its operation; whoever finds no batch running
  // becomes the leader, takes the writer, runs every queued operation in one
  // BEGIN IMMEDIATE transaction in queue order, commits once and wakes the
  // others. Equivalent to one transaction per operation (the writer mutex is
  // held throughout; a failed COMMIT fails every operation of the batch)
  // provided each operation writes nothing when it fails (single-statement
  // writes). Saves a WAL commit (page writes, locks) per heartbeat.
  struct GroupOp;
  absl::Status RunGrouped(const std::function<absl::Status(Db*)>& op);

  StoreConfig config_;
  int schema_version_ = 0;
  std::mutex mu_;  // guards writer_
  std::unique_ptr<Db> writer_;
  std::mutex group_mu_;  // guards group_queue_, group_leader_
  std::vector<GroupOp*> group_queue_;
  bool group_leader_ = false;
  std::mutex readers_mu_;
  std::condition_variable readers_cv_;
  std::vector<std::unique_ptr<Db>> readers_;
  // Long-poll wake-ups.
  std::mutex work_mu_;
  std::condition_variable work_cv_;
  uint64_t work_generation_ = 0;
  bool shutdown_ = false;
};

// Online backup of the SQLite database at `db_path` into the new file
// `out_path` through a read-only connection of its own (safe while another
// process serves and writes it): copies into out_path + ".partial", then
// renames. NOT_FOUND without a database, ALREADY_EXISTS if out_path exists.
absl::Status BackupDatabaseFile(const std::string& db_path,
                                const std::string& out_path);

// Job-state names as stored ("QUEUED", ...) and back.
const char* JobStateName(v1::JobState state);
v1::JobState ParseJobState(const std::string& name);
v1::JobKind ParseJobKind(const std::string& name);

}  // namespace mtmarl::store

#endif  // MTMARL_SERVER_STORE_STORE_H_

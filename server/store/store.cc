// File: server/store/store.cc
//
// Store's lifecycle and the machinery the other store_*.cc files share:
// job-state names, opening (read-write with migration and restart grace, or
// read-only), the read-connection pool, the writer's transactions
// (WithWriteTxn, group commit), the long-poll wake-ups, retry backoff, and
// the dependency-graph transitions (failure propagation, unblocking).
// Store's other methods, by responsibility: store_submit.cc, store_queries.cc,
// store_results.cc, store_control.cc, store_leases.cc, store_reports.cc,
// store_artifacts.cc, store_backup.cc.

#include "server/store/store.h"

#include <sys/stat.h>

#include <algorithm>
#include <chrono>
#include <cmath>

#include "absl/strings/str_cat.h"
#include "common/logging.h"
#include "common/status_macros.h"
#include "server/store/schema.h"
#include "server/store/store_internal.h"

namespace mtmarl::store {

const char* JobStateName(v1::JobState state) {
  switch (state) {
    case v1::BLOCKED:
      return "BLOCKED";
    case v1::QUEUED:
      return "QUEUED";
    case v1::LEASED:
      return "LEASED";
    case v1::RUNNING:
      return "RUNNING";
    case v1::CANCELLING:
      return "CANCELLING";
    case v1::SUCCEEDED:
      return "SUCCEEDED";
    case v1::FAILED:
      return "FAILED";
    case v1::CANCELLED:
      return "CANCELLED";
    case v1::UPSTREAM_FAILED:
      return "UPSTREAM_FAILED";
    default:
      return "UNSPECIFIED";
  }
}

v1::JobState ParseJobState(const std::string& name) {
  v1::JobState s;
  return v1::JobState_Parse(name, &s) ? s : v1::JOB_STATE_UNSPECIFIED;
}

v1::JobKind ParseJobKind(const std::string& name) {
  if (name == "collect") return v1::COLLECT;
  if (name == "train") return v1::TRAIN;
  if (name == "eval") return v1::EVAL;
  if (name == "import") return v1::IMPORT;
  return v1::JOB_KIND_UNSPECIFIED;
}

Store::ReadConn Store::Reader() {
  std::unique_lock<std::mutex> lock(readers_mu_);
  readers_cv_.wait(lock, [&] { return !readers_.empty(); });
  std::unique_ptr<Db> db = std::move(readers_.back());
  readers_.pop_back();
  return ReadConn(this, std::move(db));
}

void Store::ReleaseReader(std::unique_ptr<Db> db) {
  std::lock_guard<std::mutex> lock(readers_mu_);
  readers_.push_back(std::move(db));
  readers_cv_.notify_one();
}

absl::StatusOr<std::unique_ptr<Store>> Store::Open(const StoreConfig& config) {
  std::unique_ptr<Store> store(new Store());
  store->config_ = config;
  if (!store->config_.clock) {
    store->config_.clock = [] {
      return std::chrono::duration_cast<std::chrono::milliseconds>(
                 std::chrono::system_clock::now().time_since_epoch())
          .count();
    };
  }
  if (config.read_only) return OpenReadOnly(std::move(store));
  DbOptions wopts;
  wopts.busy_timeout_ms = config.busy_timeout_ms;
  wopts.synchronous = config.synchronous;
  ASSIGN_OR_RETURN(store->writer_, Db::Open(config.db_path, wopts));
  ASSIGN_OR_RETURN(store->schema_version_,
                   Migrate(store->writer_.get(), store->Now()));
  RETURN_IF_ERROR(store->QuickCheck());
  // Restart grace: leases in flight get one TTL from now.
  {
    ASSIGN_OR_RETURN(Stmt s,
                     store->writer_->Prepare(
                         "UPDATE jobs SET lease_expires_at_ms = "
                         "MAX(lease_expires_at_ms, ?1) "
                         "WHERE state IN ('LEASED','RUNNING','CANCELLING')"));
    RETURN_IF_ERROR(s.Bind(1, store->Now() + config.lease_ttl_ms).Run());
    int64_t n = store->writer_->Changes();
    if (n > 0) {
      MT_LOG(INFO) << "restart: " << n << " lease(s) in flight get "
                   << config.lease_ttl_ms << " ms of grace to re-attach";
    }
  }
  DbOptions ropts;
  ropts.read_only = true;
  ropts.busy_timeout_ms = config.busy_timeout_ms;
  for (int i = 0; i < std::max(1, config.read_connections); ++i) {
    ASSIGN_OR_RETURN(auto r, Db::Open(config.db_path, ropts));
    store->readers_.push_back(std::move(r));
  }
  return store;
}

absl::StatusOr<std::unique_ptr<Store>> Store::OpenReadOnly(
    std::unique_ptr<Store> store) {
  const StoreConfig& config = store->config_;
  const std::string& path = config.db_path;
  struct stat st;
  if (::stat(path.c_str(), &st) != 0) {
    return absl::FailedPreconditionError(absl::StrCat(
        "no index at ", path,
        " and its data dir is read-only, so none can be created; make the "
        "data dir writable (or point --data-dir at an existing one)"));
  }
  // A non-empty WAL holds committed transactions (the last mtcoord did not
  // stop cleanly): read through it (needs its -shm file). An empty or absent
  // WAL: immutable=1, the only way to open a WAL-mode file on a read-only
  // file system without its -shm.
  struct stat wal;
  const bool wal_in_use =
      ::stat((path + "-wal").c_str(), &wal) == 0 && wal.st_size > 0;
  DbOptions opts;
  opts.read_only = true;
  opts.immutable = !wal_in_use;
  opts.busy_timeout_ms = config.busy_timeout_ms;
  auto writer = Db::Open(path, opts);
  if (!writer.ok()) {
    return Annotate(
        writer.status(),
        wal_in_use
            ? absl::StrCat("opening ", path,
                           " read-only: its write-ahead log (-wal) holds "
                           "transactions not yet merged (the last mtcoord did "
                           "not stop cleanly) and they cannot be read without "
                           "its -shm file on a read-only data dir; make the "
                           "data dir writable and start mtcoord once")
            : absl::StrCat("opening ", path, " read-only"));
  }
  store->writer_ = std::move(*writer);
  ASSIGN_OR_RETURN(int version, CurrentSchemaVersion(store->writer_.get()));
  if (version != LatestSchemaVersion()) {
    return absl::FailedPreconditionError(absl::StrCat(
        "the index ", path, " has schema version ", version,
        " but this mtcoord uses version ", LatestSchemaVersion(),
        ", and its data dir is read-only, so it cannot be migrated; make the "
        "data dir writable and start mtcoord once (it migrates), or serve it "
        "with the mtcoord version that wrote it"));
  }
  store->schema_version_ = version;
  RETURN_IF_ERROR(store->QuickCheck());
  for (int i = 0; i < std::max(1, config.read_connections); ++i) {
    ASSIGN_OR_RETURN(auto r, Db::Open(path, opts));
    store->readers_.push_back(std::move(r));
  }
  MT_LOG(WARNING) << "index " << path << " opened read-only"
                  << (wal_in_use ? " (reading through its WAL)" : "")
                  << ": reads are served, every write is refused";
  return store;
}

Store::~Store() {
  readers_.clear();
  writer_.reset();  // the writer closes last
}

int64_t Store::Backoff(int n) const {
  if (n <= 0) return 0;
  double v =
      static_cast<double>(config_.backoff_base_ms) * std::pow(2.0, n - 1);
  return static_cast<int64_t>(
      std::min<double>(v, static_cast<double>(config_.backoff_max_ms)));
}

absl::Status Store::WithWriteTxn(const std::function<absl::Status(Db*)>& body,
                                 bool commit) {
  std::lock_guard<std::mutex> lock(mu_);
  return WithWriteTxnLocked(body, commit);
}

absl::Status Store::WithWriteTxnLocked(
    const std::function<absl::Status(Db*)>& body, bool commit) {
  Db* db = writer_.get();
  Txn txn(db);  // rolls back unless committed
  RETURN_IF_ERROR(txn.status());
  RETURN_IF_ERROR(body(db));
  return commit ? txn.Commit() : absl::OkStatus();
}

struct Store::GroupOp {
  const std::function<absl::Status(Db*)>* fn;
  absl::Status status;
  bool done = false;
  std::condition_variable cv;
};

absl::Status Store::RunGrouped(const std::function<absl::Status(Db*)>& op) {
  if (!config_.group_commit) return WithWriteTxn(op);
  GroupOp me;
  me.fn = &op;
  std::unique_lock<std::mutex> g(group_mu_);
  group_queue_.push_back(&me);
  while (!me.done) {
    if (group_leader_) {
      me.cv.wait(g);
      continue;
    }
    group_leader_ = true;
    std::vector<GroupOp*> batch;
    batch.swap(group_queue_);
    g.unlock();
    // Each operation's failure is its own; a failed BEGIN or COMMIT fails
    // them all.
    const absl::Status s = WithWriteTxn([&](Db* db) {
      for (GroupOp* p : batch) p->status = (*p->fn)(db);
      return absl::OkStatus();
    });
    if (!s.ok()) {
      for (GroupOp* p : batch) p->status = s;
    }
    g.lock();
    for (GroupOp* p : batch) {
      p->done = true;
      if (p != &me) p->cv.notify_one();
    }
    group_leader_ = false;
    // Hand the leadership to the oldest waiter.
    if (!group_queue_.empty()) group_queue_.front()->cv.notify_one();
  }
  return me.status;
}

void Store::WaitForWork(int64_t deadline_ms) {
  std::unique_lock<std::mutex> lock(work_mu_);
  const uint64_t gen = work_generation_;
  const int64_t wait = deadline_ms - Now();
  if (wait <= 0 || shutdown_) return;
  work_cv_.wait_for(lock, std::chrono::milliseconds(wait),
                    [&] { return shutdown_ || work_generation_ != gen; });
}

void Store::Notify() {
  {
    std::lock_guard<std::mutex> lock(work_mu_);
    ++work_generation_;
  }
  work_cv_.notify_all();
}

void Store::Shutdown() {
  {
    std::lock_guard<std::mutex> lock(work_mu_);
    shutdown_ = true;
  }
  work_cv_.notify_all();
}

absl::Status Store::PropagateFailureLocked(const std::string& job_id,
                                           const std::string& why) {
  ASSIGN_OR_RETURN(Stmt s,
                   writer_->Prepare("WITH RECURSIVE down(id) AS (SELECT job_id "
                                    "FROM job_deps WHERE dep_id=?1 "
                                    "UNION SELECT d.job_id FROM job_deps d "
                                    "JOIN down ON d.dep_id = down.id) "
                                    "UPDATE jobs SET state='UPSTREAM_FAILED', "
                                    "message=?2, updated_at_ms=?3, "
                                    "finished_at_ms=?3 WHERE id IN (SELECT id "
                                    "FROM down) AND state='BLOCKED'"));
  return s.Bind(1, job_id)
      .Bind(2, absl::StrCat("dependency ", job_id, " ", why))
      .Bind(3, Now())
      .Run();
}

absl::Status Store::UnblockDependentsLocked(const std::string& job_id) {
  ASSIGN_OR_RETURN(
      Stmt s,
      writer_->Prepare("UPDATE jobs SET state='QUEUED', not_before_ms=0, "
                       "updated_at_ms=?2 WHERE state="
                       "'BLOCKED' AND id IN (SELECT job_id FROM job_deps WHERE "
                       "dep_id=?1) AND NOT "
                       "EXISTS (SELECT 1 FROM job_deps d JOIN jobs o ON o.id = "
                       "d.dep_id WHERE "
                       "d.job_id = jobs.id AND o.state != 'SUCCEEDED')"));
  return s.Bind(1, job_id).Bind(2, Now()).Run();
}

}  // namespace mtmarl::store

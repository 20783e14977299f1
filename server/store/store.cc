#include "server/store/store.h"

#include <openssl/rand.h>
#include <sqlite3.h>
#include <sys/stat.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <map>
#include <set>
#include <thread>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_join.h"
#include "common/logging.h"
#include "common/status_macros.h"
#include "nlohmann/json.hpp"
#include "server/store/schema.h"

namespace mtmarl::store {

using json = nlohmann::json;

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
  return v1::JOB_KIND_UNSPECIFIED;
}

namespace {

const char* KindName(v1::JobKind k) {
  switch (k) {
    case v1::COLLECT:
      return "collect";
    case v1::TRAIN:
      return "train";
    case v1::EVAL:
      return "eval";
    default:
      return "";
  }
}

bool IsTerminal(const std::string& state) {
  return state == "SUCCEEDED" || state == "FAILED" || state == "CANCELLED" ||
         state == "UPSTREAM_FAILED";
}

bool IsActive(const std::string& state) {
  return state == "LEASED" || state == "RUNNING" || state == "CANCELLING";
}

std::string NewToken() {
  unsigned char bytes[16];
  if (RAND_bytes(bytes, sizeof(bytes)) != 1) {
    // Fall back to the clock; still unique per attempt because the attempt
    // number is part of the lease.
    auto t = std::chrono::steady_clock::now().time_since_epoch().count();
    for (size_t i = 0; i < sizeof(bytes); ++i)
      bytes[i] = static_cast<unsigned char>(t >> (i % 8));
  }
  static const char kHex[] = "0123456789abcdef";
  std::string out;
  for (unsigned char b : bytes) {
    out.push_back(kHex[b >> 4]);
    out.push_back(kHex[b & 15]);
  }
  return out;
}

std::string JsonOr(const std::string& text, const char* fallback) {
  return text.empty() ? fallback : text;
}

// Page tokens are the last seen sequence number, as decimal text.
int64_t ParsePageToken(const std::string& token) {
  if (token.empty()) return 0;
  try {
    return std::stoll(token);
  } catch (...) {
    return -1;
  }
}

constexpr const char* kJobColumns =
    "j.id, j.kind, j.state, j.queue, COALESCE(j.cell_id,''), j.attempt, "
    "COALESCE(j.worker_id,''), "
    "j.progress_step, j.progress_total, j.progress_phase, j.progress_message, "
    "j.message, "
    "j.created_at_ms, j.updated_at_ms, j.not_before_ms, "
    "COALESCE(j.lease_expires_at_ms,0), "
    "j.error_count, j.lost_count, j.preempt_count, j.paused, j.axes, "
    "j.payload, j.seq, j.max_error_retries, j.max_lost_retries";

void FillJob(const Stmt& s, v1::Job* job, bool with_payload) {
  job->set_id(s.Text(0));
  job->set_kind(ParseJobKind(s.Text(1)));
  job->set_state(ParseJobState(s.Text(2)));
  job->set_queue(s.Text(3));
  job->set_cell_id(s.Text(4));
  job->set_attempt(static_cast<int32_t>(s.Int(5)));
  job->set_worker_id(s.Text(6));
  job->mutable_progress()->set_step(s.Int(7));
  job->mutable_progress()->set_total_steps(s.Int(8));
  job->mutable_progress()->set_phase(s.Text(9));
  job->mutable_progress()->set_message(s.Text(10));
  job->set_message(s.Text(11));
  job->set_created_at_ms(s.Int(12));
  job->set_updated_at_ms(s.Int(13));
  job->set_not_before_ms(s.Int(14));
  job->set_lease_expires_at_ms(s.Int(15));
  job->set_error_count(static_cast<int32_t>(s.Int(16)));
  job->set_lost_count(static_cast<int32_t>(s.Int(17)));
  job->set_preempt_count(static_cast<int32_t>(s.Int(18)));
  job->set_paused(s.Int(19) != 0);
  job->set_max_error_retries(static_cast<int32_t>(s.Int(23)));
  job->set_max_lost_retries(static_cast<int32_t>(s.Int(24)));
  job->set_axes_json(s.Text(20));
  if (with_payload) job->set_payload_json(s.Text(21));
}

}  // namespace

// ---------------------------------------------------------------- readers

class Store::ReadConn {
 public:
  ReadConn(Store* store, std::unique_ptr<Db> db)
      : store_(store), db_(std::move(db)) {}
  ReadConn(ReadConn&& o) noexcept : store_(o.store_), db_(std::move(o.db_)) {}
  ~ReadConn() {
    if (db_) store_->ReleaseReader(std::move(db_));
  }
  Db* operator->() { return db_.get(); }
  Db* get() { return db_.get(); }

 private:
  Store* store_;
  std::unique_ptr<Db> db_;
};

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

// ---------------------------------------------------------------- open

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

absl::Status Store::QuickCheck() {
  std::lock_guard<std::mutex> lock(mu_);
  ASSIGN_OR_RETURN(Stmt s, writer_->Prepare("PRAGMA quick_check"));
  ASSIGN_OR_RETURN(bool row, s.Step());
  std::string r = row ? s.Text(0) : "";
  if (r != "ok") {
    return absl::DataLossError(
        absl::StrCat("PRAGMA quick_check on ", config_.db_path, " reports: ", r,
                     "; restore a backup (mtcoord backup) or salvage "
                     "with `sqlite3 FILE .recover`"));
  }
  return absl::OkStatus();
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

// ---------------------------------------------------------------- sweeps

absl::StatusOr<std::optional<v1::SubmitResponse>> Store::FindSubmitRequest(
    const std::string& request_id) {
  if (request_id.empty()) return std::optional<v1::SubmitResponse>();
  ReadConn db = Reader();
  ASSIGN_OR_RETURN(
      Stmt s,
      db->Prepare("SELECT response FROM submit_requests WHERE request_id=?1"));
  s.Bind(1, request_id);
  ASSIGN_OR_RETURN(bool row, s.Step());
  if (!row) return std::optional<v1::SubmitResponse>();
  v1::SubmitResponse resp;
  if (!resp.ParseFromString(s.Text(0)))
    return absl::DataLossError("corrupt stored response");
  resp.set_replayed(true);
  return std::optional<v1::SubmitResponse>(resp);
}

absl::StatusOr<v1::SubmitResponse> Store::Submit(const sweep::ExpandedSweep& sw,
                                                 const std::string& spec_yaml,
                                                 const std::string& request_id,
                                                 bool extend, int max_listed) {
  if (max_listed <= 0) max_listed = 1000;
  v1::SubmitResponse resp;
  bool any_queued = false;
  RETURN_IF_ERROR(WithWriteTxn([&](Db* db) -> absl::Status {
    const int64_t now = Now();
    if (!request_id.empty()) {
      ASSIGN_OR_RETURN(
          Stmt s,
          db->Prepare(
              "SELECT response FROM submit_requests WHERE request_id=?1"));
      s.Bind(1, request_id);
      ASSIGN_OR_RETURN(bool row, s.Step());
      if (row) {
        if (!resp.ParseFromString(s.Text(0)))
          return absl::DataLossError("corrupt stored response");
        resp.set_replayed(true);
        return absl::OkStatus();
      }
    }
    bool sweep_paused = false;
    {
      ASSIGN_OR_RETURN(
          Stmt s,
          db->Prepare(
              "SELECT id, spec_hash, paused, axes FROM sweeps WHERE name=?1"));
      s.Bind(1, sw.name);
      ASSIGN_OR_RETURN(bool row, s.Step());
      if (row) {
        const std::string old_hash = s.Text(1);
        sweep_paused = s.Int(2) != 0;
        json axes = json::parse(s.Text(3), nullptr, false);
        if (old_hash != sw.spec_hash) {
          if (!extend) {
            return absl::AlreadyExistsError(absl::StrCat(
                "sweep '", sw.name, "' (", s.Text(0),
                ") already exists with a different expansion; "
                "re-submit with --extend to add the "
                "new cells to it (existing cells are kept), or give "
                "the sweep a new name"));
          }
          std::vector<std::string> merged =
              axes.is_array() ? axes.get<std::vector<std::string>>()
                              : std::vector<std::string>{};
          for (const auto& a : sw.axes) {
            if (std::find(merged.begin(), merged.end(), a) == merged.end())
              merged.push_back(a);
          }
          ASSIGN_OR_RETURN(
              Stmt u,
              db->Prepare("UPDATE sweeps SET spec_yaml=?2, spec_hash=?3, "
                          "axes=?4, updated_at_ms=?5 WHERE name=?1"));
          RETURN_IF_ERROR(u.Bind(1, sw.name)
                              .Bind(2, spec_yaml)
                              .Bind(3, sw.spec_hash)
                              .Bind(4, json(merged).dump())
                              .Bind(5, now)
                              .Run());
        }
      } else {
        ASSIGN_OR_RETURN(
            Stmt ins,
            db->Prepare("INSERT INTO sweeps(id, name, env, spec_yaml, "
                        "spec_hash, axes, created_at_ms, updated_at_ms) "
                        "VALUES (?1,?2,?3,?4,?5,?6,?7,?7)"));
        RETURN_IF_ERROR(ins.Bind(1, sw.id)
                            .Bind(2, sw.name)
                            .Bind(3, sw.env)
                            .Bind(4, spec_yaml)
                            .Bind(5, sw.spec_hash)
                            .Bind(6, json(sw.axes).dump())
                            .Bind(7, now)
                            .Run());
      }
    }
    resp.set_sweep_id(sw.id);
    resp.set_name(sw.name);
    resp.set_num_cells(static_cast<int32_t>(sw.cells.size()));
    resp.set_num_collect_jobs(sw.num_collect);
    resp.set_num_train_jobs(sw.num_train);
    resp.set_num_eval_jobs(sw.num_eval);
    resp.set_spec_hash(sw.spec_hash);
    for (const auto& a : sw.axes) resp.add_axes(a);

    int new_cells = 0;
    for (const auto& cell : sw.cells) {
      ASSIGN_OR_RETURN(
          Stmt ins, db->Prepare("INSERT OR IGNORE INTO cells(id, params, axes, "
                                "created_at_ms) VALUES (?1,?2,?3,?4)"));
      RETURN_IF_ERROR(ins.Bind(1, cell.id)
                          .Bind(2, cell.params.dump())
                          .Bind(3, cell.axes.dump())
                          .Bind(4, now)
                          .Run());
      const bool is_new = db->Changes() > 0;
      new_cells += is_new;
      ASSIGN_OR_RETURN(
          Stmt link,
          db->Prepare("INSERT OR IGNORE INTO sweep_cells(sweep_id, cell_id) "
                      "VALUES (?1,?2)"));
      RETURN_IF_ERROR(link.Bind(1, sw.id).Bind(2, cell.id).Run());
      if (resp.cells_size() < max_listed) {
        auto* c = resp.add_cells();
        c->set_id(cell.id);
        c->set_axes_json(cell.axes.dump());
        c->set_params_json(cell.params.dump());
        c->set_existed(!is_new);
      }
    }
    int new_jobs = 0;
    for (const auto& job : sw.jobs) {
      // Initial state from the dependencies' current states.
      std::string state = "QUEUED";
      std::string message;
      for (const auto& dep : job.depends_on) {
        ASSIGN_OR_RETURN(Stmt q,
                         db->Prepare("SELECT state FROM jobs WHERE id=?1"));
        q.Bind(1, dep);
        ASSIGN_OR_RETURN(bool row, q.Step());
        const std::string ds = row ? q.Text(0) : "BLOCKED";
        if (ds == "FAILED" || ds == "CANCELLED" || ds == "UPSTREAM_FAILED") {
          state = "UPSTREAM_FAILED";
          message = absl::StrCat("dependency ", dep, " is ", ds,
                                 " (mtctl retry to re-run it)");
          break;
        }
        if (ds != "SUCCEEDED") state = "BLOCKED";
      }
      ASSIGN_OR_RETURN(
          Stmt ins,
          db->Prepare(
              "INSERT OR IGNORE INTO jobs(id, kind, queue, state, cell_id, "
              "axes, payload, priority, paused, max_error_retries, "
              "max_lost_retries, message, created_at_ms, updated_at_ms) "
              "VALUES (?1,?2,?3,?4,?5,?6,?7,?8,?9,?10,?11,?12,?13,?13)"));
      ins.Bind(1, job.id)
          .Bind(2, sweep::JobKindName(job.kind))
          .Bind(3, job.queue)
          .Bind(4, state);
      if (job.cell_id.empty()) {
        ins.BindNull(5);
      } else {
        ins.Bind(5, job.cell_id);
      }
      RETURN_IF_ERROR(ins.Bind(6, job.axes.dump())
                          .Bind(7, job.payload.dump())
                          .Bind(8, job.priority)
                          .Bind(9, sweep_paused ? 1 : 0)
                          .Bind(10, job.max_error_retries)
                          .Bind(11, job.max_lost_retries)
                          .Bind(12, message)
                          .Bind(13, now)
                          .Run());
      const bool is_new = db->Changes() > 0;
      if (is_new) {
        ++new_jobs;
        any_queued |= state == "QUEUED";
        for (const auto& dep : job.depends_on) {
          ASSIGN_OR_RETURN(
              Stmt d,
              db->Prepare("INSERT OR IGNORE INTO job_deps(job_id, dep_id) "
                          "VALUES (?1,?2)"));
          RETURN_IF_ERROR(d.Bind(1, job.id).Bind(2, dep).Run());
        }
      }
      ASSIGN_OR_RETURN(
          Stmt link,
          db->Prepare("INSERT OR IGNORE INTO sweep_jobs(sweep_id, job_id) "
                      "VALUES (?1,?2)"));
      RETURN_IF_ERROR(link.Bind(1, sw.id).Bind(2, job.id).Run());
      if (resp.jobs_size() < max_listed) {
        auto* j = resp.add_jobs();
        j->set_id(job.id);
        j->set_kind(static_cast<v1::JobKind>(job.kind));
        j->set_queue(job.queue);
        for (const auto& d : job.depends_on) j->add_depends_on(d);
        j->set_cell_id(job.cell_id);
        j->set_existed(!is_new);
        j->set_payload_json(job.payload.dump());
      }
    }
    resp.set_new_cells(new_cells);
    resp.set_new_jobs(new_jobs);
    if (!request_id.empty()) {
      ASSIGN_OR_RETURN(
          Stmt s,
          db->Prepare("INSERT INTO submit_requests(request_id, sweep_id, "
                      "response, created_at_ms) VALUES (?1,?2,?3,?4)"));
      RETURN_IF_ERROR(s.Bind(1, request_id)
                          .Bind(2, sw.id)
                          .BindBlob(3, resp.SerializeAsString())
                          .Bind(4, now)
                          .Run());
    }
    return absl::OkStatus();
  }));
  if (any_queued) Notify();
  return resp;
}

absl::StatusOr<std::string> Store::ResolveSweepId(
    Db* db, const std::string& id_or_name) {
  ASSIGN_OR_RETURN(Stmt s,
                   db->Prepare("SELECT id FROM sweeps WHERE id=?1 OR name=?1"));
  s.Bind(1, id_or_name);
  ASSIGN_OR_RETURN(bool row, s.Step());
  if (!row) {
    return absl::NotFoundError(absl::StrCat("no sweep with id or name '",
                                            id_or_name,
                                            "' (mtctl status lists sweeps)"));
  }
  return s.Text(0);
}

absl::StatusOr<v1::Sweep> Store::GetSweepWith(Db* db,
                                              const std::string& sweep_id,
                                              bool with_spec) {
  ASSIGN_OR_RETURN(
      Stmt s,
      db->Prepare("SELECT id, name, env, created_at_ms, paused, spec_yaml, "
                  "axes FROM sweeps WHERE id=?1"));
  s.Bind(1, sweep_id);
  ASSIGN_OR_RETURN(bool row, s.Step());
  if (!row)
    return absl::NotFoundError(absl::StrCat("no sweep '", sweep_id, "'"));
  v1::Sweep out;
  out.set_id(s.Text(0));
  out.set_name(s.Text(1));
  out.set_env(s.Text(2));
  out.set_created_at_ms(s.Int(3));
  out.set_paused(s.Int(4) != 0);
  if (with_spec) out.set_spec_yaml(s.Text(5));
  json axes = json::parse(s.Text(6), nullptr, false);
  if (axes.is_array()) {
    for (const auto& a : axes) out.add_axes(a.get<std::string>());
  }
  ASSIGN_OR_RETURN(
      Stmt c,
      db->Prepare(
          "SELECT j.state, j.kind, COUNT(*), SUM(CASE WHEN j.progress_total > "
          "0 "
          "THEN MIN(1.0, 1.0 * j.progress_step / j.progress_total) ELSE 0 END) "
          "FROM sweep_jobs sj JOIN jobs j ON j.id = sj.job_id "
          "WHERE sj.sweep_id=?1 GROUP BY j.state, j.kind"));
  c.Bind(1, sweep_id);
  int total = 0;
  double progress = 0;
  std::map<std::string, int> by_state;
  while (true) {
    ASSIGN_OR_RETURN(bool r, c.Step());
    if (!r) break;
    const std::string state = c.Text(0);
    const int n = static_cast<int>(c.Int(2));
    by_state[state] += n;
    (*out.mutable_jobs_by_kind())[c.Text(1)] += n;
    total += n;
    progress += IsTerminal(state) ? n : c.Double(3);
  }
  for (const auto& kv : by_state)
    (*out.mutable_jobs_by_state())[kv.first] = kv.second;
  out.set_progress(total > 0 ? progress / total : 0);
  ASSIGN_OR_RETURN(
      Stmt cc,
      db->Prepare("SELECT COUNT(*) FROM sweep_cells WHERE sweep_id=?1"));
  cc.Bind(1, sweep_id);
  ASSIGN_OR_RETURN(bool r2, cc.Step());
  out.set_num_cells(r2 ? static_cast<int32_t>(cc.Int(0)) : 0);
  auto count = [&](const char* st) {
    return by_state.count(st) ? by_state[st] : 0;
  };
  const int active = count("LEASED") + count("RUNNING") + count("CANCELLING");
  const int pending = count("QUEUED") + count("BLOCKED");
  const int failed = count("FAILED") + count("UPSTREAM_FAILED");
  std::string status;
  if (active > 0) {
    status = "running";
  } else if (pending > 0) {
    status = out.paused() ? "paused" : "queued";
  } else if (failed > 0) {
    status = "failed";
  } else if (count("CANCELLED") > 0 && count("SUCCEEDED") == 0) {
    status = "cancelled";
  } else if (count("CANCELLED") > 0) {
    status = "partially_cancelled";
  } else {
    status = "succeeded";
  }
  out.set_status(status);
  return out;
}

absl::StatusOr<v1::Sweep> Store::GetSweep(const std::string& id_or_name) {
  ReadConn db = Reader();
  ASSIGN_OR_RETURN(std::string id, ResolveSweepId(db.get(), id_or_name));
  return GetSweepWith(db.get(), id, true);
}

absl::StatusOr<v1::ListSweepsResponse> Store::ListSweeps(
    const v1::ListSweepsRequest& request) {
  ReadConn db = Reader();
  int page =
      request.page_size() <= 0 ? 100 : std::min(request.page_size(), 1000);
  int64_t after = ParsePageToken(request.page_token());
  if (after < 0) return absl::InvalidArgumentError("invalid page_token");
  ASSIGN_OR_RETURN(
      Stmt s,
      db->Prepare("SELECT id, rowid FROM sweeps WHERE (?1 = 0 OR rowid < ?1) "
                  "ORDER BY rowid DESC LIMIT ?2"));
  s.Bind(1, after).Bind(2, page + 1);
  std::vector<std::pair<std::string, int64_t>> ids;
  while (true) {
    ASSIGN_OR_RETURN(bool r, s.Step());
    if (!r) break;
    ids.emplace_back(s.Text(0), s.Int(1));
  }
  v1::ListSweepsResponse out;
  for (size_t i = 0; i < ids.size() && static_cast<int>(i) < page; ++i) {
    ASSIGN_OR_RETURN(*out.add_sweeps(),
                     GetSweepWith(db.get(), ids[i].first, false));
  }
  if (static_cast<int>(ids.size()) > page) {
    out.set_next_page_token(std::to_string(ids[page - 1].second));
  }
  return out;
}

// ---------------------------------------------------------------- jobs

absl::StatusOr<v1::ListJobsResponse> Store::ListJobs(
    const v1::ListJobsRequest& request) {
  ReadConn db = Reader();
  int page =
      request.page_size() <= 0 ? 100 : std::min(request.page_size(), 1000);
  int64_t after = ParsePageToken(request.page_token());
  if (after < 0) return absl::InvalidArgumentError("invalid page_token");
  std::string sweep_id;
  if (!request.sweep().empty()) {
    ASSIGN_OR_RETURN(sweep_id, ResolveSweepId(db.get(), request.sweep()));
  }
  std::string where = " WHERE 1=1";
  if (!sweep_id.empty())
    where += " AND j.id IN (SELECT job_id FROM sweep_jobs WHERE sweep_id=?1)";
  json states = json::array(), kinds = json::array();
  for (int s : request.states())
    states.push_back(JobStateName(static_cast<v1::JobState>(s)));
  for (int k : request.kinds())
    kinds.push_back(KindName(static_cast<v1::JobKind>(k)));
  if (!states.empty())
    where += " AND j.state IN (SELECT value FROM json_each(?2))";
  if (!kinds.empty())
    where += " AND j.kind IN (SELECT value FROM json_each(?3))";
  if (!request.queue().empty()) where += " AND j.queue = ?4";
  if (!request.worker_id().empty()) where += " AND j.worker_id = ?5";
  if (!request.cell_id().empty()) where += " AND j.cell_id = ?6";
  auto bind = [&](Stmt& s) {
    if (!sweep_id.empty()) s.Bind(1, sweep_id);
    if (!states.empty()) s.Bind(2, states.dump());
    if (!kinds.empty()) s.Bind(3, kinds.dump());
    if (!request.queue().empty()) s.Bind(4, request.queue());
    if (!request.worker_id().empty()) s.Bind(5, request.worker_id());
    if (!request.cell_id().empty()) s.Bind(6, request.cell_id());
  };
  v1::ListJobsResponse out;
  {
    ASSIGN_OR_RETURN(Stmt c,
                     db->Prepare("SELECT COUNT(*) FROM jobs j" + where));
    bind(c);
    ASSIGN_OR_RETURN(bool r, c.Step());
    out.set_total(r ? static_cast<int32_t>(c.Int(0)) : 0);
  }
  ASSIGN_OR_RETURN(Stmt s, db->Prepare(absl::StrCat(
                               "SELECT ", kJobColumns, " FROM jobs j", where,
                               " AND j.seq > ?7 ORDER BY j.seq LIMIT ?8")));
  bind(s);
  s.Bind(7, after).Bind(8, page + 1);
  int64_t last_seq = 0;
  int n = 0;
  bool more = false;
  while (true) {
    ASSIGN_OR_RETURN(bool r, s.Step());
    if (!r) break;
    if (n == page) {
      more = true;
      break;
    }
    FillJob(s, out.add_jobs(), false);
    last_seq = s.Int(22);
    ++n;
  }
  if (more) out.set_next_page_token(std::to_string(last_seq));
  return out;
}

absl::StatusOr<v1::JobDetail> Store::GetJob(const std::string& job_id) {
  v1::JobDetail out;
  {
    ASSIGN_OR_RETURN(auto ck, ListCheckpoints(job_id));
    for (auto& c : *ck.mutable_checkpoints())
      *out.add_checkpoints() = std::move(c);
  }
  ReadConn db = Reader();
  {
    ASSIGN_OR_RETURN(Stmt s,
                     db->Prepare(absl::StrCat("SELECT ", kJobColumns,
                                              " FROM jobs j WHERE j.id=?1")));
    s.Bind(1, job_id);
    ASSIGN_OR_RETURN(bool r, s.Step());
    if (!r) {
      return absl::NotFoundError(
          absl::StrCat("no job '", job_id, "' (mtctl ls jobs lists job ids)"));
    }
    FillJob(s, out.mutable_job(), true);
  }
  {
    ASSIGN_OR_RETURN(
        Stmt s, db->Prepare("SELECT dep_id FROM job_deps WHERE job_id=?1"));
    s.Bind(1, job_id);
    while (true) {
      ASSIGN_OR_RETURN(bool r, s.Step());
      if (!r) break;
      out.mutable_job()->add_depends_on(s.Text(0));
    }
  }
  {
    ASSIGN_OR_RETURN(
        Stmt s, db->Prepare("SELECT job_id FROM job_deps WHERE dep_id=?1"));
    s.Bind(1, job_id);
    while (true) {
      ASSIGN_OR_RETURN(bool r, s.Step());
      if (!r) break;
      out.add_dependents(s.Text(0));
    }
  }
  {
    ASSIGN_OR_RETURN(
        Stmt s,
        db->Prepare("SELECT attempt, worker_id, outcome, started_at_ms, "
                    "COALESCE(ended_at_ms,0), message, exit_code, provenance "
                    "FROM attempts WHERE job_id=?1 ORDER BY attempt"));
    s.Bind(1, job_id);
    while (true) {
      ASSIGN_OR_RETURN(bool r, s.Step());
      if (!r) break;
      auto* a = out.add_attempts();
      a->set_attempt(static_cast<int32_t>(s.Int(0)));
      a->set_worker_id(s.Text(1));
      v1::AttemptOutcome o;
      a->set_outcome(v1::AttemptOutcome_Parse(s.Text(2), &o)
                         ? o
                         : v1::ATTEMPT_OUTCOME_UNSPECIFIED);
      a->set_started_at_ms(s.Int(3));
      a->set_ended_at_ms(s.Int(4));
      a->set_message(s.Text(5));
      a->set_exit_code(static_cast<int32_t>(s.Int(6)));
      a->set_provenance_json(s.Text(7));
    }
  }
  {
    ASSIGN_OR_RETURN(
        Stmt s, db->Prepare("SELECT name, digest, size_bytes FROM job_outputs "
                            "WHERE job_id=?1 ORDER BY name"));
    s.Bind(1, job_id);
    while (true) {
      ASSIGN_OR_RETURN(bool r, s.Step());
      if (!r) break;
      auto* o = out.add_outputs();
      o->set_name(s.Text(0));
      o->set_digest(s.Text(1));
      o->set_size_bytes(s.Int(2));
    }
  }
  return out;
}

absl::StatusOr<std::vector<std::string>> Store::ResolveTargetLocked(
    Db* db, const std::string& sweep, const std::vector<std::string>& ids,
    bool exclusive_to_sweep) {
  std::vector<std::string> out;
  if (!sweep.empty() && !ids.empty()) {
    return absl::InvalidArgumentError("give a sweep or job ids, not both");
  }
  if (sweep.empty() && ids.empty()) {
    return absl::InvalidArgumentError(
        "give a sweep (id or name) or at least one job id");
  }
  if (!sweep.empty()) {
    ASSIGN_OR_RETURN(std::string sweep_id, ResolveSweepId(db, sweep));
    // Jobs shared with another sweep are left alone unless named explicitly.
    ASSIGN_OR_RETURN(
        Stmt s,
        db->Prepare(
            exclusive_to_sweep
                ? "SELECT sj.job_id FROM sweep_jobs sj JOIN jobs j ON j.id = "
                  "sj.job_id WHERE sj.sweep_id=?1 AND NOT EXISTS (SELECT 1 "
                  "FROM "
                  "sweep_jobs o WHERE o.job_id = sj.job_id AND o.sweep_id != "
                  "?1) "
                  "ORDER BY j.seq"
                : "SELECT sj.job_id FROM sweep_jobs sj JOIN jobs j ON j.id = "
                  "sj.job_id WHERE sj.sweep_id=?1 ORDER BY j.seq"));
    s.Bind(1, sweep_id);
    while (true) {
      ASSIGN_OR_RETURN(bool r, s.Step());
      if (!r) break;
      out.push_back(s.Text(0));
    }
    return out;
  }
  std::vector<std::string> missing;
  std::vector<std::pair<int64_t, std::string>> found;
  for (const auto& id : ids) {
    ASSIGN_OR_RETURN(Stmt s, db->Prepare("SELECT seq FROM jobs WHERE id=?1"));
    s.Bind(1, id);
    ASSIGN_OR_RETURN(bool r, s.Step());
    if (!r) {
      missing.push_back(id);
    } else {
      found.emplace_back(s.Int(0), id);
    }
  }
  if (!missing.empty()) {
    return absl::NotFoundError(
        absl::StrCat("unknown job id(s): ", absl::StrJoin(missing, ", ")));
  }
  std::sort(found.begin(), found.end());
  for (auto& f : found) out.push_back(f.second);
  return out;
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

absl::StatusOr<v1::ControlResponse> Store::Cancel(
    const v1::ControlRequest& request) {
  v1::ControlResponse out;
  RETURN_IF_ERROR(WithWriteTxn([&](Db* db) -> absl::Status {
    std::vector<std::string> ids(request.job_ids().begin(),
                                 request.job_ids().end());
    ASSIGN_OR_RETURN(auto targets,
                     ResolveTargetLocked(db, request.sweep(), ids, true));
    // Dependents first, so that they end CANCELLED rather than UPSTREAM_FAILED.
    std::reverse(targets.begin(), targets.end());
    const int64_t now = Now();
    const std::string reason = request.reason().empty()
                                   ? "cancelled by user"
                                   : "cancelled: " + request.reason();
    for (const auto& id : targets) {
      ASSIGN_OR_RETURN(
          Stmt q, db->Prepare("SELECT state, attempt FROM jobs WHERE id=?1"));
      q.Bind(1, id);
      ASSIGN_OR_RETURN(bool r, q.Step());
      if (!r) continue;
      const std::string state = q.Text(0);
      const int64_t attempt = q.Int(1);
      std::string next;
      if (state == "BLOCKED" || state == "QUEUED") {
        next = "CANCELLED";
      } else if (IsActive(state)) {
        if (request.mode() == v1::CANCEL_MODE_STOP) continue;
        if (request.mode() == v1::CANCEL_MODE_FORCE) {
          next = "CANCELLED";
          ASSIGN_OR_RETURN(
              Stmt a,
              db->Prepare("UPDATE attempts SET outcome='REVOKED', "
                          "ended_at_ms=?3, message=?4 WHERE job_id=?1 AND "
                          "attempt=?2 AND outcome='ATTEMPT_ACTIVE'"));
          RETURN_IF_ERROR(a.Bind(1, id)
                              .Bind(2, attempt)
                              .Bind(3, now)
                              .Bind(4, reason)
                              .Run());
        } else {
          if (state == "CANCELLING") continue;
          next = "CANCELLING";
        }
      } else {
        continue;  // terminal
      }
      ASSIGN_OR_RETURN(
          Stmt u,
          db->Prepare(
              "UPDATE jobs SET state=?2, message=?3, updated_at_ms=?4, "
              "finished_at_ms=CASE WHEN ?2='CANCELLED' THEN ?4 ELSE "
              "finished_at_ms "
              "END, lease_token=CASE WHEN ?2='CANCELLED' THEN NULL ELSE "
              "lease_token "
              "END WHERE id=?1"));
      RETURN_IF_ERROR(
          u.Bind(1, id).Bind(2, next).Bind(3, reason).Bind(4, now).Run());
      if (next == "CANCELLED")
        RETURN_IF_ERROR(PropagateFailureLocked(id, "was CANCELLED"));
      out.set_affected(out.affected() + 1);
      if (out.job_ids_size() < 1000) out.add_job_ids(id);
    }
    return absl::OkStatus();
  }));
  return out;
}

absl::StatusOr<v1::ControlResponse> Store::SetPaused(
    const v1::ControlRequest& request, bool paused) {
  v1::ControlResponse out;
  RETURN_IF_ERROR(WithWriteTxn([&](Db* db) -> absl::Status {
    std::vector<std::string> ids(request.job_ids().begin(),
                                 request.job_ids().end());
    // Pausing a sweep leaves shared jobs alone; resuming resumes all of its
    // jobs.
    ASSIGN_OR_RETURN(auto targets,
                     ResolveTargetLocked(db, request.sweep(), ids, paused));
    if (!request.sweep().empty()) {
      ASSIGN_OR_RETURN(std::string sweep_id,
                       ResolveSweepId(db, request.sweep()));
      ASSIGN_OR_RETURN(
          Stmt s,
          db->Prepare(
              "UPDATE sweeps SET paused=?2, updated_at_ms=?3 WHERE id=?1"));
      RETURN_IF_ERROR(
          s.Bind(1, sweep_id).Bind(2, paused ? 1 : 0).Bind(3, Now()).Run());
    }
    for (const auto& id : targets) {
      ASSIGN_OR_RETURN(
          Stmt u,
          db->Prepare("UPDATE jobs SET paused=?2, updated_at_ms=?3 WHERE id=?1 "
                      "AND paused != ?2 AND state NOT IN ('SUCCEEDED','FAILED',"
                      "'CANCELLED','UPSTREAM_FAILED')"));
      RETURN_IF_ERROR(
          u.Bind(1, id).Bind(2, paused ? 1 : 0).Bind(3, Now()).Run());
      if (db->Changes() > 0) {
        out.set_affected(out.affected() + 1);
        if (out.job_ids_size() < 1000) out.add_job_ids(id);
      }
    }
    return absl::OkStatus();
  }));
  if (!paused) Notify();
  return out;
}

absl::StatusOr<v1::ControlResponse> Store::Retry(
    const v1::RetryRequest& request) {
  v1::ControlResponse out;
  RETURN_IF_ERROR(WithWriteTxn([&](Db* db) -> absl::Status {
    std::vector<std::string> ids(request.job_ids().begin(),
                                 request.job_ids().end());
    ASSIGN_OR_RETURN(auto targets,
                     ResolveTargetLocked(db, request.sweep(), ids, false));
    const int64_t now = Now();
    // Targets are in creation (= topological) order, so dependencies are
    // re-evaluated before their dependents.
    for (const auto& id : targets) {
      ASSIGN_OR_RETURN(
          Stmt q, db->Prepare("SELECT state, attempt FROM jobs WHERE id=?1"));
      q.Bind(1, id);
      ASSIGN_OR_RETURN(bool r, q.Step());
      if (!r) continue;
      const std::string state = q.Text(0);
      const int64_t attempt = q.Int(1);
      const bool eligible = state == "FAILED" || state == "UPSTREAM_FAILED" ||
                            (!request.failed_only() && state == "CANCELLED");
      if (!eligible) continue;
      std::string next = "QUEUED";
      ASSIGN_OR_RETURN(
          Stmt d,
          db->Prepare("SELECT o.state FROM job_deps d JOIN jobs o ON o.id = "
                      "d.dep_id WHERE d.job_id=?1"));
      d.Bind(1, id);
      while (true) {
        ASSIGN_OR_RETURN(bool rr, d.Step());
        if (!rr) break;
        const std::string ds = d.Text(0);
        if (ds == "FAILED" || ds == "CANCELLED" || ds == "UPSTREAM_FAILED") {
          next = "";
          break;
        }
        if (ds != "SUCCEEDED") next = "BLOCKED";
      }
      if (next.empty())
        continue;  // a dependency stays failed: nothing to do yet
      ASSIGN_OR_RETURN(
          Stmt u,
          db->Prepare("UPDATE jobs SET state=?2, error_count=0, lost_count=0, "
                      "not_before_ms=0, message='retried', updated_at_ms=?3, "
                      "finished_at_ms=NULL, lease_token=NULL, worker_id=NULL, "
                      "resume_from_attempt=CASE WHEN ?4 THEN ?5 ELSE "
                      "resume_from_attempt END WHERE id=?1"));
      RETURN_IF_ERROR(u.Bind(1, id)
                          .Bind(2, next)
                          .Bind(3, now)
                          .Bind(4, request.from_scratch() ? 1 : 0)
                          .Bind(5, attempt + 1)
                          .Run());
      out.set_affected(out.affected() + 1);
      if (out.job_ids_size() < 1000) out.add_job_ids(id);
    }
    return absl::OkStatus();
  }));
  Notify();
  return out;
}

// ---------------------------------------------------------------- workers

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

absl::Status Store::TouchWorker(const v1::WorkerInfo& worker, bool draining) {
  if (worker.worker_id().empty()) {
    return absl::InvalidArgumentError("worker.worker_id is required");
  }
  json queues = json::array();
  for (const auto& q : worker.queues()) queues.push_back(q);
  json devices = json::array();
  for (const auto& d : worker.devices()) {
    devices.push_back({{"kind", d.kind()},
                       {"name", d.name()},
                       {"index", d.index()},
                       {"memory_bytes", d.memory_bytes()}});
  }
  const std::string queues_json = queues.dump();
  const std::string devices_json = devices.dump();
  return RunGrouped([&](Db* db) -> absl::Status {
    ASSIGN_OR_RETURN(
        Stmt s,
        db->Prepare(
            "INSERT INTO workers(id, hostname, queues, devices, memory_bytes, "
            "cpu_cores, "
            "version, draining, first_seen_ms, last_seen_ms) VALUES "
            "(?1,?2,?3,?4,?5,?6,?7,?8,?9,?9) ON CONFLICT(id) DO UPDATE SET "
            "hostname=excluded.hostname, queues=excluded.queues, "
            "devices=excluded.devices, "
            "memory_bytes=excluded.memory_bytes, cpu_cores=excluded.cpu_cores, "
            "version=excluded.version, draining=excluded.draining, "
            "last_seen_ms=excluded.last_seen_ms"));
    return s.Bind(1, worker.worker_id())
        .Bind(2, worker.hostname())
        .Bind(3, queues_json)
        .Bind(4, devices_json)
        .Bind(5, worker.memory_bytes())
        .Bind(6, worker.cpu_cores())
        .Bind(7, worker.version())
        .Bind(8, draining ? 1 : 0)
        .Bind(9, Now())
        .Run();
  });
}

absl::StatusOr<std::optional<v1::Assignment>> Store::Claim(
    const v1::WorkerInfo& worker) {
  int kind_mask = 0;
  for (int k : worker.kinds()) kind_mask |= 1 << k;
  if (kind_mask == 0) kind_mask = ~0;
  std::vector<std::string> queues(worker.queues().begin(),
                                  worker.queues().end());
  if (queues.empty()) {
    return absl::InvalidArgumentError(
        "worker.queues is empty: register at least one of gpu, cpu");
  }
  std::lock_guard<std::mutex> lock(mu_);
  for (const auto& queue : queues) {
    // Several tries: a claimed eval whose checkpoint is missing is failed and
    // the next job is taken.
    for (int tries = 0; tries < 8; ++tries) {
      std::optional<v1::Assignment> claimed;
      bool queue_empty = false;
      std::string failed_job, fail_message;
      RETURN_IF_ERROR(WithWriteTxnLocked([&](Db* db) -> absl::Status {
        const int64_t now = Now();
        const std::string token = NewToken();
        ASSIGN_OR_RETURN(
            Stmt s, db->Prepare("UPDATE jobs SET state='LEASED', "
                                "attempt=attempt+1, lease_token=?1, "
                                "lease_expires_at_ms=?2, worker_id=?3, "
                                "updated_at_ms=?4, progress_step=0, "
                                "progress_total=0, progress_phase='', "
                                "progress_message='', message='' "
                                "WHERE seq = (SELECT seq FROM jobs WHERE "
                                "state='QUEUED' AND paused=0 AND "
                                "queue=?5 AND not_before_ms <= ?4 AND ((?6 "
                                ">> (CASE kind WHEN 'collect' "
                                "THEN 1 WHEN 'train' THEN 2 ELSE 3 END)) & "
                                "1) = 1 ORDER BY priority DESC, "
                                "seq LIMIT 1) RETURNING id, attempt, kind, "
                                "payload, resume_from_attempt"));
        s.Bind(1, token)
            .Bind(2, now + config_.lease_ttl_ms)
            .Bind(3, worker.worker_id())
            .Bind(4, now)
            .Bind(5, queue)
            .Bind(6, static_cast<int64_t>(kind_mask));
        ASSIGN_OR_RETURN(bool row, s.Step());
        if (!row) {
          queue_empty = true;
          return absl::OkStatus();
        }
        v1::Assignment a;
        a.mutable_lease()->set_job_id(s.Text(0));
        a.mutable_lease()->set_attempt(static_cast<int32_t>(s.Int(1)));
        a.mutable_lease()->set_token(token);
        const std::string kind = s.Text(2);
        a.set_kind(ParseJobKind(kind));
        a.set_payload_json(s.Text(3));
        const int64_t resume_from = s.Int(4);
        a.set_heartbeat_interval_ms(config_.heartbeat_interval_ms);
        a.set_lease_ttl_ms(config_.lease_ttl_ms);
        a.set_queue(queue);
        RETURN_IF_ERROR(s.Run());  // finish the RETURNING statement
        s = Stmt();
        const std::string job_id = a.lease().job_id();
        if (kind == "train") {
          ASSIGN_OR_RETURN(
              Stmt in,
              db->Prepare(
                  "SELECT o.name, o.digest, o.size_bytes, d.dep_id "
                  "FROM job_deps d JOIN job_outputs o ON o.job_id = "
                  "d.dep_id WHERE d.job_id=?1 ORDER BY d.dep_id, o.name"));
          in.Bind(1, job_id);
          json payload = json::parse(a.payload_json(), nullptr, false);
          std::map<std::string, std::string> collect_to_task;
          if (payload.is_object() && payload["datasets"].is_array()) {
            for (const auto& d : payload["datasets"]) {
              collect_to_task[d.value("collect_job", "")] = d.value("task", "");
            }
          }
          while (true) {
            ASSIGN_OR_RETURN(bool r, in.Step());
            if (!r) break;
            auto* ref = a.add_inputs();
            const std::string task = collect_to_task[in.Text(3)];
            ref->set_name(in.Text(0) == "dataset" && !task.empty()
                              ? "dataset/" + task
                              : in.Text(0));
            ref->set_digest(in.Text(1));
            ref->set_size_bytes(in.Int(2));
          }
          ASSIGN_OR_RETURN(
              Stmt ck,
              db->Prepare("SELECT digest, size_bytes, step FROM checkpoints "
                          "WHERE job_id=?1 AND state='committed' AND "
                          "attempt >= ?2 ORDER BY step DESC LIMIT 1"));
          ck.Bind(1, job_id).Bind(2, resume_from);
          ASSIGN_OR_RETURN(bool has_ck, ck.Step());
          if (has_ck) {
            a.mutable_resume_checkpoint()->set_name("checkpoint");
            a.mutable_resume_checkpoint()->set_digest(ck.Text(0));
            a.mutable_resume_checkpoint()->set_size_bytes(ck.Int(1));
            a.set_resume_step(ck.Int(2));
            // The best so far (best checkpoints carry a score): a worker with
            // a fresh cache needs it to finish with the same best model.
            ASSIGN_OR_RETURN(
                Stmt bk,
                db->Prepare(
                    "SELECT digest, size_bytes, step FROM checkpoints "
                    "WHERE job_id=?1 AND state='committed' AND "
                    "attempt >= ?2 AND score IS NOT NULL AND step <= ?3 "
                    "ORDER BY step DESC LIMIT 1"));
            bk.Bind(1, job_id).Bind(2, resume_from).Bind(3, a.resume_step());
            ASSIGN_OR_RETURN(bool has_best, bk.Step());
            if (has_best) {
              a.mutable_resume_best_checkpoint()->set_name("best_checkpoint");
              a.mutable_resume_best_checkpoint()->set_digest(bk.Text(0));
              a.mutable_resume_best_checkpoint()->set_size_bytes(bk.Int(1));
              a.set_resume_best_step(bk.Int(2));
            }
          }
        } else if (kind == "eval") {
          json payload = json::parse(a.payload_json(), nullptr, false);
          const std::string train_job =
              payload.is_object() ? payload.value("train_job", "") : "";
          const bool best = !payload.is_object() ||
                            payload.value("checkpoint", "best") == "best";
          ASSIGN_OR_RETURN(
              Stmt ck,
              db->Prepare(
                  best ? "SELECT digest, size_bytes, step, id FROM checkpoints "
                         "WHERE job_id=?1 AND state='committed' ORDER BY score "
                         "IS NULL, score DESC, step DESC LIMIT 1"
                       : "SELECT digest, size_bytes, step, id FROM checkpoints "
                         "WHERE job_id=?1 AND state='committed' ORDER BY step "
                         "DESC LIMIT 1"));
          ck.Bind(1, train_job);
          ASSIGN_OR_RETURN(bool has_ck, ck.Step());
          if (has_ck) {
            auto* ref = a.add_inputs();
            ref->set_name("checkpoint");
            ref->set_digest(ck.Text(0));
            ref->set_size_bytes(ck.Int(1));
            a.set_resume_step(ck.Int(2));
          } else {
            ASSIGN_OR_RETURN(
                Stmt o,
                db->Prepare("SELECT digest, size_bytes FROM job_outputs WHERE "
                            "job_id=?1 AND name='checkpoint'"));
            o.Bind(1, train_job);
            ASSIGN_OR_RETURN(bool has_out, o.Step());
            if (has_out) {
              auto* ref = a.add_inputs();
              ref->set_name("checkpoint");
              ref->set_digest(o.Text(0));
              ref->set_size_bytes(o.Int(1));
            } else {
              fail_message =
                  absl::StrCat("train job ", train_job,
                               " has no committed checkpoint to evaluate");
            }
          }
        }
        json inputs = json::array();
        for (const auto& in : a.inputs()) inputs.push_back(in.digest());
        for (const auto* ref :
             {&a.resume_checkpoint(), &a.resume_best_checkpoint()}) {
          if (!ref->digest().empty()) inputs.push_back(ref->digest());
        }
        ASSIGN_OR_RETURN(
            Stmt at,
            db->Prepare("INSERT OR REPLACE INTO attempts(job_id, attempt, "
                        "worker_id, lease_token, outcome, started_at_ms, "
                        "inputs) VALUES (?1,?2,?3,?4,'ATTEMPT_ACTIVE',?5,?6)"));
        RETURN_IF_ERROR(at.Bind(1, job_id)
                            .Bind(2, a.lease().attempt())
                            .Bind(3, worker.worker_id())
                            .Bind(4, token)
                            .Bind(5, now)
                            .Bind(6, inputs.dump())
                            .Run());
        if (!fail_message.empty()) {
          ASSIGN_OR_RETURN(
              Stmt f, db->Prepare("UPDATE jobs SET state='FAILED', message=?2, "
                                  "lease_token=NULL, finished_at_ms=?3, "
                                  "updated_at_ms=?3 WHERE id=?1"));
          RETURN_IF_ERROR(
              f.Bind(1, job_id).Bind(2, fail_message).Bind(3, now).Run());
          ASSIGN_OR_RETURN(
              Stmt fa,
              db->Prepare("UPDATE attempts SET outcome='EXITED_ERROR', "
                          "ended_at_ms=?3, message=?4 WHERE job_id=?1 AND "
                          "attempt=?2"));
          RETURN_IF_ERROR(fa.Bind(1, job_id)
                              .Bind(2, a.lease().attempt())
                              .Bind(3, now)
                              .Bind(4, fail_message)
                              .Run());
          failed_job = job_id;
          return PropagateFailureLocked(job_id, "FAILED");
        }
        claimed = std::move(a);
        return absl::OkStatus();
      }));
      if (claimed) return claimed;
      if (queue_empty) break;  // nothing (more) in this queue
      MT_LOG(WARNING) << "job " << failed_job
                      << " failed at claim: " << fail_message;
    }
  }
  return std::optional<v1::Assignment>();
}

absl::Status Store::CheckLeaseLocked(const v1::Lease& lease,
                                     std::string* state_out) {
  if (lease.job_id().empty())
    return absl::InvalidArgumentError("lease.job_id is required");
  ASSIGN_OR_RETURN(
      Stmt s,
      writer_->Prepare("SELECT state, attempt, COALESCE(lease_token,'') "
                       "FROM jobs WHERE id=?1"));
  s.Bind(1, lease.job_id());
  ASSIGN_OR_RETURN(bool row, s.Step());
  if (!row)
    return absl::NotFoundError(absl::StrCat("no job '", lease.job_id(), "'"));
  const std::string state = s.Text(0);
  const int64_t attempt = s.Int(1);
  const std::string token = s.Text(2);
  if (state_out) *state_out = state;
  if (attempt != lease.attempt() || token != lease.token() ||
      !IsActive(state)) {
    return absl::FailedPreconditionError(absl::StrCat(
        "stale lease: job ", lease.job_id(), " attempt ", lease.attempt(),
        " is no longer yours (the job is now ", state, " at attempt ", attempt,
        "); stop working on it and do not retry this call"));
  }
  return absl::OkStatus();
}

absl::StatusOr<v1::JobState> Store::Heartbeat(const v1::Lease& lease,
                                              const v1::JobProgress& progress) {
  v1::JobState state = v1::JOB_STATE_UNSPECIFIED;
  // One conditional UPDATE ... RETURNING (writes nothing unless the lease is
  // the job's current one), group-committed with concurrent heartbeats.
  RETURN_IF_ERROR(RunGrouped([&](Db* db) -> absl::Status {
    const int64_t now = Now();
    ASSIGN_OR_RETURN(
        Stmt s,
        db->Prepare(
            "UPDATE jobs SET state=CASE WHEN state='LEASED' THEN 'RUNNING' "
            "ELSE state END, "
            "started_at_ms=COALESCE(started_at_ms, ?4), "
            "lease_expires_at_ms=?5, "
            "progress_step=?6, progress_total=?7, progress_phase=?8, "
            "progress_message=?9, "
            "updated_at_ms=?4 WHERE id=?1 AND attempt=?2 AND lease_token=?3 "
            "AND state IN "
            "('LEASED','RUNNING','CANCELLING') RETURNING state"));
    s.Bind(1, lease.job_id())
        .Bind(2, lease.attempt())
        .Bind(3, lease.token())
        .Bind(4, now)
        .Bind(5, now + config_.lease_ttl_ms)
        .Bind(6, progress.step())
        .Bind(7, progress.total_steps())
        .Bind(8, progress.phase())
        .Bind(9, progress.message());
    ASSIGN_OR_RETURN(bool row, s.Step());
    if (row) {
      state = ParseJobState(s.Text(0));
      return s.Run();
    }
    s = Stmt();
    RETURN_IF_ERROR(CheckLeaseLocked(lease, nullptr));
    return absl::InternalError(
        "heartbeat matched no row although the lease is valid");
  }));
  return state;
}

absl::StatusOr<int> Store::ReportMetrics(
    const v1::ReportMetricsRequest& request) {
  if (request.metrics_size() > 10000) {
    return absl::InvalidArgumentError(
        absl::StrCat("ReportMetrics carries ", request.metrics_size(),
                     " points; send at most 10000 per call"));
  }
  RETURN_IF_ERROR(WithWriteTxn([&](Db* db) -> absl::Status {
    RETURN_IF_ERROR(CheckLeaseLocked(request.lease(), nullptr));
    const int64_t now = Now();
    for (const auto& m : request.metrics()) {
      if (m.key().empty())
        return absl::InvalidArgumentError("metric key is empty");
      if (!std::isfinite(m.value())) continue;  // NaN/inf are not stored
      ASSIGN_OR_RETURN(
          Stmt s,
          db->Prepare("INSERT OR REPLACE INTO metrics(job_id, key, step, "
                      "attempt, value, time_ms) VALUES (?1,?2,?3,?4,?5,?6)"));
      RETURN_IF_ERROR(s.Bind(1, request.lease().job_id())
                          .Bind(2, m.key())
                          .Bind(3, m.step())
                          .Bind(4, request.lease().attempt())
                          .Bind(5, m.value())
                          .Bind(6, m.time_ms() > 0 ? m.time_ms() : now)
                          .Run());
    }
    return absl::OkStatus();
  }));
  return request.metrics_size();
}

absl::StatusOr<int> Store::AppendLogs(const v1::AppendLogsRequest& request) {
  if (request.lines_size() > 10000) {
    return absl::InvalidArgumentError(
        "AppendLogs: at most 10000 lines per call");
  }
  RETURN_IF_ERROR(WithWriteTxn([&](Db* db) -> absl::Status {
    RETURN_IF_ERROR(CheckLeaseLocked(request.lease(), nullptr));
    const int64_t now = Now();
    for (const auto& line : request.lines()) {
      ASSIGN_OR_RETURN(
          Stmt s,
          db->Prepare("INSERT INTO job_logs(job_id, attempt, time_ms, line) "
                      "VALUES (?1,?2,?3,?4)"));
      RETURN_IF_ERROR(s.Bind(1, request.lease().job_id())
                          .Bind(2, request.lease().attempt())
                          .Bind(3, now)
                          .Bind(4, line)
                          .Run());
    }
    return absl::OkStatus();
  }));
  return request.lines_size();
}

absl::StatusOr<v1::CommitCheckpointResponse> Store::CommitCheckpoint(
    const v1::CommitCheckpointRequest& request) {
  v1::CommitCheckpointResponse out;
  RETURN_IF_ERROR(WithWriteTxn([&](Db* db) -> absl::Status {
    RETURN_IF_ERROR(CheckLeaseLocked(request.lease(), nullptr));
    const std::string& digest = request.artifact().digest();
    ASSIGN_OR_RETURN(
        Stmt a,
        db->Prepare("SELECT size_bytes FROM artifacts WHERE digest=?1 AND "
                    "state='live'"));
    a.Bind(1, digest);
    ASSIGN_OR_RETURN(bool has, a.Step());
    if (!has) {
      return absl::FailedPreconditionError(
          absl::StrCat("checkpoint artifact ", digest,
                       " is not uploaded; upload it (ArtifactService.Upload) "
                       "before CommitCheckpoint"));
    }
    const int64_t size = a.Int(0);
    a = Stmt();
    json metrics = json::object();
    if (!request.metrics_json().empty()) {
      metrics = json::parse(request.metrics_json(), nullptr, false);
      if (metrics.is_discarded() || !metrics.is_object()) {
        return absl::InvalidArgumentError("metrics_json must be a JSON object");
      }
    }
    const std::string id =
        absl::StrCat("ckpt-", request.lease().job_id(), "-", request.step());
    ASSIGN_OR_RETURN(
        Stmt s,
        db->Prepare("INSERT OR REPLACE INTO checkpoints(id, job_id, attempt, "
                    "step, digest, size_bytes, metrics, score, state, "
                    "created_at_ms) VALUES (?1,?2,?3,?4,?5,?6,?7,?8,"
                    "'committed',?9)"));
    s.Bind(1, id)
        .Bind(2, request.lease().job_id())
        .Bind(3, request.lease().attempt())
        .Bind(4, request.step())
        .Bind(5, digest)
        .Bind(6, size)
        .Bind(7, metrics.dump());
    if (request.has_score()) {
      s.Bind(8, request.score());
    } else {
      s.BindNull(8);
    }
    RETURN_IF_ERROR(s.Bind(9, Now()).Run());
    out.set_checkpoint_id(id);
    if (request.has_score()) {
      ASSIGN_OR_RETURN(
          Stmt b,
          db->Prepare("SELECT id FROM checkpoints WHERE job_id=?1 AND "
                      "state='committed' ORDER BY score IS NULL, score DESC, "
                      "step DESC LIMIT 1"));
      b.Bind(1, request.lease().job_id());
      ASSIGN_OR_RETURN(bool r, b.Step());
      out.set_is_best(r && b.Text(0) == id);
    }
    return absl::OkStatus();
  }));
  return out;
}

absl::Status Store::RequeueOrFailLocked(const std::string& job_id,
                                        const std::string& outcome,
                                        bool count_error, bool count_lost,
                                        bool non_retryable,
                                        const std::string& message) {
  Db* db = writer_.get();
  ASSIGN_OR_RETURN(
      Stmt q,
      db->Prepare("SELECT state, error_count, lost_count, max_error_retries, "
                  "max_lost_retries, attempt FROM jobs WHERE id=?1"));
  q.Bind(1, job_id);
  ASSIGN_OR_RETURN(bool row, q.Step());
  if (!row) return absl::NotFoundError(job_id);
  const std::string state = q.Text(0);
  int errors = static_cast<int>(q.Int(1)) + (count_error ? 1 : 0);
  int lost = static_cast<int>(q.Int(2)) + (count_lost ? 1 : 0);
  const int max_errors = static_cast<int>(q.Int(3));
  const int max_lost = static_cast<int>(q.Int(4));
  const int64_t attempt = q.Int(5);
  q = Stmt();
  const int64_t now = Now();
  ASSIGN_OR_RETURN(
      Stmt a, db->Prepare("UPDATE attempts SET outcome=?3, ended_at_ms=?4, "
                          "message=?5 WHERE job_id=?1 AND attempt=?2"));
  RETURN_IF_ERROR(a.Bind(1, job_id)
                      .Bind(2, attempt)
                      .Bind(3, outcome)
                      .Bind(4, now)
                      .Bind(5, message)
                      .Run());
  std::string next;
  std::string msg = message;
  int64_t not_before = now;
  if (state == "CANCELLING") {
    next = "CANCELLED";
    msg = "cancelled (" + message + ")";
  } else if (non_retryable) {
    next = "FAILED";
  } else if (count_error && errors > max_errors) {
    next = "FAILED";
    msg =
        absl::StrCat("failed ", errors, " time(s), error budget (", max_errors,
                     " retries) exhausted; last error: ", message);
  } else if (count_lost && lost > max_lost) {
    next = "FAILED";
    msg = absl::StrCat(
        "lost ", lost,
        " time(s) (no heartbeat within the lease TTL), LOST budget (", max_lost,
        " retries) exhausted");
  } else {
    next = "QUEUED";
    if (count_error) not_before = now + Backoff(errors);
    if (count_lost) not_before = now + Backoff(lost);
  }
  ASSIGN_OR_RETURN(
      Stmt u,
      db->Prepare(
          "UPDATE jobs SET state=?2, error_count=?3, lost_count=?4, "
          "preempt_count=preempt_count + ?5, not_before_ms=?6, message=?7, "
          "lease_token=NULL, lease_expires_at_ms=NULL, updated_at_ms=?8, "
          "finished_at_ms=CASE WHEN ?2 IN ('FAILED','CANCELLED') THEN ?8 ELSE "
          "NULL END WHERE id=?1"));
  RETURN_IF_ERROR(u.Bind(1, job_id)
                      .Bind(2, next)
                      .Bind(3, errors)
                      .Bind(4, lost)
                      .Bind(5, outcome == "PREEMPTED" ? 1 : 0)
                      .Bind(6, not_before)
                      .Bind(7, msg)
                      .Bind(8, now)
                      .Run());
  if (next == "FAILED" || next == "CANCELLED") {
    RETURN_IF_ERROR(PropagateFailureLocked(job_id, "is " + next));
  }
  return absl::OkStatus();
}

absl::StatusOr<v1::ReportResultResponse> Store::ReportResult(
    const v1::ReportResultRequest& request) {
  const v1::Lease& lease = request.lease();
  v1::ReportResultResponse out;
  bool replayed = false;
  RETURN_IF_ERROR(WithWriteTxn([&](Db* db) -> absl::Status {
    const int64_t now = Now();
    std::string expected_outcome;
    switch (request.outcome()) {
      case v1::ReportResultRequest::SUCCEEDED:
        expected_outcome = "EXITED_OK";
        break;
      case v1::ReportResultRequest::FAILED:
        expected_outcome = "EXITED_ERROR";
        break;
      case v1::ReportResultRequest::PREEMPTED:
        expected_outcome = "PREEMPTED";
        break;
      case v1::ReportResultRequest::CANCELLED:
        expected_outcome = "CANCELLED_ACK";
        break;
      default:
        return absl::InvalidArgumentError("ReportResult.outcome is required");
    }
    // Idempotent replay: the same attempt already ended with this outcome.
    {
      ASSIGN_OR_RETURN(
          Stmt a, db->Prepare("SELECT outcome, lease_token FROM attempts WHERE "
                              "job_id=?1 AND attempt=?2"));
      a.Bind(1, lease.job_id()).Bind(2, lease.attempt());
      ASSIGN_OR_RETURN(bool row, a.Step());
      if (row && a.Text(1) == lease.token() && a.Text(0) == expected_outcome) {
        a = Stmt();
        ASSIGN_OR_RETURN(Stmt j,
                         db->Prepare("SELECT state FROM jobs WHERE id=?1"));
        j.Bind(1, lease.job_id());
        ASSIGN_OR_RETURN(bool jr, j.Step());
        out.set_duplicate(true);
        out.set_state(jr ? ParseJobState(j.Text(0))
                         : v1::JOB_STATE_UNSPECIFIED);
        replayed = true;
        return absl::OkStatus();
      }
    }
    std::string state;
    RETURN_IF_ERROR(CheckLeaseLocked(lease, &state));
    const std::string& job_id = lease.job_id();
    if (request.outcome() == v1::ReportResultRequest::SUCCEEDED) {
      for (const auto& o : request.outputs()) {
        ASSIGN_OR_RETURN(
            Stmt a,
            db->Prepare("SELECT size_bytes FROM artifacts WHERE digest=?1 AND "
                        "state='live'"));
        a.Bind(1, o.digest());
        ASSIGN_OR_RETURN(bool has, a.Step());
        if (!has) {
          return absl::FailedPreconditionError(
              absl::StrCat("output '", o.name(), "' (", o.digest(),
                           ") is not uploaded; upload it first"));
        }
        const int64_t size = a.Int(0);
        a = Stmt();
        ASSIGN_OR_RETURN(
            Stmt ins,
            db->Prepare("INSERT OR REPLACE INTO job_outputs(job_id, name, "
                        "digest, size_bytes) VALUES (?1,?2,?3,?4)"));
        RETURN_IF_ERROR(ins.Bind(1, job_id)
                            .Bind(2, o.name())
                            .Bind(3, o.digest())
                            .Bind(4, size)
                            .Run());
      }
      if (lease.job_id().rfind("c-", 0) == 0) {
        bool has_dataset = false;
        for (const auto& o : request.outputs())
          has_dataset |= o.name() == "dataset";
        if (!has_dataset) {
          return absl::InvalidArgumentError(
              absl::StrCat("collect job ", lease.job_id(),
                           " reported SUCCEEDED without its output {name: "
                           "\"dataset\", digest}; upload the "
                           "dataset and list it in outputs"));
        }
      }
      for (const auto& r : request.results()) {
        if (r.task().empty() || r.metric().empty()) {
          return absl::InvalidArgumentError(
              "every result needs task and metric");
        }
        if (!std::isfinite(r.value())) {
          return absl::InvalidArgumentError(absl::StrCat(
              "result ", r.task(), "/", r.metric(), " is not finite"));
        }
        ASSIGN_OR_RETURN(
            Stmt ins,
            db->Prepare("INSERT OR REPLACE INTO results(job_id, task, split, "
                        "metric, value, episodes, attempt) VALUES "
                        "(?1,?2,?3,?4,?5,?6,?7)"));
        RETURN_IF_ERROR(ins.Bind(1, job_id)
                            .Bind(2, r.task())
                            .Bind(3, r.split())
                            .Bind(4, r.metric())
                            .Bind(5, r.value())
                            .Bind(6, r.episodes())
                            .Bind(7, lease.attempt())
                            .Run());
      }
      ASSIGN_OR_RETURN(
          Stmt a,
          db->Prepare(
              "UPDATE attempts SET outcome='EXITED_OK', ended_at_ms=?3, "
              "exit_code=?4, message=?5, provenance=?6 WHERE job_id=?1 "
              "AND attempt=?2"));
      RETURN_IF_ERROR(a.Bind(1, job_id)
                          .Bind(2, lease.attempt())
                          .Bind(3, now)
                          .Bind(4, request.exit_code())
                          .Bind(5, request.message())
                          .Bind(6, JsonOr(request.provenance_json(), "{}"))
                          .Run());
      ASSIGN_OR_RETURN(
          Stmt u,
          db->Prepare("UPDATE jobs SET state='SUCCEEDED', lease_token=NULL, "
                      "lease_expires_at_ms=NULL, message=?2, summary=?3, "
                      "finished_at_ms=?4, updated_at_ms=?4 WHERE id=?1"));
      RETURN_IF_ERROR(u.Bind(1, job_id)
                          .Bind(2, request.message())
                          .Bind(3, JsonOr(request.summary_json(), "{}"))
                          .Bind(4, now)
                          .Run());
      RETURN_IF_ERROR(UnblockDependentsLocked(job_id));
    } else if (request.outcome() == v1::ReportResultRequest::FAILED) {
      std::string msg = request.message().empty() ? "worker reported an error"
                                                  : request.message();
      if (request.exit_code() != 0)
        msg += absl::StrCat(" (exit code ", request.exit_code(), ")");
      RETURN_IF_ERROR(RequeueOrFailLocked(job_id, "EXITED_ERROR", true, false,
                                          !request.retryable(), msg));
    } else if (request.outcome() == v1::ReportResultRequest::PREEMPTED) {
      RETURN_IF_ERROR(RequeueOrFailLocked(job_id, "PREEMPTED", false, false,
                                          false,
                                          "preempted: " + request.message()));
    } else {
      ASSIGN_OR_RETURN(
          Stmt a, db->Prepare("UPDATE attempts SET outcome='CANCELLED_ACK', "
                              "ended_at_ms=?3, message=?4 WHERE job_id=?1 AND "
                              "attempt=?2"));
      RETURN_IF_ERROR(a.Bind(1, job_id)
                          .Bind(2, lease.attempt())
                          .Bind(3, now)
                          .Bind(4, request.message())
                          .Run());
      ASSIGN_OR_RETURN(
          Stmt u,
          db->Prepare("UPDATE jobs SET state='CANCELLED', lease_token=NULL, "
                      "lease_expires_at_ms=NULL, finished_at_ms=?2, "
                      "updated_at_ms=?2, message=CASE WHEN state='CANCELLING' "
                      "THEN message ELSE 'cancelled by the worker' END WHERE "
                      "id=?1"));
      RETURN_IF_ERROR(u.Bind(1, job_id).Bind(2, now).Run());
      RETURN_IF_ERROR(PropagateFailureLocked(job_id, "was CANCELLED"));
    }
    ASSIGN_OR_RETURN(Stmt j, db->Prepare("SELECT state FROM jobs WHERE id=?1"));
    j.Bind(1, job_id);
    ASSIGN_OR_RETURN(bool jr, j.Step());
    out.set_state(jr ? ParseJobState(j.Text(0)) : v1::JOB_STATE_UNSPECIFIED);
    return absl::OkStatus();
  }));
  if (!replayed) Notify();
  return out;
}

absl::StatusOr<std::vector<std::string>> Store::LoseLeases(
    const std::string& select_ids, const std::function<void(Stmt&)>& bind,
    const std::string& message) {
  std::vector<std::string> ids;
  RETURN_IF_ERROR(WithWriteTxn([&](Db* db) -> absl::Status {
    {
      ASSIGN_OR_RETURN(Stmt s, db->Prepare(select_ids));
      bind(s);
      while (true) {
        ASSIGN_OR_RETURN(bool r, s.Step());
        if (!r) break;
        ids.push_back(s.Text(0));
      }
    }
    for (const auto& id : ids) {
      RETURN_IF_ERROR(
          RequeueOrFailLocked(id, "LOST", false, true, false, message));
    }
    return absl::OkStatus();
  }));
  if (!ids.empty()) Notify();
  return ids;
}

absl::StatusOr<int> Store::ReleaseWorkerLeases(const std::string& worker_id,
                                               const std::string& message) {
  ASSIGN_OR_RETURN(std::vector<std::string> released,
                   LoseLeases(
                       "SELECT id FROM jobs WHERE worker_id=?1 AND state IN "
                       "('LEASED','RUNNING','CANCELLING')",
                       [&](Stmt& s) { s.Bind(1, worker_id); }, message));
  for (const auto& id : released)
    MT_LOG(WARNING) << "job " << id << ": " << message;
  return static_cast<int>(released.size());
}

absl::StatusOr<int> Store::ReapExpired() {
  const int64_t now = Now();
  ASSIGN_OR_RETURN(std::vector<std::string> expired,
                   LoseLeases(
                       "SELECT id FROM jobs WHERE state IN ('LEASED','RUNNING',"
                       "'CANCELLING') AND lease_expires_at_ms < ?1",
                       [&](Stmt& s) { s.Bind(1, now); },
                       "lease expired: no heartbeat within the lease TTL"));
  for (const auto& id : expired) {
    MT_LOG(WARNING) << "lease of job " << id
                    << " expired (worker silent); attempt marked LOST";
  }
  return static_cast<int>(expired.size());
}

// ---------------------------------------------------------------- artifacts

absl::Status Store::RecordArtifact(const std::string& digest, int64_t size,
                                   const std::string& kind,
                                   const std::string& producer_job) {
  std::lock_guard<std::mutex> lock(mu_);
  ASSIGN_OR_RETURN(
      Stmt s, writer_->Prepare(
                  "INSERT INTO artifacts(digest, size_bytes, kind, state, "
                  "producer_job, created_at_ms) VALUES (?1,?2,?3,'live',?4,?5) "
                  "ON CONFLICT(digest) DO UPDATE SET state='live'"));
  s.Bind(1, digest).Bind(2, size).Bind(3, kind.empty() ? "other" : kind);
  if (producer_job.empty()) {
    s.BindNull(4);
  } else {
    s.Bind(4, producer_job);
  }
  return s.Bind(5, Now()).Run();
}

namespace {
// Artifacts still needed: live checkpoints, outputs of jobs, inputs of active
// attempts.
constexpr const char* kReferencedSql =
    "EXISTS (SELECT 1 FROM checkpoints c WHERE c.digest = a.digest AND c.state "
    "= 'committed') OR "
    "EXISTS (SELECT 1 FROM job_outputs o WHERE o.digest = a.digest) OR "
    "EXISTS (SELECT 1 FROM attempts t, json_each(t.inputs) i WHERE t.outcome = "
    "'ATTEMPT_ACTIVE' "
    "AND i.value = a.digest)";
}  // namespace

absl::StatusOr<v1::StatArtifactResponse> Store::StatArtifact(
    const std::string& digest) {
  ReadConn db = Reader();
  ASSIGN_OR_RETURN(Stmt s, db->Prepare(absl::StrCat(
                               "SELECT a.size_bytes, a.kind, a.created_at_ms, ",
                               kReferencedSql,
                               " FROM artifacts a WHERE a.digest=?1 AND "
                               "a.state='live'")));
  s.Bind(1, digest);
  ASSIGN_OR_RETURN(bool r, s.Step());
  v1::StatArtifactResponse out;
  if (!r) return out;
  out.set_exists(true);
  out.set_size_bytes(s.Int(0));
  out.set_kind(s.Text(1));
  out.set_created_at_ms(s.Int(2));
  out.set_pinned(s.Int(3) != 0);
  return out;
}

absl::StatusOr<std::vector<std::string>> Store::MarkGarbage(int64_t min_age_ms,
                                                            int* checkpoints,
                                                            bool dry_run) {
  std::vector<std::string> out;
  // A dry run computes the same answer and rolls back.
  RETURN_IF_ERROR(WithWriteTxn(
      [&](Db* db) -> absl::Status {
        // Retention: keep the best (by score) and the latest committed
        // checkpoint of every train job, and every checkpoint an active attempt
        // reads.
        ASSIGN_OR_RETURN(
            Stmt r, db->Prepare("UPDATE checkpoints SET state='deleting' WHERE "
                                "state='committed' AND id NOT IN "
                                "(SELECT (SELECT c2.id FROM checkpoints c2 "
                                "WHERE c2.job_id = j.job_id AND "
                                "c2.state='committed' ORDER BY c2.score IS "
                                "NULL, c2.score DESC, c2.step DESC "
                                "LIMIT 1) FROM (SELECT DISTINCT job_id FROM "
                                "checkpoints) j UNION SELECT (SELECT "
                                "c3.id FROM checkpoints c3 WHERE c3.job_id = "
                                "j.job_id AND c3.state='committed' "
                                "ORDER BY c3.step DESC LIMIT 1) FROM (SELECT "
                                "DISTINCT job_id FROM checkpoints) "
                                "j) AND digest NOT IN (SELECT i.value FROM "
                                "attempts t, json_each(t.inputs) i "
                                "WHERE t.outcome='ATTEMPT_ACTIVE')"));
        RETURN_IF_ERROR(r.Run());
        if (checkpoints) *checkpoints = static_cast<int>(db->Changes());
        r = Stmt();
        ASSIGN_OR_RETURN(
            Stmt d,
            db->Prepare("DELETE FROM checkpoints WHERE state='deleting'"));
        RETURN_IF_ERROR(d.Run());
        d = Stmt();
        ASSIGN_OR_RETURN(Stmt m,
                         db->Prepare(absl::StrCat(
                             "UPDATE artifacts SET state='deleting' WHERE "
                             "state='live' AND created_at_ms < ?1 AND "
                             "digest IN (SELECT a.digest FROM artifacts a "
                             "WHERE NOT (",
                             kReferencedSql, "))")));
        RETURN_IF_ERROR(m.Bind(1, Now() - min_age_ms).Run());
        m = Stmt();
        ASSIGN_OR_RETURN(
            Stmt s,
            db->Prepare("SELECT digest FROM artifacts WHERE state='deleting'"));
        while (true) {
          ASSIGN_OR_RETURN(bool row, s.Step());
          if (!row) break;
          out.push_back(s.Text(0));
        }
        return absl::OkStatus();
      },
      /*commit=*/!dry_run));
  return out;
}

absl::Status Store::ForgetArtifact(const std::string& digest) {
  std::lock_guard<std::mutex> lock(mu_);
  ASSIGN_OR_RETURN(Stmt s,
                   writer_->Prepare("DELETE FROM artifacts WHERE digest=?1 AND "
                                    "state='deleting'"));
  return s.Bind(1, digest).Run();
}

absl::StatusOr<v1::ListCheckpointsResponse> Store::ListCheckpoints(
    const std::string& job_id) {
  ReadConn db = Reader();
  v1::ListCheckpointsResponse out;
  std::string best, latest;
  {
    ASSIGN_OR_RETURN(
        Stmt b,
        db->Prepare("SELECT id FROM checkpoints WHERE job_id=?1 AND "
                    "state='committed' AND score IS NOT NULL ORDER BY score "
                    "DESC, step DESC LIMIT 1"));
    b.Bind(1, job_id);
    ASSIGN_OR_RETURN(bool r, b.Step());
    if (r) best = b.Text(0);
  }
  ASSIGN_OR_RETURN(
      Stmt s,
      db->Prepare("SELECT id, attempt, step, digest, size_bytes, metrics, "
                  "score, state, created_at_ms FROM checkpoints WHERE "
                  "job_id=?1 ORDER BY step"));
  s.Bind(1, job_id);
  while (true) {
    ASSIGN_OR_RETURN(bool r, s.Step());
    if (!r) break;
    auto* c = out.add_checkpoints();
    c->set_id(s.Text(0));
    c->set_job_id(job_id);
    c->set_attempt(static_cast<int32_t>(s.Int(1)));
    c->set_step(s.Int(2));
    c->mutable_artifact()->set_name("checkpoint");
    c->mutable_artifact()->set_digest(s.Text(3));
    c->mutable_artifact()->set_size_bytes(s.Int(4));
    c->set_metrics_json(s.Text(5));
    c->set_has_score(!s.IsNull(6));
    c->set_score(s.Double(6));
    c->set_state(s.Text(7));
    c->set_created_at_ms(s.Int(8));
    c->set_is_best(c->id() == best);
    if (c->state() == "committed") latest = c->id();
  }
  for (auto& c : *out.mutable_checkpoints()) c.set_is_latest(c.id() == latest);
  return out;
}

// ---------------------------------------------------------------- queries

absl::StatusOr<v1::QueryResultsResponse> Store::QueryResults(
    const v1::QueryResultsRequest& request) {
  ReadConn db = Reader();
  std::string sweep_id;
  std::vector<std::string> group_by(request.group_by().begin(),
                                    request.group_by().end());
  if (!request.sweep().empty()) {
    ASSIGN_OR_RETURN(sweep_id, ResolveSweepId(db.get(), request.sweep()));
    if (group_by.empty() && !request.raw()) {
      ASSIGN_OR_RETURN(Stmt s,
                       db->Prepare("SELECT axes FROM sweeps WHERE id=?1"));
      s.Bind(1, sweep_id);
      ASSIGN_OR_RETURN(bool r, s.Step());
      json axes = r ? json::parse(s.Text(0), nullptr, false) : json();
      if (axes.is_array()) {
        for (const auto& a : axes) {
          if (a != "seed") group_by.push_back(a.get<std::string>());
        }
      }
    }
  }
  // Axis filters, parsed once.
  std::vector<std::pair<std::string, json>> wheres;
  for (const auto& w : request.where()) {
    json v = json::parse(w.second, nullptr, false);
    if (v.is_discarded()) {
      return absl::InvalidArgumentError(
          absl::StrCat("where['", w.first, "'] = '", w.second,
                       "' is not a JSON value (quote strings)"));
    }
    wheres.emplace_back(w.first, v);
  }
  // Per-run values: one row per (eval job, metric[, task]), averaged over
  // tasks unless by_task. Aggregation over runs happens below, parsing each
  // job's axes once.
  const bool by_task = request.by_task() || request.raw();
  std::string where = " WHERE 1=1";
  if (!sweep_id.empty()) {
    where +=
        " AND r.job_id IN (SELECT job_id FROM sweep_jobs WHERE sweep_id=?1)";
  }
  if (!request.metric().empty()) where += " AND r.metric = ?2";
  if (!request.split().empty()) where += " AND r.split = ?3";
  // The env filter needs the payload; skip parsing it otherwise.
  const char* env_col =
      request.env().empty() ? "''" : "json_extract(j.payload, '$.env')";
  // Averaged over tasks: from the per-run summary (run_values: sum and count
  // per job, metric and split), a few rows per run instead of one per task.
  std::string sql =
      by_task
          ? absl::StrCat(
                "SELECT a.job_id, a.metric, a.task, a.split, a.v, j.axes, ",
                env_col,
                " FROM (SELECT r.job_id AS job_id, r.metric AS metric, r.task "
                "AS task, r.split AS split, AVG(r.value) AS v FROM results r",
                where,
                " GROUP BY r.job_id, r.metric, r.task) a JOIN jobs j ON j.id "
                "= a.job_id ORDER BY a.job_id")
          : absl::StrCat(
                "SELECT a.job_id, a.metric, '', '', a.v, j.axes, ", env_col,
                " FROM (SELECT r.job_id AS job_id, r.metric AS metric, "
                "SUM(r.total) / SUM(r.n) AS v FROM run_values r",
                where,
                " GROUP BY r.job_id, r.metric) a JOIN jobs j ON j.id = "
                "a.job_id ORDER BY a.job_id");
  ASSIGN_OR_RETURN(Stmt s, db->Prepare(sql));
  if (!sweep_id.empty()) s.Bind(1, sweep_id);
  if (!request.metric().empty()) s.Bind(2, request.metric());
  if (!request.split().empty()) s.Bind(3, request.split());

  struct Acc {
    std::vector<std::string> keys;
    std::string metric, task, split;
    int64_t n = 0;
    double mean = 0, m2 = 0, min = 0, max = 0;
  };
  std::map<std::string, Acc> groups;
  v1::QueryResultsResponse out;
  for (const auto& g : group_by) out.add_group_by(g);
  const int limit = request.limit() <= 0 ? 10000 : request.limit();
  std::string last_job;
  bool job_ok = false;
  json axes;
  std::vector<std::string> key_values;
  // Raw rows: the job's axes as (name, JSON text), dumped once per job.
  std::vector<std::pair<std::string, std::string>> axes_text;
  // Raw rows also say where they come from: the sweep (the requested one,
  // else the first by name that holds the job), the train job and the
  // checkpoint the eval's successful attempt read.
  static constexpr const char* kContextSql =
      "SELECT COALESCE((SELECT name FROM sweeps WHERE id=?2), (SELECT "
      "MIN(s.name) FROM sweep_jobs sj JOIN sweeps s ON s.id = sj.sweep_id "
      "WHERE sj.job_id=?1), ''), "
      "COALESCE(json_extract(j.payload, '$.train_job'), ''), "
      "COALESCE((SELECT c.id FROM attempts a, json_each(a.inputs) d "
      "JOIN checkpoints c ON c.digest = d.value AND c.job_id = "
      "json_extract(j.payload, '$.train_job') WHERE a.job_id = j.id AND "
      "a.outcome = 'EXITED_OK' ORDER BY a.attempt DESC LIMIT 1), ''), "
      "COALESCE((SELECT a.provenance FROM attempts a WHERE a.job_id = j.id "
      "AND a.outcome = 'EXITED_OK' ORDER BY a.attempt DESC LIMIT 1), '{}') "
      "FROM jobs j WHERE j.id=?1";
  int64_t scanned = 0;
  while (true) {
    ASSIGN_OR_RETURN(bool r, s.Step());
    if (!r) break;
    const std::string job = s.Text(0);
    if (job != last_job) {
      last_job = job;
      axes = json::parse(s.Text(5), nullptr, false);
      if (!axes.is_object()) axes = json::object();
      job_ok = request.env().empty() || s.Text(6) == request.env();
      for (const auto& w : wheres) {
        auto it = axes.find(w.first);
        if (it == axes.end() || !(*it == w.second)) {
          job_ok = false;
          break;
        }
      }
      axes_text.clear();
      if (request.raw()) {
        for (auto it = axes.begin(); it != axes.end(); ++it)
          axes_text.emplace_back(it.key(), it.value().dump());
        ASSIGN_OR_RETURN(Stmt context, db->Prepare(kContextSql));
        context.Bind(1, job).Bind(2, sweep_id);
        ASSIGN_OR_RETURN(bool found, context.Step());
        for (int i = 0; found && i < 3; ++i) {
          static const char* const kNames[] = {"sweep", "train_job",
                                               "checkpoint"};
          axes_text.emplace_back(kNames[i], json(context.Text(i)).dump());
        }
        // Already JSON (an object): the eval attempt's provenance.
        if (found) axes_text.emplace_back("provenance", context.Text(3));
      }
      key_values.clear();
      for (const auto& g : group_by) {
        auto it = axes.find(g);
        key_values.push_back(it == axes.end() ? "null" : it->dump());
      }
    }
    if (!job_ok) continue;
    const double v = s.Double(4);
    ++scanned;
    if (request.raw()) {
      if (out.rows_size() >= limit) continue;
      auto* row = out.add_rows();
      row->set_job_id(job);
      row->set_metric(s.Text(1));
      auto& key = *row->mutable_key();
      key["task"] = json(s.Text(2)).dump();
      key["split"] = json(s.Text(3)).dump();
      for (const auto& [name, text] : axes_text) key[name] = text;
      row->set_n(1);
      row->set_mean(v);
      row->set_min(v);
      row->set_max(v);
      continue;
    }
    std::string gk;
    for (const auto& k : key_values) absl::StrAppend(&gk, k, "\x1f");
    absl::StrAppend(&gk, s.Text(1), "\x1f", s.Text(2), "\x1f", s.Text(3));
    Acc& acc = groups[gk];
    if (acc.n == 0) {
      acc.keys = key_values;
      acc.metric = s.Text(1);
      acc.task = s.Text(2);
      acc.split = s.Text(3);
      acc.min = acc.max = v;
    }
    // Welford.
    ++acc.n;
    const double delta = v - acc.mean;
    acc.mean += delta / acc.n;
    acc.m2 += delta * (v - acc.mean);
    acc.min = std::min(acc.min, v);
    acc.max = std::max(acc.max, v);
  }
  for (const auto& kv : groups) {
    if (out.rows_size() >= limit) break;
    const Acc& acc = kv.second;
    auto* row = out.add_rows();
    for (size_t i = 0; i < group_by.size(); ++i)
      (*row->mutable_key())[group_by[i]] = acc.keys[i];
    if (by_task) {
      (*row->mutable_key())["task"] = json(acc.task).dump();
      (*row->mutable_key())["split"] = json(acc.split).dump();
    }
    row->set_metric(acc.metric);
    row->set_n(static_cast<int32_t>(acc.n));
    row->set_mean(acc.mean);
    const double sd =
        acc.n > 1 ? std::sqrt(std::max(0.0, acc.m2 / (acc.n - 1))) : 0.0;
    row->set_std(sd);
    row->set_stderr(acc.n > 0 ? sd / std::sqrt(static_cast<double>(acc.n)) : 0);
    row->set_min(acc.min);
    row->set_max(acc.max);
  }
  out.set_values_scanned(scanned);
  return out;
}

namespace {

// NOT_FOUND naming the job unless `job_id` exists.
absl::Status RequireJob(Db* db, const std::string& job_id) {
  ASSIGN_OR_RETURN(Stmt e, db->Prepare("SELECT 1 FROM jobs WHERE id=?1"));
  e.Bind(1, job_id);
  ASSIGN_OR_RETURN(bool found, e.Step());
  if (!found) return absl::NotFoundError(absl::StrCat("no job '", job_id, "'"));
  return absl::OkStatus();
}

}  // namespace

absl::StatusOr<v1::GetJobLogsResponse> Store::GetJobLogs(
    const v1::GetJobLogsRequest& request) {
  ReadConn db = Reader();
  RETURN_IF_ERROR(RequireJob(db.get(), request.job_id()));
  ASSIGN_OR_RETURN(
      Stmt s,
      db->Prepare("SELECT attempt, seq, time_ms, line FROM job_logs WHERE "
                  "job_id=?1 AND seq > ?2 AND (?3 = 0 OR attempt = ?3) "
                  "ORDER BY seq LIMIT ?4"));
  s.Bind(1, request.job_id())
      .Bind(2, request.after_seq())
      .Bind(3, request.attempt())
      .Bind(4, request.limit() <= 0 ? 10000 : request.limit());
  v1::GetJobLogsResponse out;
  out.set_last_seq(request.after_seq());
  while (true) {
    ASSIGN_OR_RETURN(bool r, s.Step());
    if (!r) break;
    auto* l = out.add_lines();
    l->set_attempt(static_cast<int32_t>(s.Int(0)));
    l->set_seq(s.Int(1));
    l->set_time_ms(s.Int(2));
    l->set_line(s.Text(3));
    out.set_last_seq(l->seq());
  }
  return out;
}

absl::StatusOr<v1::GetJobMetricsResponse> Store::GetJobMetrics(
    const v1::GetJobMetricsRequest& request) {
  ReadConn db = Reader();
  RETURN_IF_ERROR(RequireJob(db.get(), request.job_id()));
  json keys = json::array();
  for (const auto& k : request.keys()) keys.push_back(k);
  ASSIGN_OR_RETURN(
      Stmt s,
      db->Prepare("SELECT key, step, value, time_ms, attempt FROM metrics "
                  "WHERE job_id=?1 AND step >= ?2 AND (?3 = '[]' OR key IN "
                  "(SELECT value FROM json_each(?3))) ORDER BY key, step"));
  s.Bind(1, request.job_id()).Bind(2, request.min_step()).Bind(3, keys.dump());
  v1::GetJobMetricsResponse out;
  while (true) {
    ASSIGN_OR_RETURN(bool r, s.Step());
    if (!r) break;
    auto* p = out.add_points();
    p->set_key(s.Text(0));
    p->set_step(s.Int(1));
    p->set_value(s.Double(2));
    p->set_time_ms(s.Int(3));
    p->set_attempt(static_cast<int32_t>(s.Int(4)));
  }
  return out;
}

absl::StatusOr<v1::ListWorkersResponse> Store::ListWorkers(
    const v1::ListWorkersRequest& request) {
  ReadConn db = Reader();
  const int64_t now = Now();
  ASSIGN_OR_RETURN(
      Stmt s, db->Prepare("SELECT id, hostname, queues, devices, memory_bytes, "
                          "first_seen_ms, last_seen_ms, version, draining FROM "
                          "workers ORDER BY id"));
  v1::ListWorkersResponse out;
  while (true) {
    ASSIGN_OR_RETURN(bool r, s.Step());
    if (!r) break;
    const bool gone = now - s.Int(6) > config_.lease_ttl_ms;
    if (gone && !request.include_gone()) continue;
    auto* w = out.add_workers();
    w->set_worker_id(s.Text(0));
    w->set_hostname(s.Text(1));
    json q = json::parse(s.Text(2), nullptr, false);
    if (q.is_array()) {
      for (const auto& x : q) w->add_queues(x.get<std::string>());
    }
    w->set_devices_json(s.Text(3));
    w->set_memory_bytes(s.Int(4));
    w->set_first_seen_ms(s.Int(5));
    w->set_last_seen_ms(s.Int(6));
    w->set_version(s.Text(7));
    w->set_status(gone ? "gone" : (s.Int(8) ? "draining" : "idle"));
  }
  for (auto& w : *out.mutable_workers()) {
    ASSIGN_OR_RETURN(
        Stmt j,
        db->Prepare("SELECT id FROM jobs WHERE worker_id=?1 AND state IN "
                    "('LEASED','RUNNING','CANCELLING')"));
    j.Bind(1, w.worker_id());
    while (true) {
      ASSIGN_OR_RETURN(bool r, j.Step());
      if (!r) break;
      w.add_leased_jobs(j.Text(0));
    }
    if (w.leased_jobs_size() > 0 && w.status() == "idle") w.set_status("busy");
  }
  return out;
}

absl::StatusOr<StoreStats> Store::Stats() {
  ReadConn db = Reader();
  StoreStats out;
  {
    ASSIGN_OR_RETURN(
        Stmt s, db->Prepare("SELECT state, COUNT(*) FROM jobs GROUP BY state"));
    while (true) {
      ASSIGN_OR_RETURN(bool r, s.Step());
      if (!r) break;
      out.jobs_by_state[s.Text(0)] = s.Int(1);
    }
  }
  {
    ASSIGN_OR_RETURN(
        Stmt s,
        db->Prepare("SELECT queue, COUNT(*) FROM jobs WHERE state='QUEUED' "
                    "AND paused=0 GROUP BY queue"));
    while (true) {
      ASSIGN_OR_RETURN(bool r, s.Step());
      if (!r) break;
      out.queued_by_queue[s.Text(0)] = s.Int(1);
    }
  }
  {
    ASSIGN_OR_RETURN(
        Stmt s,
        db->Prepare("SELECT COUNT(*) FROM workers WHERE last_seen_ms >= ?1"));
    s.Bind(1, Now() - config_.lease_ttl_ms);
    ASSIGN_OR_RETURN(bool r, s.Step());
    out.workers_alive = r ? s.Int(0) : 0;
  }
  return out;
}

// ---------------------------------------------------------------- operations

absl::Status Store::Backup(const std::string& out_path) {
  sqlite3* dest = nullptr;
  int rc = sqlite3_open_v2(out_path.c_str(), &dest,
                           SQLITE_OPEN_READWRITE | SQLITE_OPEN_CREATE, nullptr);
  if (rc != SQLITE_OK) {
    absl::Status s =
        SqliteError(dest, rc, absl::StrCat("opening backup target ", out_path));
    sqlite3_close_v2(dest);
    return s;
  }
  absl::Status result;
  {
    // The backup reads through the writer connection, step by step, so the
    // writer lock is released between steps and RPCs keep flowing.
    std::unique_lock<std::mutex> lock(mu_);
    sqlite3_backup* b =
        sqlite3_backup_init(dest, "main", writer_->raw(), "main");
    if (!b) {
      result = SqliteError(dest, sqlite3_errcode(dest), "backup init");
    } else {
      while (true) {
        rc = sqlite3_backup_step(b, 256);
        if (rc == SQLITE_DONE) break;
        if (rc != SQLITE_OK && rc != SQLITE_BUSY && rc != SQLITE_LOCKED) {
          result = SqliteError(dest, rc, "backup step");
          break;
        }
        lock.unlock();
        std::this_thread::yield();
        lock.lock();
      }
      sqlite3_backup_finish(b);
    }
  }
  sqlite3_close_v2(dest);
  return result;
}

}  // namespace mtmarl::store

#include "server/store/schema.h"

#include <string>
#include <vector>

#include "absl/strings/str_cat.h"
#include "common/status_macros.h"

namespace mtmarl::store {
namespace {

struct Migration {
  int version;
  const char* description;
  const char* sql;
};

// Forward-only steps. Never edit a released step; add a new one.
const std::vector<Migration>& Migrations() {
  static const std::vector<Migration> m = {
      {1, "initial schema", R"sql(
CREATE TABLE IF NOT EXISTS schema_version(
  version INTEGER PRIMARY KEY, applied_at_ms INTEGER NOT NULL, description TEXT NOT NULL) STRICT;
CREATE TABLE sweeps(
  id TEXT PRIMARY KEY, name TEXT NOT NULL UNIQUE, env TEXT NOT NULL, spec_yaml TEXT NOT NULL,
  spec_hash TEXT NOT NULL, axes TEXT NOT NULL, paused INTEGER NOT NULL DEFAULT 0,
  created_at_ms INTEGER NOT NULL, updated_at_ms INTEGER NOT NULL) STRICT;
CREATE TABLE submit_requests(
  request_id TEXT PRIMARY KEY, sweep_id TEXT NOT NULL, response BLOB NOT NULL,
  created_at_ms INTEGER NOT NULL) STRICT;
CREATE TABLE cells(
  id TEXT PRIMARY KEY, params TEXT NOT NULL, axes TEXT NOT NULL,
  created_at_ms INTEGER NOT NULL) STRICT;
CREATE TABLE sweep_cells(
  sweep_id TEXT NOT NULL REFERENCES sweeps(id), cell_id TEXT NOT NULL REFERENCES cells(id),
  PRIMARY KEY(sweep_id, cell_id)) STRICT, WITHOUT ROWID;
CREATE TABLE jobs(
  seq INTEGER PRIMARY KEY,
  id TEXT NOT NULL UNIQUE,
  kind TEXT NOT NULL,
  queue TEXT NOT NULL,
  state TEXT NOT NULL,
  cell_id TEXT,
  axes TEXT NOT NULL DEFAULT '{}',
  payload TEXT NOT NULL,
  priority INTEGER NOT NULL DEFAULT 0,
  paused INTEGER NOT NULL DEFAULT 0,
  not_before_ms INTEGER NOT NULL DEFAULT 0,
  attempt INTEGER NOT NULL DEFAULT 0,
  lease_token TEXT,
  lease_expires_at_ms INTEGER,
  worker_id TEXT,
  progress_step INTEGER NOT NULL DEFAULT 0,
  progress_total INTEGER NOT NULL DEFAULT 0,
  progress_phase TEXT NOT NULL DEFAULT '',
  progress_message TEXT NOT NULL DEFAULT '',
  message TEXT NOT NULL DEFAULT '',
  error_count INTEGER NOT NULL DEFAULT 0,
  lost_count INTEGER NOT NULL DEFAULT 0,
  preempt_count INTEGER NOT NULL DEFAULT 0,
  max_error_retries INTEGER NOT NULL DEFAULT 3,
  max_lost_retries INTEGER NOT NULL DEFAULT 5,
  resume_from_attempt INTEGER NOT NULL DEFAULT 0,
  summary TEXT NOT NULL DEFAULT '{}',
  created_at_ms INTEGER NOT NULL,
  updated_at_ms INTEGER NOT NULL,
  started_at_ms INTEGER,
  finished_at_ms INTEGER) STRICT;
CREATE INDEX jobs_claim ON jobs(queue, priority DESC, seq) WHERE state = 'QUEUED' AND paused = 0;
CREATE INDEX jobs_leases ON jobs(lease_expires_at_ms)
  WHERE state IN ('LEASED', 'RUNNING', 'CANCELLING');
CREATE INDEX jobs_state ON jobs(state);
CREATE INDEX jobs_cell ON jobs(cell_id);
CREATE INDEX jobs_worker ON jobs(worker_id) WHERE worker_id IS NOT NULL;
CREATE TABLE job_deps(
  job_id TEXT NOT NULL, dep_id TEXT NOT NULL, PRIMARY KEY(job_id, dep_id)) STRICT, WITHOUT ROWID;
CREATE INDEX job_deps_dep ON job_deps(dep_id);
CREATE TABLE sweep_jobs(
  sweep_id TEXT NOT NULL, job_id TEXT NOT NULL, PRIMARY KEY(sweep_id, job_id)) STRICT, WITHOUT ROWID;
CREATE INDEX sweep_jobs_job ON sweep_jobs(job_id);
CREATE TABLE attempts(
  job_id TEXT NOT NULL, attempt INTEGER NOT NULL, worker_id TEXT NOT NULL,
  lease_token TEXT NOT NULL, outcome TEXT NOT NULL, started_at_ms INTEGER NOT NULL,
  ended_at_ms INTEGER, exit_code INTEGER NOT NULL DEFAULT 0, message TEXT NOT NULL DEFAULT '',
  inputs TEXT NOT NULL DEFAULT '[]',
  PRIMARY KEY(job_id, attempt)) STRICT, WITHOUT ROWID;
CREATE TABLE workers(
  id TEXT PRIMARY KEY, hostname TEXT NOT NULL DEFAULT '', queues TEXT NOT NULL DEFAULT '[]',
  devices TEXT NOT NULL DEFAULT '[]', memory_bytes INTEGER NOT NULL DEFAULT 0,
  cpu_cores INTEGER NOT NULL DEFAULT 0, version TEXT NOT NULL DEFAULT '',
  draining INTEGER NOT NULL DEFAULT 0,
  first_seen_ms INTEGER NOT NULL, last_seen_ms INTEGER NOT NULL) STRICT;
CREATE TABLE metrics(
  job_id TEXT NOT NULL, key TEXT NOT NULL, step INTEGER NOT NULL, attempt INTEGER NOT NULL,
  value REAL NOT NULL, time_ms INTEGER NOT NULL,
  PRIMARY KEY(job_id, key, step)) STRICT, WITHOUT ROWID;
CREATE TABLE results(
  job_id TEXT NOT NULL, task TEXT NOT NULL, split TEXT NOT NULL, metric TEXT NOT NULL,
  value REAL NOT NULL, episodes INTEGER NOT NULL DEFAULT 0, attempt INTEGER NOT NULL,
  PRIMARY KEY(job_id, task, metric)) STRICT, WITHOUT ROWID;
CREATE INDEX results_metric ON results(metric, split);
CREATE TABLE checkpoints(
  id TEXT PRIMARY KEY, job_id TEXT NOT NULL, attempt INTEGER NOT NULL, step INTEGER NOT NULL,
  digest TEXT NOT NULL, size_bytes INTEGER NOT NULL, metrics TEXT NOT NULL DEFAULT '{}',
  score REAL, state TEXT NOT NULL, created_at_ms INTEGER NOT NULL) STRICT;
CREATE INDEX checkpoints_job ON checkpoints(job_id, step);
CREATE INDEX checkpoints_digest ON checkpoints(digest);
CREATE TABLE artifacts(
  digest TEXT PRIMARY KEY, size_bytes INTEGER NOT NULL, kind TEXT NOT NULL,
  state TEXT NOT NULL, producer_job TEXT, created_at_ms INTEGER NOT NULL) STRICT;
CREATE TABLE job_outputs(
  job_id TEXT NOT NULL, name TEXT NOT NULL, digest TEXT NOT NULL, size_bytes INTEGER NOT NULL,
  PRIMARY KEY(job_id, name)) STRICT, WITHOUT ROWID;
CREATE INDEX job_outputs_digest ON job_outputs(digest);
CREATE TABLE job_logs(
  seq INTEGER PRIMARY KEY, job_id TEXT NOT NULL, attempt INTEGER NOT NULL,
  time_ms INTEGER NOT NULL, line TEXT NOT NULL) STRICT;
CREATE INDEX job_logs_job ON job_logs(job_id, seq);
)sql"},
      // Per-run summary of results (issue: result queries stay fast at 100k
      // rows): per (eval job, metric, split) the sum and count of its task
      // values, maintained by triggers from `results` (so every writer,
      // including direct SQL, keeps it exact; each trigger recomputes the
      // job's rows of that metric instead of adding deltas: no drift).
      // QueryResults without by_task reads it instead of the task rows. The
      // unary + keeps SQLite on the primary key (job_id, ...) rather than the
      // results_metric index, which would scan every row of the metric per
      // insert (quadratic ingest).
      {2, "per-run result summary (run_values)", R"sql(
CREATE TABLE run_values(
  job_id TEXT NOT NULL, metric TEXT NOT NULL, split TEXT NOT NULL,
  total REAL NOT NULL, n INTEGER NOT NULL,
  PRIMARY KEY(job_id, metric, split)) STRICT, WITHOUT ROWID;
CREATE TRIGGER results_run_values_insert AFTER INSERT ON results BEGIN
  DELETE FROM run_values WHERE job_id = NEW.job_id AND metric = NEW.metric;
  INSERT INTO run_values(job_id, metric, split, total, n)
    SELECT job_id, metric, split, SUM(value), COUNT(*) FROM results
    WHERE job_id = NEW.job_id AND +metric = NEW.metric GROUP BY split;
END;
CREATE TRIGGER results_run_values_update AFTER UPDATE ON results BEGIN
  DELETE FROM run_values WHERE job_id = OLD.job_id AND metric = OLD.metric;
  INSERT INTO run_values(job_id, metric, split, total, n)
    SELECT job_id, metric, split, SUM(value), COUNT(*) FROM results
    WHERE job_id = OLD.job_id AND +metric = OLD.metric GROUP BY split;
  DELETE FROM run_values WHERE job_id = NEW.job_id AND metric = NEW.metric;
  INSERT INTO run_values(job_id, metric, split, total, n)
    SELECT job_id, metric, split, SUM(value), COUNT(*) FROM results
    WHERE job_id = NEW.job_id AND +metric = NEW.metric GROUP BY split;
END;
CREATE TRIGGER results_run_values_delete AFTER DELETE ON results BEGIN
  DELETE FROM run_values WHERE job_id = OLD.job_id AND metric = OLD.metric;
  INSERT INTO run_values(job_id, metric, split, total, n)
    SELECT job_id, metric, split, SUM(value), COUNT(*) FROM results
    WHERE job_id = OLD.job_id AND +metric = OLD.metric GROUP BY split;
END;
INSERT INTO run_values(job_id, metric, split, total, n)
  SELECT job_id, metric, split, SUM(value), COUNT(*) FROM results
  GROUP BY job_id, metric, split;
)sql"},
      // Which code and machine ran each attempt (ReportResult's
      // provenance_json): shown by `mtctl job` and with result rows.
      {3, "attempt provenance (attempts.provenance)", R"sql(
ALTER TABLE attempts ADD COLUMN provenance TEXT NOT NULL DEFAULT '{}';
)sql"},
  };
  return m;
}

}  // namespace

int LatestSchemaVersion() { return Migrations().back().version; }

absl::StatusOr<int> CurrentSchemaVersion(Db* db) {
  ASSIGN_OR_RETURN(Stmt stmt, db->Prepare("PRAGMA user_version"));
  ASSIGN_OR_RETURN(bool row, stmt.Step());
  return row ? static_cast<int>(stmt.Int(0)) : 0;
}

absl::StatusOr<int> Migrate(Db* db, int64_t now_ms) {
  RETURN_IF_ERROR(db->Exec("BEGIN EXCLUSIVE"));
  auto rollback = [&](absl::Status s) {
    db->Exec("ROLLBACK").IgnoreError();
    return s;
  };
  auto current = CurrentSchemaVersion(db);
  if (!current.ok()) return rollback(current.status());
  if (*current > LatestSchemaVersion()) {
    return rollback(absl::FailedPreconditionError(absl::StrCat(
        "database ", db->path(), " has schema version ", *current,
        " but this mtcoord only knows up to ", LatestSchemaVersion(),
        "; run a newer mtcoord (downgrades are not supported)")));
  }
  int version = *current;
  for (const auto& m : Migrations()) {
    if (m.version <= version) continue;
    absl::Status s = db->Exec(m.sql);
    if (!s.ok())
      return rollback(Annotate(s, absl::StrCat("migration ", m.version)));
    auto ins = db->Prepare(
        "INSERT INTO schema_version(version, applied_at_ms, description) "
        "VALUES (?1, ?2, ?3)");
    if (!ins.ok()) return rollback(ins.status());
    s = ins->Bind(1, m.version).Bind(2, now_ms).Bind(3, m.description).Run();
    if (!s.ok()) return rollback(s);
    s = db->Exec(absl::StrCat("PRAGMA user_version=", m.version));
    if (!s.ok()) return rollback(s);
    version = m.version;
  }
  RETURN_IF_ERROR(db->Exec("COMMIT"));
  return version;
}

}  // namespace mtmarl::store

// File: server/store/store_queries.cc
//
// Store's read-only queries on the read-connection pool: sweeps (with their
// progress and status), jobs (list and detail), job logs and metrics,
// workers, and the counts behind the Prometheus gauges. QueryResults has its
// own file (store_results.cc).

#include <algorithm>
#include <map>
#include <string>
#include <utility>
#include <vector>

#include "absl/strings/str_cat.h"
#include "common/status_macros.h"
#include "nlohmann/json.hpp"
#include "server/store/store.h"
#include "server/store/store_internal.h"

namespace mtmarl::store {

using json = nlohmann::json;

namespace {

const char* KindName(v1::JobKind k) {
  switch (k) {
    case v1::COLLECT:
      return "collect";
    case v1::TRAIN:
      return "train";
    case v1::EVAL:
      return "eval";
    case v1::IMPORT:
      return "import";
    default:
      return "";
  }
}

bool IsTerminal(const std::string& state) {
  return state == "SUCCEEDED" || state == "FAILED" || state == "CANCELLED" ||
         state == "UPSTREAM_FAILED";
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

// NOT_FOUND naming the job unless `job_id` exists.
absl::Status RequireJob(Db* db, const std::string& job_id) {
  ASSIGN_OR_RETURN(Stmt e, db->Prepare("SELECT 1 FROM jobs WHERE id=?1"));
  e.Bind(1, job_id);
  ASSIGN_OR_RETURN(bool found, e.Step());
  if (!found) return absl::NotFoundError(absl::StrCat("no job '", job_id, "'"));
  return absl::OkStatus();
}

}  // namespace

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

}  // namespace mtmarl::store

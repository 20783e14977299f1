// File: server/store/store_leases.cc
//
// Store's lease life cycle (docs/coordinator.md, 'Worker protocol'): worker
// rows, Claim (issuing a lease with the job's inputs and resume
// checkpoints), lease checks and heartbeats, and the ends of a lease that
// re-queue or fail its job (RequeueOrFailLocked; LOST by expiry or by a
// worker restart).

#include <openssl/rand.h>

#include <chrono>
#include <map>
#include <optional>
#include <string>
#include <vector>

#include "absl/strings/str_cat.h"
#include "common/logging.h"
#include "common/status_macros.h"
#include "nlohmann/json.hpp"
#include "server/store/store.h"
#include "server/store/store_internal.h"

namespace mtmarl::store {

using json = nlohmann::json;

namespace {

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

}  // namespace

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
          // The job (collect or import) that made each task's dataset.
          std::map<std::string, std::string> maker_to_task;
          if (payload.is_object() && payload["datasets"].is_array()) {
            for (const auto& d : payload["datasets"]) {
              const std::string maker = d.contains("import_job")
                                            ? d.value("import_job", "")
                                            : d.value("collect_job", "");
              maker_to_task[maker] = d.value("task", "");
            }
          }
          while (true) {
            ASSIGN_OR_RETURN(bool r, in.Step());
            if (!r) break;
            auto* ref = a.add_inputs();
            const std::string task = maker_to_task[in.Text(3)];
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
      !internal::IsActive(state)) {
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

}  // namespace mtmarl::store

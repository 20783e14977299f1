// File: server/store/store_reports.cc
//
// Store's handling of what a lease holder reports: metrics, log lines,
// committed checkpoints and the attempt's result (outputs, eval results,
// and the job's next state).

#include <cmath>
#include <string>

#include "absl/strings/str_cat.h"
#include "common/status_macros.h"
#include "nlohmann/json.hpp"
#include "server/store/store.h"

namespace mtmarl::store {

using json = nlohmann::json;

namespace {

std::string JsonOr(const std::string& text, const char* fallback) {
  return text.empty() ? fallback : text;
}

}  // namespace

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

}  // namespace mtmarl::store

// File: server/store/store_control.cc
//
// Store's user control of jobs: Cancel (graceful, stop or force), Pause /
// Resume and Retry, on a sweep or on named jobs (ResolveTargetLocked).

#include <algorithm>
#include <string>
#include <utility>
#include <vector>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_join.h"
#include "common/status_macros.h"
#include "server/store/store.h"
#include "server/store/store_internal.h"

namespace mtmarl::store {

absl::StatusOr<std::vector<std::string>> Store::ResolveTargetLocked(
    Db* db, const std::string& sweep,
    const google::protobuf::RepeatedPtrField<std::string>& ids,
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

absl::StatusOr<v1::ControlResponse> Store::Cancel(
    const v1::ControlRequest& request) {
  v1::ControlResponse out;
  RETURN_IF_ERROR(WithWriteTxn([&](Db* db) -> absl::Status {
    ASSIGN_OR_RETURN(
        auto targets,
        ResolveTargetLocked(db, request.sweep(), request.job_ids(), true));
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
      } else if (internal::IsActive(state)) {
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
    // Pausing a sweep leaves shared jobs alone; resuming resumes all of its
    // jobs.
    ASSIGN_OR_RETURN(
        auto targets,
        ResolveTargetLocked(db, request.sweep(), request.job_ids(), paused));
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
    ASSIGN_OR_RETURN(
        auto targets,
        ResolveTargetLocked(db, request.sweep(), request.job_ids(), false));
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

}  // namespace mtmarl::store

// File: server/store/store_artifacts.cc
//
// Store's artifact index: recording and stating blobs, the checkpoint list
// of a train job, and the index side of the two-phase GC (retention, marking
// unreferenced artifacts, forgetting deleted ones).

#include <string>
#include <vector>

#include "absl/strings/str_cat.h"
#include "common/status_macros.h"
#include "server/store/store.h"
#include "server/store/store_internal.h"

namespace mtmarl::store {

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

}  // namespace mtmarl::store

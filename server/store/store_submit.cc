// File: server/store/store_submit.cc
//
// Store::Submit and FindSubmitRequest: recording an expanded sweep (sweep,
// cells, jobs with their initial states and dependencies) in one
// transaction, idempotent by request id. Import jobs (`dataset.import`) are
// recorded SUCCEEDED with their artifact as output `dataset`, so their
// train jobs lease it like a collected dataset.

#include <algorithm>
#include <map>
#include <string>
#include <vector>

#include "absl/strings/str_cat.h"
#include "common/status_macros.h"
#include "nlohmann/json.hpp"
#include "server/store/store.h"
#include "server/store/store_internal.h"

namespace mtmarl::store {

using json = nlohmann::json;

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
    // Every imported dataset must already be on the coordinator (mtctl
    // submit uploads it first); otherwise nothing is created.
    std::map<std::string, int64_t> import_sizes;  // digest -> bytes
    for (const auto& job : sw.jobs) {
      if (job.kind != sweep::JobKind::kImport) continue;
      const std::string digest = job.payload.value("artifact", "");
      const std::string task = job.payload.value("task", "");
      ASSIGN_OR_RETURN(Stmt a,
                       db->Prepare("SELECT size_bytes, kind FROM artifacts "
                                   "WHERE digest=?1 AND state='live'"));
      a.Bind(1, digest);
      ASSIGN_OR_RETURN(bool row, a.Step());
      if (!row) {
        return absl::FailedPreconditionError(absl::StrCat(
            "dataset.import: the dataset of task ", task, " (", digest,
            ") is not on the coordinator; give the dataset directory's path in "
            "dataset.import instead (mtctl submit uploads it); "
            "nothing was created"));
      }
      if (a.Text(1) != "dataset") {
        return absl::FailedPreconditionError(absl::StrCat(
            "dataset.import: artifact ", digest, " named for task ", task,
            " is a ", a.Text(1), ", not a dataset; nothing was created"));
      }
      import_sizes[digest] = a.Int(0);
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
    resp.set_num_import_jobs(sw.num_import);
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
      const bool is_import = job.kind == sweep::JobKind::kImport;
      if (is_import) {
        state = "SUCCEEDED";
        message = "imported dataset " + job.payload.value("artifact", "");
      }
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
      if (is_new && is_import) {
        const std::string digest = job.payload.value("artifact", "");
        ASSIGN_OR_RETURN(Stmt t,
                         db->Prepare("UPDATE jobs SET started_at_ms=?2, "
                                     "finished_at_ms=?2 WHERE id=?1"));
        RETURN_IF_ERROR(t.Bind(1, job.id).Bind(2, now).Run());
        // The output row also keeps the artifact from the GC.
        ASSIGN_OR_RETURN(
            Stmt o, db->Prepare("INSERT OR IGNORE INTO job_outputs(job_id, "
                                "name, digest, size_bytes) VALUES "
                                "(?1,'dataset',?2,?3)"));
        RETURN_IF_ERROR(o.Bind(1, job.id)
                            .Bind(2, digest)
                            .Bind(3, import_sizes[digest])
                            .Run());
      }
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

}  // namespace mtmarl::store

// File: server/service/coordinator_service.cc
//
// CoordinatorService (see coordinator_service.h): the mtctl-facing RPCs and
// the two-phase artifact GC.

#include "server/service/coordinator_service.h"

#include "common/logging.h"
#include "common/status_macros.h"
#include "server/artifacts/blob_store.h"
#include "server/store/store.h"
#include "server/sweep/sweep.h"

namespace mtmarl::service {

namespace {

constexpr size_t kMaxSpecBytes = 1 << 20;

// A dry-run Submit's answer: the expansion, nothing stored.
void FillDryRun(const sweep::ExpandedSweep& sw, int max_listed,
                v1::SubmitResponse* out) {
  if (max_listed <= 0) max_listed = 1000;
  out->set_sweep_id(sw.id);
  out->set_name(sw.name);
  out->set_dry_run(true);
  out->set_num_cells(static_cast<int32_t>(sw.cells.size()));
  out->set_num_collect_jobs(sw.num_collect);
  out->set_num_train_jobs(sw.num_train);
  out->set_num_eval_jobs(sw.num_eval);
  out->set_num_import_jobs(sw.num_import);
  out->set_spec_hash(sw.spec_hash);
  for (const auto& a : sw.axes) out->add_axes(a);
  for (const auto& c : sw.cells) {
    if (out->cells_size() >= max_listed) break;
    auto* cell = out->add_cells();
    cell->set_id(c.id);
    cell->set_axes_json(c.axes.dump());
    cell->set_params_json(c.params.dump());
  }
  for (const auto& j : sw.jobs) {
    if (out->jobs_size() >= max_listed) break;
    auto* job = out->add_jobs();
    job->set_id(j.id);
    job->set_kind(static_cast<v1::JobKind>(j.kind));
    job->set_queue(j.queue);
    for (const auto& d : j.depends_on) job->add_depends_on(d);
    job->set_cell_id(j.cell_id);
    job->set_payload_json(j.payload.dump());
  }
}

}  // namespace

CoordinatorService::CoordinatorService(ServiceContext* context)
    : context_(context) {}

grpc::Status CoordinatorService::GetServerInfo(grpc::ServerContext* ctx,
                                               const v1::GetServerInfoRequest*,
                                               v1::ServerInfo* out) {
  return context_->Handle("GetServerInfo", ctx, Role::kWorker, [&] {
    const ServerConfig& config = context_->config();
    out->set_version(kVersion);
    out->set_api_version("mtmarl.v1");
    out->set_uptime_seconds((SystemNowMs() - context_->started_ms()) / 1000);
    out->set_heartbeat_interval_ms(config.heartbeat_interval_ms);
    out->set_lease_ttl_ms(config.lease_ttl_ms);
    out->set_max_message_bytes(config.max_message_bytes);
    out->set_schema_version(context_->store()->schema_version());
    return absl::OkStatus();
  });
}

grpc::Status CoordinatorService::Submit(grpc::ServerContext* ctx,
                                        const v1::SubmitRequest* req,
                                        v1::SubmitResponse* out) {
  return context_->Handle("Submit", ctx, Role::kAdmin, [&]() -> absl::Status {
    if (req->spec_yaml().size() > kMaxSpecBytes) {
      return absl::InvalidArgumentError(
          absl::StrCat("sweep file is ", req->spec_yaml().size(),
                       " bytes; the limit is ", kMaxSpecBytes));
    }
    if (!req->request_id().empty() && !req->dry_run()) {
      ASSIGN_OR_RETURN(auto prior,
                       context_->store()->FindSubmitRequest(req->request_id()));
      if (prior) {
        *out = *prior;
        return absl::OkStatus();
      }
    }
    const sweep::TaskCatalog* catalog = context_->config().catalog;
    if (catalog == nullptr) {
      ASSIGN_OR_RETURN(catalog, sweep::RegistryTaskCatalog());
    }
    ASSIGN_OR_RETURN(
        sweep::ExpandedSweep sw,
        sweep::ParseAndExpandSweep(
            req->spec_yaml(),
            req->file_name().empty() ? "sweep.yaml" : req->file_name(),
            *catalog));
    if (req->dry_run()) {
      FillDryRun(sw, req->max_listed(), out);
      return absl::OkStatus();
    }
    ASSIGN_OR_RETURN(
        *out, context_->store()->Submit(sw, req->spec_yaml(), req->request_id(),
                                        req->extend(), req->max_listed()));
    MT_LOG(INFO) << "submit " << sw.name << " (" << sw.id
                 << "): " << out->new_cells() << " new cells, "
                 << out->new_jobs() << " new jobs";
    return absl::OkStatus();
  });
}

grpc::Status CoordinatorService::GetSweep(grpc::ServerContext* ctx,
                                          const v1::GetSweepRequest* req,
                                          v1::Sweep* out) {
  return context_->Handle(
      "GetSweep", ctx, Role::kWorker, [&]() -> absl::Status {
        ASSIGN_OR_RETURN(*out, context_->store()->GetSweep(req->sweep()));
        return absl::OkStatus();
      });
}
grpc::Status CoordinatorService::ListSweeps(grpc::ServerContext* ctx,
                                            const v1::ListSweepsRequest* req,
                                            v1::ListSweepsResponse* out) {
  return context_->Handle(
      "ListSweeps", ctx, Role::kWorker, [&]() -> absl::Status {
        ASSIGN_OR_RETURN(*out, context_->store()->ListSweeps(*req));
        return absl::OkStatus();
      });
}
grpc::Status CoordinatorService::ListJobs(grpc::ServerContext* ctx,
                                          const v1::ListJobsRequest* req,
                                          v1::ListJobsResponse* out) {
  return context_->Handle(
      "ListJobs", ctx, Role::kWorker, [&]() -> absl::Status {
        ASSIGN_OR_RETURN(*out, context_->store()->ListJobs(*req));
        return absl::OkStatus();
      });
}
grpc::Status CoordinatorService::GetJob(grpc::ServerContext* ctx,
                                        const v1::GetJobRequest* req,
                                        v1::JobDetail* out) {
  return context_->Handle("GetJob", ctx, Role::kWorker, [&]() -> absl::Status {
    ASSIGN_OR_RETURN(*out, context_->store()->GetJob(req->job_id()));
    return absl::OkStatus();
  });
}
grpc::Status CoordinatorService::Cancel(grpc::ServerContext* ctx,
                                        const v1::ControlRequest* req,
                                        v1::ControlResponse* out) {
  return context_->Handle("Cancel", ctx, Role::kAdmin, [&]() -> absl::Status {
    ASSIGN_OR_RETURN(*out, context_->store()->Cancel(*req));
    return absl::OkStatus();
  });
}
grpc::Status CoordinatorService::Pause(grpc::ServerContext* ctx,
                                       const v1::ControlRequest* req,
                                       v1::ControlResponse* out) {
  return context_->Handle("Pause", ctx, Role::kAdmin, [&]() -> absl::Status {
    ASSIGN_OR_RETURN(*out, context_->store()->SetPaused(*req, true));
    return absl::OkStatus();
  });
}
grpc::Status CoordinatorService::Resume(grpc::ServerContext* ctx,
                                        const v1::ControlRequest* req,
                                        v1::ControlResponse* out) {
  return context_->Handle("Resume", ctx, Role::kAdmin, [&]() -> absl::Status {
    ASSIGN_OR_RETURN(*out, context_->store()->SetPaused(*req, false));
    return absl::OkStatus();
  });
}
grpc::Status CoordinatorService::Retry(grpc::ServerContext* ctx,
                                       const v1::RetryRequest* req,
                                       v1::ControlResponse* out) {
  return context_->Handle("Retry", ctx, Role::kAdmin, [&]() -> absl::Status {
    ASSIGN_OR_RETURN(*out, context_->store()->Retry(*req));
    return absl::OkStatus();
  });
}
grpc::Status CoordinatorService::QueryResults(
    grpc::ServerContext* ctx, const v1::QueryResultsRequest* req,
    v1::QueryResultsResponse* out) {
  return context_->Handle(
      "QueryResults", ctx, Role::kWorker, [&]() -> absl::Status {
        ASSIGN_OR_RETURN(*out, context_->store()->QueryResults(*req));
        return absl::OkStatus();
      });
}
grpc::Status CoordinatorService::GetJobLogs(grpc::ServerContext* ctx,
                                            const v1::GetJobLogsRequest* req,
                                            v1::GetJobLogsResponse* out) {
  return context_->Handle(
      "GetJobLogs", ctx, Role::kWorker, [&]() -> absl::Status {
        ASSIGN_OR_RETURN(*out, context_->store()->GetJobLogs(*req));
        return absl::OkStatus();
      });
}
grpc::Status CoordinatorService::GetJobMetrics(
    grpc::ServerContext* ctx, const v1::GetJobMetricsRequest* req,
    v1::GetJobMetricsResponse* out) {
  return context_->Handle(
      "GetJobMetrics", ctx, Role::kWorker, [&]() -> absl::Status {
        ASSIGN_OR_RETURN(*out, context_->store()->GetJobMetrics(*req));
        return absl::OkStatus();
      });
}
grpc::Status CoordinatorService::ListWorkers(grpc::ServerContext* ctx,
                                             const v1::ListWorkersRequest* req,
                                             v1::ListWorkersResponse* out) {
  return context_->Handle(
      "ListWorkers", ctx, Role::kWorker, [&]() -> absl::Status {
        ASSIGN_OR_RETURN(*out, context_->store()->ListWorkers(*req));
        return absl::OkStatus();
      });
}
grpc::Status CoordinatorService::ListCheckpoints(
    grpc::ServerContext* ctx, const v1::ListCheckpointsRequest* req,
    v1::ListCheckpointsResponse* out) {
  return context_->Handle(
      "ListCheckpoints", ctx, Role::kWorker, [&]() -> absl::Status {
        ASSIGN_OR_RETURN(*out,
                         context_->store()->ListCheckpoints(req->job_id()));
        return absl::OkStatus();
      });
}
grpc::Status CoordinatorService::CollectGarbage(
    grpc::ServerContext* ctx, const v1::CollectGarbageRequest* req,
    v1::CollectGarbageResponse* out) {
  return context_->Handle(
      "CollectGarbage", ctx, Role::kAdmin,
      [&]() -> absl::Status { return RunGc(0, out, req->dry_run()); });
}

// Two-phase GC: mark in the index, delete blobs, forget rows.
absl::Status CoordinatorService::RunGc(int64_t min_age_ms,
                                       v1::CollectGarbageResponse* out,
                                       bool dry_run) {
  int checkpoints = 0;
  ASSIGN_OR_RETURN(auto digests, context_->store()->MarkGarbage(
                                     min_age_ms, &checkpoints, dry_run));
  int blobs = 0;
  int64_t bytes = 0;
  for (const auto& d : digests) {
    auto size = context_->blobs()->Size(d);
    if (dry_run) {
      ++blobs;
      if (size.ok()) bytes += *size;
      continue;
    }
    absl::Status s = context_->blobs()->Delete(d);
    if (!s.ok()) {
      MT_LOG(WARNING) << "gc: deleting " << d << ": " << s << " (will retry)";
      continue;
    }
    RETURN_IF_ERROR(context_->store()->ForgetArtifact(d));
    ++blobs;
    if (size.ok()) bytes += *size;
  }
  if (out) {
    out->set_checkpoints_deleted(checkpoints);
    out->set_blobs_deleted(blobs);
    out->set_bytes_freed(bytes);
  }
  if (!dry_run && (blobs > 0 || checkpoints > 0)) {
    MT_LOG(INFO) << "gc: " << checkpoints << " checkpoint(s) retired, " << blobs
                 << " blob(s) deleted, " << bytes << " bytes freed";
  }
  return absl::OkStatus();
}

}  // namespace mtmarl::service

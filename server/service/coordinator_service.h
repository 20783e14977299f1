// File: server/service/coordinator_service.h
//
// CoordinatorService: the mtmarl.v1.Coordinator gRPC service (mtctl's RPCs:
// submit, queries, control, GC). Every RPC runs in ServiceContext::Handle;
// it holds no state of its own beyond the shared context.
//
// Thread-safe: RPCs arrive on any gRPC thread.
#ifndef MTMARL_SERVER_SERVICE_COORDINATOR_SERVICE_H_
#define MTMARL_SERVER_SERVICE_COORDINATOR_SERVICE_H_

#include <cstdint>

#include "absl/status/status.h"
#include "mtmarl/v1/coordinator.grpc.pb.h"
#include "server/service/service_context.h"

namespace mtmarl::service {

class CoordinatorService final : public v1::Coordinator::Service {
 public:
  // `context` must outlive the service.
  explicit CoordinatorService(ServiceContext* context);

  // Two-phase GC: marks in the index (retention and unreferenced blobs older
  // than `min_age_ms`), deletes the blobs, forgets their rows; `out` (may be
  // null) gets the counts. dry_run: counts only. The CollectGarbage RPC and
  // CoordServer's timer.
  absl::Status RunGc(int64_t min_age_ms, v1::CollectGarbageResponse* out,
                     bool dry_run = false);

  grpc::Status GetServerInfo(grpc::ServerContext* ctx,
                             const v1::GetServerInfoRequest* req,
                             v1::ServerInfo* out) override;
  grpc::Status Submit(grpc::ServerContext* ctx, const v1::SubmitRequest* req,
                      v1::SubmitResponse* out) override;
  grpc::Status GetSweep(grpc::ServerContext* ctx,
                        const v1::GetSweepRequest* req,
                        v1::Sweep* out) override;
  grpc::Status ListSweeps(grpc::ServerContext* ctx,
                          const v1::ListSweepsRequest* req,
                          v1::ListSweepsResponse* out) override;
  grpc::Status ListJobs(grpc::ServerContext* ctx,
                        const v1::ListJobsRequest* req,
                        v1::ListJobsResponse* out) override;
  grpc::Status GetJob(grpc::ServerContext* ctx, const v1::GetJobRequest* req,
                      v1::JobDetail* out) override;
  grpc::Status Cancel(grpc::ServerContext* ctx, const v1::ControlRequest* req,
                      v1::ControlResponse* out) override;
  grpc::Status Pause(grpc::ServerContext* ctx, const v1::ControlRequest* req,
                     v1::ControlResponse* out) override;
  grpc::Status Resume(grpc::ServerContext* ctx, const v1::ControlRequest* req,
                      v1::ControlResponse* out) override;
  grpc::Status Retry(grpc::ServerContext* ctx, const v1::RetryRequest* req,
                     v1::ControlResponse* out) override;
  grpc::Status QueryResults(grpc::ServerContext* ctx,
                            const v1::QueryResultsRequest* req,
                            v1::QueryResultsResponse* out) override;
  grpc::Status GetJobLogs(grpc::ServerContext* ctx,
                          const v1::GetJobLogsRequest* req,
                          v1::GetJobLogsResponse* out) override;
  grpc::Status GetJobMetrics(grpc::ServerContext* ctx,
                             const v1::GetJobMetricsRequest* req,
                             v1::GetJobMetricsResponse* out) override;
  grpc::Status ListWorkers(grpc::ServerContext* ctx,
                           const v1::ListWorkersRequest* req,
                           v1::ListWorkersResponse* out) override;
  grpc::Status ListCheckpoints(grpc::ServerContext* ctx,
                               const v1::ListCheckpointsRequest* req,
                               v1::ListCheckpointsResponse* out) override;
  grpc::Status CollectGarbage(grpc::ServerContext* ctx,
                              const v1::CollectGarbageRequest* req,
                              v1::CollectGarbageResponse* out) override;

 private:
  ServiceContext* const context_;
};

}  // namespace mtmarl::service

#endif  // MTMARL_SERVER_SERVICE_COORDINATOR_SERVICE_H_

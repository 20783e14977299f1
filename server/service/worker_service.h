// File: server/service/worker_service.h
//
// WorkerService: the mtmarl.v1.WorkerService gRPC service (the worker
// protocol of docs/coordinator.md: Synchronize, the metric/log/checkpoint
// reports, ReportResult). Owns, in memory, each worker's last row refresh and
// process instance (a new instance under a known worker_id releases its old
// leases).
//
// Thread-safe: RPCs arrive on any gRPC thread; touch_mu_ guards the maps.
#ifndef MTMARL_SERVER_SERVICE_WORKER_SERVICE_H_
#define MTMARL_SERVER_SERVICE_WORKER_SERVICE_H_

#include <cstdint>
#include <mutex>
#include <string>
#include <unordered_map>
#include <utility>

#include "mtmarl/v1/worker.grpc.pb.h"
#include "server/service/service_context.h"

namespace mtmarl::service {

class WorkerService final : public v1::WorkerService::Service {
 public:
  // `context` must outlive the service.
  explicit WorkerService(ServiceContext* context);

  grpc::Status Synchronize(grpc::ServerContext* ctx,
                           const v1::SynchronizeRequest* req,
                           v1::SynchronizeResponse* out) override;
  grpc::Status ReportMetrics(grpc::ServerContext* ctx,
                             const v1::ReportMetricsRequest* req,
                             v1::ReportMetricsResponse* out) override;
  grpc::Status CommitCheckpoint(grpc::ServerContext* ctx,
                                const v1::CommitCheckpointRequest* req,
                                v1::CommitCheckpointResponse* out) override;
  grpc::Status ReportResult(grpc::ServerContext* ctx,
                            const v1::ReportResultRequest* req,
                            v1::ReportResultResponse* out) override;
  grpc::Status AppendLogs(grpc::ServerContext* ctx,
                          const v1::AppendLogsRequest* req,
                          v1::AppendLogsResponse* out) override;

 private:
  bool Restarted(const v1::WorkerInfo& worker);
  bool ShouldTouch(const std::string& worker_id, bool draining, int64_t now);

  ServiceContext* const context_;
  std::mutex touch_mu_;
  // worker_id -> (last refresh ms, draining then).
  std::unordered_map<std::string, std::pair<int64_t, bool>> last_touch_;
  std::unordered_map<std::string, std::string> instances_;  // by worker_id
};

}  // namespace mtmarl::service

#endif  // MTMARL_SERVER_SERVICE_WORKER_SERVICE_H_

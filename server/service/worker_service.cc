// File: server/service/worker_service.cc
//
// WorkerService (see worker_service.h): the worker protocol's RPCs
// (Synchronize: registration, heartbeat, claim and long-poll; the reports).

#include "server/service/worker_service.h"

#include <algorithm>
#include <functional>
#include <thread>

#include "common/logging.h"
#include "common/rng.h"
#include "common/status_macros.h"
#include "server/store/store.h"

namespace mtmarl::service {

WorkerService::WorkerService(ServiceContext* context) : context_(context) {}

// Whether `worker` is a new process under a known worker_id (its
// instance_id changed since the last call of this coordinator process).
// Kept in memory: after a coordinator restart the first call of each
// worker only records its instance.
bool WorkerService::Restarted(const v1::WorkerInfo& worker) {
  if (worker.instance_id().empty() || worker.worker_id().empty()) return false;
  std::lock_guard<std::mutex> lock(touch_mu_);
  std::string& known = instances_[worker.worker_id()];
  const bool restarted = !known.empty() && known != worker.instance_id();
  known = worker.instance_id();
  return restarted;
}

// Worker rows are refreshed at most every min(1 s, TTL/4) per worker (the
// heartbeat itself is the lease's write), which halves the writes per beat.
bool WorkerService::ShouldTouch(const std::string& worker_id, bool draining,
                                int64_t now) {
  const int64_t every =
      std::min<int64_t>(1000, context_->config().lease_ttl_ms / 4);
  std::lock_guard<std::mutex> lock(touch_mu_);
  auto& entry = last_touch_[worker_id];
  if (entry.first != 0 && now - entry.first < every && entry.second == draining)
    return false;
  entry = {now, draining};
  return true;
}

grpc::Status WorkerService::Synchronize(grpc::ServerContext* ctx,
                                        const v1::SynchronizeRequest* req,
                                        v1::SynchronizeResponse* out) {
  return context_->Handle(
      "Synchronize", ctx, Role::kWorker, [&]() -> absl::Status {
        store::Store* st = context_->store();
        const ServerConfig& config = context_->config();
        if (Restarted(req->worker())) {
          ASSIGN_OR_RETURN(
              int released,
              st->ReleaseWorkerLeases(
                  req->worker().worker_id(),
                  "worker " + req->worker().worker_id() +
                      " restarted (new instance); its lease was released"));
          if (released > 0) {
            MT_LOG(INFO) << "worker " << req->worker().worker_id()
                         << " restarted: released " << released << " lease(s)";
          }
        }
        if (ShouldTouch(req->worker().worker_id(), req->draining(),
                        st->Now()) ||
            req->worker().worker_id().empty()) {
          RETURN_IF_ERROR(st->TouchWorker(req->worker(), req->draining()));
        }
        if (req->has_lease() && !req->lease().job_id().empty()) {
          ASSIGN_OR_RETURN(v1::JobState state,
                           st->Heartbeat(req->lease(), req->progress()));
          const int64_t now = st->Now();
          out->set_lease_expires_at_ms(now + config.lease_ttl_ms);
          out->set_next_sync_at_ms(now + config.heartbeat_interval_ms);
          if (state == v1::CANCELLING) {
            out->mutable_stop()->set_reason(v1::Stop::CANCELLED);
            out->mutable_stop()->set_message(
                "cancelled by user: stop, then ReportResult(CANCELLED)");
          } else {
            out->mutable_continue_()->set_state(state);
          }
          return absl::OkStatus();
        }
        // Idle: a lease now, or long-poll.
        if (req->draining() || context_->draining()) {
          out->mutable_idle();
          out->set_next_sync_at_ms(st->Now() + config.heartbeat_interval_ms);
          return absl::OkStatus();
        }
        thread_local Rng rng(
            static_cast<uint64_t>(SystemNowMs()),
            std::hash<std::thread::id>()(std::this_thread::get_id()));
        const int64_t hold =
            std::min<int64_t>(req->max_wait_ms(), config.long_poll_ms) *
            (0.8 + 0.4 * rng.Uniform());
        const int64_t deadline = st->Now() + std::max<int64_t>(0, hold);
        while (true) {
          ASSIGN_OR_RETURN(auto assignment, st->Claim(req->worker()));
          if (assignment) {
            const int64_t now = st->Now();
            *out->mutable_assignment() = std::move(*assignment);
            out->set_lease_expires_at_ms(now + config.lease_ttl_ms);
            out->set_next_sync_at_ms(now + config.heartbeat_interval_ms);
            MT_LOG(INFO) << "lease " << out->assignment().lease().job_id()
                         << " attempt " << out->assignment().lease().attempt()
                         << " -> " << req->worker().worker_id();
            return absl::OkStatus();
          }
          const int64_t now = st->Now();
          if (now >= deadline || ctx->IsCancelled() || context_->draining())
            break;
          // Wake on new work, or every second (backoffs expire silently).
          st->WaitForWork(std::min(deadline, now + 1000));
        }
        out->mutable_idle();
        // Call again soon; jitter spreads the herd.
        out->set_next_sync_at_ms(st->Now() +
                                 static_cast<int64_t>(rng.Uniform() * 1000));
        return absl::OkStatus();
      });
}

grpc::Status WorkerService::ReportMetrics(grpc::ServerContext* ctx,
                                          const v1::ReportMetricsRequest* req,
                                          v1::ReportMetricsResponse* out) {
  return context_->Handle(
      "ReportMetrics", ctx, Role::kWorker, [&]() -> absl::Status {
        ASSIGN_OR_RETURN(int n, context_->store()->ReportMetrics(*req));
        out->set_accepted(n);
        return absl::OkStatus();
      });
}
grpc::Status WorkerService::CommitCheckpoint(
    grpc::ServerContext* ctx, const v1::CommitCheckpointRequest* req,
    v1::CommitCheckpointResponse* out) {
  return context_->Handle(
      "CommitCheckpoint", ctx, Role::kWorker, [&]() -> absl::Status {
        ASSIGN_OR_RETURN(*out, context_->store()->CommitCheckpoint(*req));
        return absl::OkStatus();
      });
}
grpc::Status WorkerService::ReportResult(grpc::ServerContext* ctx,
                                         const v1::ReportResultRequest* req,
                                         v1::ReportResultResponse* out) {
  return context_->Handle(
      "ReportResult", ctx, Role::kWorker, [&]() -> absl::Status {
        ASSIGN_OR_RETURN(*out, context_->store()->ReportResult(*req));
        MT_LOG(INFO) << "result " << req->lease().job_id() << " attempt "
                     << req->lease().attempt() << ": "
                     << v1::ReportResultRequest::Outcome_Name(req->outcome())
                     << " -> " << v1::JobState_Name(out->state())
                     << (out->duplicate() ? " (duplicate)" : "");
        return absl::OkStatus();
      });
}
grpc::Status WorkerService::AppendLogs(grpc::ServerContext* ctx,
                                       const v1::AppendLogsRequest* req,
                                       v1::AppendLogsResponse* out) {
  return context_->Handle(
      "AppendLogs", ctx, Role::kWorker, [&]() -> absl::Status {
        ASSIGN_OR_RETURN(int n, context_->store()->AppendLogs(*req));
        out->set_accepted(n);
        return absl::OkStatus();
      });
}

}  // namespace mtmarl::service

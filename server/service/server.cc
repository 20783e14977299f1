#include "server/service/server.h"

#include <fcntl.h>
#include <sqlite3.h>
#include <sys/file.h>
#include <unistd.h>

#include <cerrno>
#include <chrono>
#include <cstring>
#include <unordered_map>

#include "absl/strings/str_cat.h"
#include "common/file_util.h"
#include "common/logging.h"
#include "common/rng.h"
#include "common/status_macros.h"
#include "grpcpp/ext/proto_server_reflection_plugin.h"
#include "grpcpp/grpcpp.h"
#include "grpcpp/health_check_service_interface.h"
#include "mtmarl/v1/artifacts.grpc.pb.h"
#include "mtmarl/v1/coordinator.grpc.pb.h"
#include "mtmarl/v1/worker.grpc.pb.h"
#include "proto/grpc_status.h"
#include "server/artifacts/blob_store.h"
#include "server/service/auth.h"
#include "server/service/metrics.h"
#include "server/store/store.h"
#include "server/sweep/digest.h"
#include "server/sweep/sweep.h"

namespace mtmarl::service {

namespace {

constexpr const char* kVersion = "0.1.0";
constexpr int64_t kMaxChunkBytes = (1 << 20) + 1024;
constexpr size_t kMaxSpecBytes = 1 << 20;

int64_t SystemNowMs() {
  return std::chrono::duration_cast<std::chrono::milliseconds>(
             std::chrono::system_clock::now().time_since_epoch())
      .count();
}

// Read-only data dir (docs/reliability.md): the RPCs that write, and whose
// refusal is UNAVAILABLE (worker RPCs: a worker treats FAILED_PRECONDITION as
// a lost lease and would drop its work) or FAILED_PRECONDITION (admin RPCs).
bool IsWorkerWriteRpc(absl::string_view m) {
  return m == "Synchronize" || m == "ReportMetrics" ||
         m == "CommitCheckpoint" || m == "ReportResult" || m == "AppendLogs" ||
         m == "Upload";
}
bool IsAdminWriteRpc(absl::string_view m) {
  return m == "Submit" || m == "Cancel" || m == "Pause" || m == "Resume" ||
         m == "Retry" || m == "CollectGarbage";
}

std::string ReadOnlyMessage(const std::string& dir, const std::string& why) {
  return absl::StrCat(
      "the coordinator's data dir ", dir, " is read-only (", why,
      "): it serves reads only; to accept writes make ", dir,
      " writable (remount it read-write / repair the file system, or fix its "
      "permissions) and restart mtcoord");
}

// Why `dir` takes no writes now ("" if it does): creates and removes a probe
// file (access(W_OK) is not enough: ext4 turned read-only by an error still
// reports its mount read-write).
std::string ProbeReadOnly(const std::string& dir) {
  const std::string probe = absl::StrCat(dir, "/.write-probe-", getpid());
  const int fd = open(probe.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0600);
  if (fd >= 0) {
    close(fd);
    unlink(probe.c_str());
    return "";
  }
  const int err = errno;
  if (err == EROFS || err == EACCES || err == EPERM) return strerror(err);
  return "";
}

}  // namespace

// All three gRPC services in one object: they share the store, the blob
// store, the authorizer and the metrics.
class Services final : public v1::Coordinator::Service,
                       public v1::WorkerService::Service,
                       public v1::ArtifactService::Service {
 public:
  Services(const ServerConfig& config, CoordMetrics* metrics)
      : config_(config),
        auth_(config.admin_token, config.worker_token),
        metrics_(metrics),
        started_ms_(SystemNowMs()) {}

  void SetBackends(std::unique_ptr<store::Store> store,
                   std::unique_ptr<artifacts::BlobStore> blobs) {
    store_owned_ = std::move(store);
    blobs_ = std::move(blobs);
    store_.store(store_owned_.get());
  }
  store::Store* store() const { return store_.load(); }
  const Authorizer* authorizer() const { return &auth_; }
  artifacts::BlobStore* blobs() const { return blobs_.get(); }
  void SetDraining() {
    draining_ = true;
    if (auto* s = store()) s->Shutdown();
  }
  // Started on a read-only data dir: `why` (e.g. "Read-only file system").
  void SetReadOnly(const std::string& why) { read_only_why_ = why; }
  // Why the data dir takes no writes ("" if it does): known since start-up,
  // or probed now (the file system may have turned read-only under us).
  std::string ReadOnlyReason() const {
    if (!read_only_why_.empty()) return read_only_why_;
    return ProbeReadOnly(config_.data_dir);
  }

  // Runs `body` with auth, availability, latency metric and status mapping.
  template <typename F>
  grpc::Status Handle(const char* method, grpc::ServerContext* ctx, Role role,
                      F&& body) {
    const auto t0 = std::chrono::steady_clock::now();
    grpc::Status result = auth_.Check(ctx, role);
    if (result.ok()) {
      if (store() == nullptr) {
        result = grpc::Status(
            grpc::StatusCode::UNAVAILABLE,
            "coordinator is starting (migrating its index); retry shortly");
      } else {
        absl::Status s;
        try {
          s = body();
        } catch (const std::exception& e) {
          s = absl::InternalError(
              absl::StrCat(method, ": unexpected exception: ", e.what()));
        }
        result = ToGrpcStatus(s);
      }
    }
    if (result.error_code() == grpc::StatusCode::INTERNAL) {
      result = ExplainReadOnly(method, result);
    }
    const double secs =
        std::chrono::duration<double>(std::chrono::steady_clock::now() - t0)
            .count();
    if (metrics_) metrics_->ObserveRpc(method, result.error_code(), secs);
    if (!result.ok() &&
        result.error_code() != grpc::StatusCode::FAILED_PRECONDITION &&
        result.error_code() != grpc::StatusCode::NOT_FOUND &&
        result.error_code() != grpc::StatusCode::INVALID_ARGUMENT) {
      MT_LOG(WARNING) << method << " from " << ctx->peer() << ": "
                      << result.error_message().substr(0, 300);
    }
    return result;
  }

  // A write RPC that failed inside SQLite or the blob store because the data
  // dir is read-only (no row or blob was written: SQLite refuses the first
  // write of the transaction, which rolls back) gets the read-only refusal.
  grpc::Status ExplainReadOnly(const char* method, const grpc::Status& failed) {
    const bool worker = IsWorkerWriteRpc(method);
    if (!worker && !IsAdminWriteRpc(method)) return failed;
    const std::string why = ReadOnlyReason();
    if (why.empty()) return failed;
    return grpc::Status(
        worker ? grpc::StatusCode::UNAVAILABLE
               : grpc::StatusCode::FAILED_PRECONDITION,
        absl::StrCat(method,
                     " refused: ", ReadOnlyMessage(config_.data_dir, why),
                     worker ? "; retry later" : "", " [",
                     failed.error_message().substr(0, 200), "]"));
  }

  // ------------------------------------------------------------ Coordinator
  grpc::Status GetServerInfo(grpc::ServerContext* ctx,
                             const v1::GetServerInfoRequest*,
                             v1::ServerInfo* out) override {
    return Handle("GetServerInfo", ctx, Role::kWorker, [&] {
      out->set_version(kVersion);
      out->set_api_version("mtmarl.v1");
      out->set_uptime_seconds((SystemNowMs() - started_ms_) / 1000);
      out->set_heartbeat_interval_ms(config_.heartbeat_interval_ms);
      out->set_lease_ttl_ms(config_.lease_ttl_ms);
      out->set_max_message_bytes(config_.max_message_bytes);
      out->set_schema_version(store()->schema_version());
      return absl::OkStatus();
    });
  }

  grpc::Status Submit(grpc::ServerContext* ctx, const v1::SubmitRequest* req,
                      v1::SubmitResponse* out) override {
    return Handle("Submit", ctx, Role::kAdmin, [&]() -> absl::Status {
      if (req->spec_yaml().size() > kMaxSpecBytes) {
        return absl::InvalidArgumentError(
            absl::StrCat("sweep file is ", req->spec_yaml().size(),
                         " bytes; the limit is ", kMaxSpecBytes));
      }
      if (!req->request_id().empty() && !req->dry_run()) {
        ASSIGN_OR_RETURN(auto prior,
                         store()->FindSubmitRequest(req->request_id()));
        if (prior) {
          *out = *prior;
          return absl::OkStatus();
        }
      }
      const sweep::TaskCatalog* catalog = config_.catalog;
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
      ASSIGN_OR_RETURN(*out,
                       store()->Submit(sw, req->spec_yaml(), req->request_id(),
                                       req->extend(), req->max_listed()));
      MT_LOG(INFO) << "submit " << sw.name << " (" << sw.id
                   << "): " << out->new_cells() << " new cells, "
                   << out->new_jobs() << " new jobs";
      return absl::OkStatus();
    });
  }

  static void FillDryRun(const sweep::ExpandedSweep& sw, int max_listed,
                         v1::SubmitResponse* out) {
    if (max_listed <= 0) max_listed = 1000;
    out->set_sweep_id(sw.id);
    out->set_name(sw.name);
    out->set_dry_run(true);
    out->set_num_cells(static_cast<int32_t>(sw.cells.size()));
    out->set_num_collect_jobs(sw.num_collect);
    out->set_num_train_jobs(sw.num_train);
    out->set_num_eval_jobs(sw.num_eval);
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

  grpc::Status GetSweep(grpc::ServerContext* ctx,
                        const v1::GetSweepRequest* req,
                        v1::Sweep* out) override {
    return Handle("GetSweep", ctx, Role::kWorker, [&]() -> absl::Status {
      ASSIGN_OR_RETURN(*out, store()->GetSweep(req->sweep()));
      return absl::OkStatus();
    });
  }
  grpc::Status ListSweeps(grpc::ServerContext* ctx,
                          const v1::ListSweepsRequest* req,
                          v1::ListSweepsResponse* out) override {
    return Handle("ListSweeps", ctx, Role::kWorker, [&]() -> absl::Status {
      ASSIGN_OR_RETURN(*out, store()->ListSweeps(*req));
      return absl::OkStatus();
    });
  }
  grpc::Status ListJobs(grpc::ServerContext* ctx,
                        const v1::ListJobsRequest* req,
                        v1::ListJobsResponse* out) override {
    return Handle("ListJobs", ctx, Role::kWorker, [&]() -> absl::Status {
      ASSIGN_OR_RETURN(*out, store()->ListJobs(*req));
      return absl::OkStatus();
    });
  }
  grpc::Status GetJob(grpc::ServerContext* ctx, const v1::GetJobRequest* req,
                      v1::JobDetail* out) override {
    return Handle("GetJob", ctx, Role::kWorker, [&]() -> absl::Status {
      ASSIGN_OR_RETURN(*out, store()->GetJob(req->job_id()));
      return absl::OkStatus();
    });
  }
  grpc::Status Cancel(grpc::ServerContext* ctx, const v1::ControlRequest* req,
                      v1::ControlResponse* out) override {
    return Handle("Cancel", ctx, Role::kAdmin, [&]() -> absl::Status {
      ASSIGN_OR_RETURN(*out, store()->Cancel(*req));
      return absl::OkStatus();
    });
  }
  grpc::Status Pause(grpc::ServerContext* ctx, const v1::ControlRequest* req,
                     v1::ControlResponse* out) override {
    return Handle("Pause", ctx, Role::kAdmin, [&]() -> absl::Status {
      ASSIGN_OR_RETURN(*out, store()->SetPaused(*req, true));
      return absl::OkStatus();
    });
  }
  grpc::Status Resume(grpc::ServerContext* ctx, const v1::ControlRequest* req,
                      v1::ControlResponse* out) override {
    return Handle("Resume", ctx, Role::kAdmin, [&]() -> absl::Status {
      ASSIGN_OR_RETURN(*out, store()->SetPaused(*req, false));
      return absl::OkStatus();
    });
  }
  grpc::Status Retry(grpc::ServerContext* ctx, const v1::RetryRequest* req,
                     v1::ControlResponse* out) override {
    return Handle("Retry", ctx, Role::kAdmin, [&]() -> absl::Status {
      ASSIGN_OR_RETURN(*out, store()->Retry(*req));
      return absl::OkStatus();
    });
  }
  grpc::Status QueryResults(grpc::ServerContext* ctx,
                            const v1::QueryResultsRequest* req,
                            v1::QueryResultsResponse* out) override {
    return Handle("QueryResults", ctx, Role::kWorker, [&]() -> absl::Status {
      ASSIGN_OR_RETURN(*out, store()->QueryResults(*req));
      return absl::OkStatus();
    });
  }
  grpc::Status GetJobLogs(grpc::ServerContext* ctx,
                          const v1::GetJobLogsRequest* req,
                          v1::GetJobLogsResponse* out) override {
    return Handle("GetJobLogs", ctx, Role::kWorker, [&]() -> absl::Status {
      ASSIGN_OR_RETURN(*out, store()->GetJobLogs(*req));
      return absl::OkStatus();
    });
  }
  grpc::Status GetJobMetrics(grpc::ServerContext* ctx,
                             const v1::GetJobMetricsRequest* req,
                             v1::GetJobMetricsResponse* out) override {
    return Handle("GetJobMetrics", ctx, Role::kWorker, [&]() -> absl::Status {
      ASSIGN_OR_RETURN(*out, store()->GetJobMetrics(*req));
      return absl::OkStatus();
    });
  }
  grpc::Status ListWorkers(grpc::ServerContext* ctx,
                           const v1::ListWorkersRequest* req,
                           v1::ListWorkersResponse* out) override {
    return Handle("ListWorkers", ctx, Role::kWorker, [&]() -> absl::Status {
      ASSIGN_OR_RETURN(*out, store()->ListWorkers(*req));
      return absl::OkStatus();
    });
  }
  grpc::Status ListCheckpoints(grpc::ServerContext* ctx,
                               const v1::ListCheckpointsRequest* req,
                               v1::ListCheckpointsResponse* out) override {
    return Handle("ListCheckpoints", ctx, Role::kWorker, [&]() -> absl::Status {
      ASSIGN_OR_RETURN(*out, store()->ListCheckpoints(req->job_id()));
      return absl::OkStatus();
    });
  }
  grpc::Status CollectGarbage(grpc::ServerContext* ctx,
                              const v1::CollectGarbageRequest* req,
                              v1::CollectGarbageResponse* out) override {
    return Handle("CollectGarbage", ctx, Role::kAdmin, [&]() -> absl::Status {
      return RunGc(0, out, req->dry_run());
    });
  }

  // Two-phase GC: mark in the index, delete blobs, forget rows.
  absl::Status RunGc(int64_t min_age_ms, v1::CollectGarbageResponse* out,
                     bool dry_run = false) {
    int checkpoints = 0;
    ASSIGN_OR_RETURN(auto digests,
                     store()->MarkGarbage(min_age_ms, &checkpoints, dry_run));
    int blobs = 0;
    int64_t bytes = 0;
    for (const auto& d : digests) {
      auto size = blobs_->Size(d);
      if (dry_run) {
        ++blobs;
        if (size.ok()) bytes += *size;
        continue;
      }
      absl::Status s = blobs_->Delete(d);
      if (!s.ok()) {
        MT_LOG(WARNING) << "gc: deleting " << d << ": " << s << " (will retry)";
        continue;
      }
      RETURN_IF_ERROR(store()->ForgetArtifact(d));
      ++blobs;
      if (size.ok()) bytes += *size;
    }
    if (out) {
      out->set_checkpoints_deleted(checkpoints);
      out->set_blobs_deleted(blobs);
      out->set_bytes_freed(bytes);
    }
    if (!dry_run && (blobs > 0 || checkpoints > 0)) {
      MT_LOG(INFO) << "gc: " << checkpoints << " checkpoint(s) retired, "
                   << blobs << " blob(s) deleted, " << bytes << " bytes freed";
    }
    return absl::OkStatus();
  }

  // Whether `worker` is a new process under a known worker_id (its
  // instance_id changed since the last call of this coordinator process).
  // Kept in memory: after a coordinator restart the first call of each
  // worker only records its instance.
  bool Restarted(const v1::WorkerInfo& worker) {
    if (worker.instance_id().empty() || worker.worker_id().empty())
      return false;
    std::lock_guard<std::mutex> lock(touch_mu_);
    std::string& known = instances_[worker.worker_id()];
    const bool restarted = !known.empty() && known != worker.instance_id();
    known = worker.instance_id();
    return restarted;
  }

  // Worker rows are refreshed at most every min(1 s, TTL/4) per worker (the
  // heartbeat itself is the lease's write), which halves the writes per beat.
  bool ShouldTouch(const std::string& worker_id, bool draining, int64_t now) {
    const int64_t every = std::min<int64_t>(1000, config_.lease_ttl_ms / 4);
    std::lock_guard<std::mutex> lock(touch_mu_);
    auto& entry = last_touch_[worker_id];
    if (entry.first != 0 && now - entry.first < every &&
        entry.second == draining)
      return false;
    entry = {now, draining};
    return true;
  }

  // ------------------------------------------------------------ WorkerService
  grpc::Status Synchronize(grpc::ServerContext* ctx,
                           const v1::SynchronizeRequest* req,
                           v1::SynchronizeResponse* out) override {
    return Handle("Synchronize", ctx, Role::kWorker, [&]() -> absl::Status {
      store::Store* st = store();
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
      if (ShouldTouch(req->worker().worker_id(), req->draining(), st->Now()) ||
          req->worker().worker_id().empty()) {
        RETURN_IF_ERROR(st->TouchWorker(req->worker(), req->draining()));
      }
      if (req->has_lease() && !req->lease().job_id().empty()) {
        ASSIGN_OR_RETURN(v1::JobState state,
                         st->Heartbeat(req->lease(), req->progress()));
        const int64_t now = st->Now();
        out->set_lease_expires_at_ms(now + config_.lease_ttl_ms);
        out->set_next_sync_at_ms(now + config_.heartbeat_interval_ms);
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
      if (req->draining() || draining_) {
        out->mutable_idle();
        out->set_next_sync_at_ms(st->Now() + config_.heartbeat_interval_ms);
        return absl::OkStatus();
      }
      thread_local Rng rng(
          static_cast<uint64_t>(SystemNowMs()),
          std::hash<std::thread::id>()(std::this_thread::get_id()));
      const int64_t hold =
          std::min<int64_t>(req->max_wait_ms(), config_.long_poll_ms) *
          (0.8 + 0.4 * rng.Uniform());
      const int64_t deadline = st->Now() + std::max<int64_t>(0, hold);
      while (true) {
        ASSIGN_OR_RETURN(auto assignment, st->Claim(req->worker()));
        if (assignment) {
          const int64_t now = st->Now();
          *out->mutable_assignment() = std::move(*assignment);
          out->set_lease_expires_at_ms(now + config_.lease_ttl_ms);
          out->set_next_sync_at_ms(now + config_.heartbeat_interval_ms);
          MT_LOG(INFO) << "lease " << out->assignment().lease().job_id()
                       << " attempt " << out->assignment().lease().attempt()
                       << " -> " << req->worker().worker_id();
          return absl::OkStatus();
        }
        const int64_t now = st->Now();
        if (now >= deadline || ctx->IsCancelled() || draining_) break;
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

  grpc::Status ReportMetrics(grpc::ServerContext* ctx,
                             const v1::ReportMetricsRequest* req,
                             v1::ReportMetricsResponse* out) override {
    return Handle("ReportMetrics", ctx, Role::kWorker, [&]() -> absl::Status {
      ASSIGN_OR_RETURN(int n, store()->ReportMetrics(*req));
      out->set_accepted(n);
      return absl::OkStatus();
    });
  }
  grpc::Status CommitCheckpoint(grpc::ServerContext* ctx,
                                const v1::CommitCheckpointRequest* req,
                                v1::CommitCheckpointResponse* out) override {
    return Handle("CommitCheckpoint", ctx, Role::kWorker,
                  [&]() -> absl::Status {
                    ASSIGN_OR_RETURN(*out, store()->CommitCheckpoint(*req));
                    return absl::OkStatus();
                  });
  }
  grpc::Status ReportResult(grpc::ServerContext* ctx,
                            const v1::ReportResultRequest* req,
                            v1::ReportResultResponse* out) override {
    return Handle("ReportResult", ctx, Role::kWorker, [&]() -> absl::Status {
      ASSIGN_OR_RETURN(*out, store()->ReportResult(*req));
      MT_LOG(INFO) << "result " << req->lease().job_id() << " attempt "
                   << req->lease().attempt() << ": "
                   << v1::ReportResultRequest::Outcome_Name(req->outcome())
                   << " -> " << v1::JobState_Name(out->state())
                   << (out->duplicate() ? " (duplicate)" : "");
      return absl::OkStatus();
    });
  }
  grpc::Status AppendLogs(grpc::ServerContext* ctx,
                          const v1::AppendLogsRequest* req,
                          v1::AppendLogsResponse* out) override {
    return Handle("AppendLogs", ctx, Role::kWorker, [&]() -> absl::Status {
      ASSIGN_OR_RETURN(int n, store()->AppendLogs(*req));
      out->set_accepted(n);
      return absl::OkStatus();
    });
  }

  // ------------------------------------------------------------
  // ArtifactService
  grpc::Status Upload(grpc::ServerContext* ctx,
                      grpc::ServerReader<v1::UploadChunk>* reader,
                      v1::UploadResponse* out) override {
    return Handle("Upload", ctx, Role::kWorker, [&]() -> absl::Status {
      v1::UploadChunk chunk;
      if (!reader->Read(&chunk))
        return absl::InvalidArgumentError("empty upload stream");
      const std::string digest = chunk.digest();
      if (!sweep::IsValidDigest(digest)) {
        return absl::InvalidArgumentError(
            absl::StrCat("invalid digest '", digest,
                         "': expected sha256:<64 lower-case hex>"));
      }
      out->set_digest(digest);
      // Already stored: nothing to transfer (content addressing).
      if (auto size = blobs_->Size(digest); size.ok()) {
        RETURN_IF_ERROR(store()->RecordArtifact(digest, *size, chunk.kind(),
                                                chunk.job_id()));
        while (reader->Read(&chunk)) {
        }
        out->set_committed_size(*size);
        out->set_complete(true);
        return absl::OkStatus();
      }
      RETURN_IF_ERROR(blobs_->BeginUpload(digest));
      struct Release {
        artifacts::BlobStore* b;
        std::string d;
        ~Release() { b->EndUpload(d); }
      } release{blobs_.get(), digest};
      const int64_t total = chunk.total_size();
      const std::string kind = chunk.kind();
      const std::string job = chunk.job_id();
      if (total < 0)
        return absl::InvalidArgumentError("total_size must be >= 0");
      while (true) {
        if (chunk.digest() != digest) {
          return absl::InvalidArgumentError(
              "all chunks of an upload must carry the same digest");
        }
        if (static_cast<int64_t>(chunk.data().size()) > kMaxChunkBytes) {
          return absl::InvalidArgumentError(
              absl::StrCat("chunk of ", chunk.data().size(),
                           " bytes; send at most 1 MiB per message"));
        }
        if (chunk.write_offset() + static_cast<int64_t>(chunk.data().size()) >
            total) {
          return absl::OutOfRangeError(absl::StrCat(
              "chunk at ", chunk.write_offset(), " + ", chunk.data().size(),
              " bytes exceeds total_size ", total));
        }
        if (!chunk.data().empty()) {
          RETURN_IF_ERROR(
              blobs_->Append(digest, chunk.write_offset(), chunk.data()));
        }
        if (chunk.finish()) {
          RETURN_IF_ERROR(blobs_->Finish(digest, total));
          RETURN_IF_ERROR(store()->RecordArtifact(digest, total, kind, job));
          out->set_committed_size(total);
          out->set_complete(true);
          return absl::OkStatus();
        }
        if (!reader->Read(&chunk)) break;
      }
      // Stream ended without finish: keep the partial data for a resume.
      ASSIGN_OR_RETURN(int64_t have, blobs_->PartialSize(digest));
      out->set_committed_size(have);
      out->set_complete(false);
      return absl::OkStatus();
    });
  }

  grpc::Status QueryUpload(grpc::ServerContext* ctx,
                           const v1::QueryUploadRequest* req,
                           v1::QueryUploadResponse* out) override {
    return Handle("QueryUpload", ctx, Role::kWorker, [&]() -> absl::Status {
      if (auto size = blobs_->Size(req->digest()); size.ok()) {
        out->set_committed_size(*size);
        out->set_complete(true);
        return absl::OkStatus();
      }
      ASSIGN_OR_RETURN(int64_t have, blobs_->PartialSize(req->digest()));
      out->set_committed_size(have);
      return absl::OkStatus();
    });
  }

  grpc::Status Download(
      grpc::ServerContext* ctx, const v1::DownloadRequest* req,
      grpc::ServerWriter<v1::DownloadChunk>* writer) override {
    return Handle("Download", ctx, Role::kWorker, [&]() -> absl::Status {
      ASSIGN_OR_RETURN(int64_t size, blobs_->Size(req->digest()));
      if (req->read_offset() < 0 || req->read_offset() > size) {
        return absl::OutOfRangeError(
            absl::StrCat("read_offset ", req->read_offset(),
                         " outside the blob (", size, " bytes)"));
      }
      int64_t end = req->read_limit() > 0
                        ? std::min(size, req->read_offset() + req->read_limit())
                        : size;
      int64_t offset = req->read_offset();
      bool first = true;
      std::string buf;
      do {
        const int64_t n = std::min<int64_t>(1 << 20, end - offset);
        RETURN_IF_ERROR(blobs_->Read(req->digest(), offset, n, &buf));
        v1::DownloadChunk chunk;
        chunk.set_offset(offset);
        chunk.set_data(buf);
        if (first) chunk.set_total_size(size);
        first = false;
        if (!writer->Write(chunk))
          return absl::CancelledError("client went away");
        offset += static_cast<int64_t>(buf.size());
        if (buf.empty()) break;
      } while (offset < end);
      return absl::OkStatus();
    });
  }

  grpc::Status StatArtifact(grpc::ServerContext* ctx,
                            const v1::StatArtifactRequest* req,
                            v1::StatArtifactResponse* out) override {
    return Handle("StatArtifact", ctx, Role::kWorker, [&]() -> absl::Status {
      ASSIGN_OR_RETURN(*out, store()->StatArtifact(req->digest()));
      return absl::OkStatus();
    });
  }

 private:
  ServerConfig config_;
  Authorizer auth_;
  CoordMetrics* metrics_;
  const int64_t started_ms_;
  std::unique_ptr<store::Store> store_owned_;
  std::atomic<store::Store*> store_{nullptr};
  std::unique_ptr<artifacts::BlobStore> blobs_;
  std::atomic<bool> draining_{false};
  std::string read_only_why_;  // set before serving, then constant
  std::mutex touch_mu_;
  std::unordered_map<std::string, std::pair<int64_t, bool>> last_touch_;
  std::unordered_map<std::string, std::string> instances_;  // by worker_id
};

// ---------------------------------------------------------------- server

absl::StatusOr<std::unique_ptr<CoordServer>> CoordServer::Start(
    const ServerConfig& config) {
  if (config.data_dir.empty()) {
    return absl::InvalidArgumentError(
        "--data-dir is required (where the index and blobs live)");
  }
  if (config.lease_ttl_ms < 2 * config.heartbeat_interval_ms) {
    return absl::InvalidArgumentError(
        absl::StrCat("lease TTL (", config.lease_ttl_ms,
                     " ms) must be at least twice the heartbeat interval (",
                     config.heartbeat_interval_ms,
                     " ms); 6x is recommended (the defaults)"));
  }
  const bool tls =
      !config.tls_cert_file.empty() || !config.tls_key_file.empty();
  const bool loopback = IsLoopbackAddress(config.listen);
  if (!loopback && config.admin_token.empty()) {
    return absl::FailedPreconditionError(absl::StrCat(
        "refusing to listen on ", config.listen,
        " (beyond loopback) without a bearer token: pass --token-file FILE "
        "(e.g. `openssl rand "
        "-hex 32 > FILE; chmod 600 FILE`) or set MTMARL_COORD_TOKEN"));
  }
  if (!loopback && !tls && !config.allow_plaintext) {
    return absl::FailedPreconditionError(
        absl::StrCat("refusing to send tokens in clear text on ", config.listen,
                     ": pass --tls-cert/--tls-key, or --allow-plaintext on a "
                     "trusted network"));
  }
  std::unique_ptr<CoordServer> srv(new CoordServer());
  srv->config_ = config;
  if (!srv->config_.clock) srv->config_.clock = SystemNowMs;
  RETURN_IF_ERROR(MakeDirs(config.data_dir));
  // One owner process per data dir. A read-only data dir is served
  // read-only under a shared lock (a writer's exclusive lock excludes it).
  const std::string lock_path = config.data_dir + "/mtcoord.lock";
  int lock_op = LOCK_EX;
  srv->lock_fd_ = open(lock_path.c_str(), O_RDWR | O_CREAT, 0644);
  if (srv->lock_fd_ < 0 &&
      (errno == EROFS || errno == EACCES || errno == EPERM)) {
    srv->read_only_reason_ = strerror(errno);
    lock_op = LOCK_SH;
    srv->lock_fd_ = open(lock_path.c_str(), O_RDONLY);
    if (srv->lock_fd_ < 0 && errno == ENOENT) {
      // Never served read-write (no lock file): lock the directory itself.
      srv->lock_fd_ = open(config.data_dir.c_str(), O_RDONLY | O_DIRECTORY);
    }
  }
  if (srv->lock_fd_ < 0) {
    return absl::InternalError(
        absl::StrCat("cannot open ", lock_path, ": ", strerror(errno)));
  }
  if (flock(srv->lock_fd_, lock_op | LOCK_NB) != 0) {
    close(srv->lock_fd_);
    srv->lock_fd_ = -1;
    return absl::FailedPreconditionError(
        absl::StrCat("another mtcoord already owns ", config.data_dir, " (",
                     lock_path, " is locked); one coordinator per data dir"));
  }
  srv->metrics_ = std::make_unique<CoordMetrics>();
  RETURN_IF_ERROR(srv->metrics_->Expose(config.metrics_listen));
  srv->services_ =
      std::make_unique<Services>(srv->config_, srv->metrics_.get());
  if (srv->read_only()) {
    MT_LOG(WARNING) << ReadOnlyMessage(config.data_dir, srv->read_only_reason_);
    srv->services_->SetReadOnly(srv->read_only_reason_);
  }

  grpc::EnableDefaultHealthCheckService(true);
  grpc::reflection::InitProtoReflectionServerBuilderPlugin();
  grpc::ServerBuilder builder;
  std::shared_ptr<grpc::ServerCredentials> creds;
  if (tls) {
    grpc::SslServerCredentialsOptions opts;
    auto cert = ReadFile(config.tls_cert_file);
    if (!cert.ok()) return Annotate(cert.status(), "--tls-cert");
    auto key = ReadFile(config.tls_key_file);
    if (!key.ok()) return Annotate(key.status(), "--tls-key");
    opts.pem_key_cert_pairs.push_back({*key, *cert});
    if (!config.tls_client_ca_file.empty()) {
      auto ca = ReadFile(config.tls_client_ca_file);
      if (!ca.ok()) return Annotate(ca.status(), "--tls-client-ca");
      opts.pem_root_certs = *ca;
      opts.client_certificate_request =
          config.require_client_cert
              ? GRPC_SSL_REQUEST_AND_REQUIRE_CLIENT_CERTIFICATE_AND_VERIFY
              : GRPC_SSL_REQUEST_CLIENT_CERTIFICATE_AND_VERIFY;
    } else if (config.require_client_cert) {
      return absl::InvalidArgumentError(
          "--require-client-cert needs --tls-client-ca");
    }
    creds = grpc::SslServerCredentials(opts);
  } else {
    creds = grpc::InsecureServerCredentials();
  }
  builder.AddListeningPort(config.listen, creds, &srv->port_);
  builder.SetMaxReceiveMessageSize(config.max_message_bytes);
  builder.SetMaxSendMessageSize(std::max(config.max_message_bytes, 64 << 20));
  // Tolerate worker keepalive pings down to 1 minute without GOAWAY.
  builder.AddChannelArgument(
      GRPC_ARG_HTTP2_MIN_RECV_PING_INTERVAL_WITHOUT_DATA_MS, 60000);
  builder.AddChannelArgument(GRPC_ARG_KEEPALIVE_PERMIT_WITHOUT_CALLS, 1);
  ConfigureServerThreads(config, &builder);
  if (!config.admin_token.empty()) {
    // Reflection behind the token too (health stays open).
    std::vector<
        std::unique_ptr<grpc::experimental::ServerInterceptorFactoryInterface>>
        interceptors;
    interceptors.push_back(
        MakeReflectionAuthInterceptorFactory(srv->services_->authorizer()));
    builder.experimental().SetInterceptorCreators(std::move(interceptors));
  }
  builder.RegisterService(
      static_cast<v1::Coordinator::Service*>(srv->services_.get()));
  builder.RegisterService(
      static_cast<v1::WorkerService::Service*>(srv->services_.get()));
  builder.RegisterService(
      static_cast<v1::ArtifactService::Service*>(srv->services_.get()));
  srv->server_ = builder.BuildAndStart();
  if (!srv->server_ || srv->port_ == 0) {
    return absl::UnavailableError(absl::StrCat(
        "cannot listen on ", config.listen, " (address in use or invalid)"));
  }
  auto* health = srv->server_->GetHealthCheckService();
  health->SetServingStatus(false);
  MT_LOG(INFO) << "mtcoord " << kVersion << " listening on " << srv->address()
               << (tls ? " (TLS)" : "")
               << (config.admin_token.empty() ? " (auth off)" : "")
               << "; migrating the index";

  store::StoreConfig sc;
  sc.db_path = config.data_dir + "/index.db";
  sc.read_only = srv->read_only();
  sc.synchronous = config.synchronous;
  sc.read_connections = config.read_connections;
  sc.heartbeat_interval_ms = config.heartbeat_interval_ms;
  sc.lease_ttl_ms = config.lease_ttl_ms;
  sc.backoff_base_ms = config.backoff_base_ms;
  sc.backoff_max_ms = config.backoff_max_ms;
  sc.clock = srv->config_.clock;
  sc.group_commit = config.group_commit;
  auto store = store::Store::Open(sc);
  if (!store.ok()) {
    srv->server_->Shutdown();
    return Annotate(store.status(), "opening the index");
  }
  auto blobs = artifacts::LocalBlobStore::Open(config.data_dir);
  if (!blobs.ok()) {
    srv->server_->Shutdown();
    return blobs.status();
  }
  srv->services_->SetBackends(std::move(*store), std::move(*blobs));
  srv->timer_ = std::thread([s = srv.get()] { s->TimerLoop(); });
  health->SetServingStatus(true);
  MT_LOG(INFO) << "serving" << (srv->read_only() ? " READ-ONLY" : "")
               << " (schema v" << srv->store()->schema_version()
               << ", heartbeat " << config.heartbeat_interval_ms
               << " ms, lease TTL " << config.lease_ttl_ms << " ms)";
  return srv;
}

CoordServer::~CoordServer() {
  Shutdown();
  if (lock_fd_ >= 0) close(lock_fd_);
}

std::string CoordServer::address() const {
  std::string host = config_.listen.substr(0, config_.listen.rfind(':'));
  return absl::StrCat(host, ":", port_);
}

store::Store* CoordServer::store() const {
  return services_ ? services_->store() : nullptr;
}

absl::Status CoordServer::ReapOnce() {
  store::Store* st = store();
  if (!st) return absl::UnavailableError("not started");
  if (!read_only()) {  // read-only: leases cannot be reaped, nor GC run
    ASSIGN_OR_RETURN(int n, st->ReapExpired());
    metrics_->AddLeasesExpired(n);
  }
  ASSIGN_OR_RETURN(auto stats, st->Stats());
  metrics_->SetJobs(stats.jobs_by_state);
  metrics_->SetQueueDepth(stats.queued_by_queue);
  metrics_->SetWorkersAlive(stats.workers_alive);
  return absl::OkStatus();
}

void CoordServer::TimerLoop() {
  int64_t next_gc = SystemNowMs() + config_.gc_interval_ms;
  bool told_read_only = false;
  std::unique_lock<std::mutex> lock(mu_);
  while (!stopping_) {
    lock.unlock();
    absl::Status s = ReapOnce();
    if (!s.ok()) {
      // A file system that turned read-only: say so once, not every pass.
      const std::string why = services_->ReadOnlyReason();
      if (why.empty()) {
        MT_LOG(ERROR) << "reaper: " << s;
      } else if (!told_read_only) {
        MT_LOG(ERROR) << "reaper: " << s << ": "
                      << ReadOnlyMessage(config_.data_dir, why);
      }
      told_read_only = !why.empty();
    }
    if (!read_only() && SystemNowMs() >= next_gc) {
      s = services_->RunGc(config_.gc_min_age_ms, nullptr);
      if (!s.ok()) MT_LOG(ERROR) << "gc: " << s;
      next_gc = SystemNowMs() + config_.gc_interval_ms;
    }
    lock.lock();
    cv_.wait_for(lock, std::chrono::milliseconds(config_.reaper_interval_ms),
                 [&] { return stopping_; });
  }
}

void CoordServer::Shutdown() {
  std::call_once(shutdown_once_, [&] {
    if (!server_) return;
    MT_LOG(INFO) << "draining: NOT_SERVING, finishing in-flight RPCs";
    server_->GetHealthCheckService()->SetServingStatus(false);
    services_->SetDraining();
    server_->Shutdown(std::chrono::system_clock::now() +
                      std::chrono::seconds(5));
    {
      std::lock_guard<std::mutex> lock(mu_);
      stopping_ = true;
    }
    cv_.notify_all();
    if (timer_.joinable()) timer_.join();
    server_->Wait();
    {
      std::lock_guard<std::mutex> lock(mu_);
      stopped_ = true;
    }
    cv_.notify_all();
    MT_LOG(INFO) << "stopped";
  });
}

void CoordServer::Wait() {
  std::unique_lock<std::mutex> lock(mu_);
  cv_.wait(lock, [&] { return stopped_; });
}

void ConfigureServerThreads(const ServerConfig& config,
                            grpc::ServerBuilder* builder) {
  builder->SetSyncServerOption(grpc::ServerBuilder::SyncServerOption::NUM_CQS,
                               1);
  builder->SetSyncServerOption(
      grpc::ServerBuilder::SyncServerOption::MIN_POLLERS,
      std::max(1, config.min_pollers));
  builder->SetSyncServerOption(
      grpc::ServerBuilder::SyncServerOption::MAX_POLLERS,
      std::max(std::max(1, config.min_pollers), config.max_pollers));
}

absl::Status BackupIndex(const std::string& data_dir,
                         const std::string& out_path) {
  const std::string src = data_dir + "/index.db";
  if (access(src.c_str(), R_OK) != 0) {
    return absl::NotFoundError(absl::StrCat("no index at ", src));
  }
  if (access(out_path.c_str(), F_OK) == 0) {
    return absl::AlreadyExistsError(
        absl::StrCat(out_path, " exists; choose a new file"));
  }
  sqlite3* from = nullptr;
  sqlite3* to = nullptr;
  const std::string tmp = out_path + ".partial";
  auto fail = [&](const std::string& what, sqlite3* db) {
    std::string msg = absl::StrCat(what, ": ", db ? sqlite3_errmsg(db) : "?");
    if (from) sqlite3_close_v2(from);
    if (to) sqlite3_close_v2(to);
    unlink(tmp.c_str());
    return absl::InternalError(msg);
  };
  if (sqlite3_open_v2(src.c_str(), &from, SQLITE_OPEN_READONLY, nullptr) !=
      SQLITE_OK) {
    return fail("opening " + src, from);
  }
  sqlite3_busy_timeout(from, 5000);
  unlink(tmp.c_str());
  if (sqlite3_open_v2(tmp.c_str(), &to,
                      SQLITE_OPEN_READWRITE | SQLITE_OPEN_CREATE,
                      nullptr) != SQLITE_OK) {
    return fail("creating " + tmp, to);
  }
  sqlite3_backup* b = sqlite3_backup_init(to, "main", from, "main");
  if (!b) return fail("backup init", to);
  int rc;
  while ((rc = sqlite3_backup_step(b, 512)) == SQLITE_OK || rc == SQLITE_BUSY ||
         rc == SQLITE_LOCKED) {
    if (rc != SQLITE_OK) sqlite3_sleep(10);
  }
  sqlite3_backup_finish(b);
  if (rc != SQLITE_DONE) return fail("backup step", to);
  sqlite3_close_v2(from);
  from = nullptr;
  sqlite3_close_v2(to);
  to = nullptr;
  if (rename(tmp.c_str(), out_path.c_str()) != 0) {
    return absl::InternalError(
        absl::StrCat("renaming ", tmp, ": ", strerror(errno)));
  }
  return absl::OkStatus();
}

}  // namespace mtmarl::service

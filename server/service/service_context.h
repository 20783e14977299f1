// File: server/service/service_context.h
//
// ServiceContext: what the three gRPC services (coordinator_service.h,
// worker_service.h, artifact_service.h) share, held once by CoordServer and
// passed to each by pointer: the configuration, the authorizer, the metrics,
// the store and the blob store (owned here, installed once the index is
// open), the draining and read-only flags, and Handle(), the wrapper every
// RPC runs in (auth, availability, status mapping, read-only refusal,
// latency metric, warning log).
//
// Thread-safe: SetReadOnly() is called before serving and SetBackends() once;
// everything else may be called from any RPC thread.
#ifndef MTMARL_SERVER_SERVICE_SERVICE_CONTEXT_H_
#define MTMARL_SERVER_SERVICE_SERVICE_CONTEXT_H_

#include <atomic>
#include <chrono>
#include <cstdint>
#include <exception>
#include <memory>
#include <string>

#include "absl/status/status.h"
#include "absl/strings/str_cat.h"
#include "grpcpp/server_context.h"
#include "grpcpp/support/status.h"
#include "proto/grpc_status.h"
#include "server/service/auth.h"
#include "server/service/server_config.h"

namespace mtmarl::artifacts {
class BlobStore;
}
namespace mtmarl::store {
class Store;
}

namespace mtmarl::service {

class CoordMetrics;

// The coordinator's version (GetServerInfo, the start-up log line).
inline constexpr const char* kVersion = "0.1.0";

int64_t SystemNowMs();
// The refusal text for a read-only data dir `dir` (`why`: e.g. strerror).
std::string ReadOnlyMessage(const std::string& dir, const std::string& why);

class ServiceContext {
 public:
  // `metrics` (may be null) must outlive the context.
  ServiceContext(const ServerConfig& config, CoordMetrics* metrics);
  ~ServiceContext();
  ServiceContext(const ServiceContext&) = delete;
  ServiceContext& operator=(const ServiceContext&) = delete;

  const ServerConfig& config() const { return config_; }
  const Authorizer* authorizer() const { return &auth_; }
  // Unix ms at construction (uptime).
  int64_t started_ms() const { return started_ms_; }
  // Null until SetBackends(): RPCs answer UNAVAILABLE meanwhile.
  store::Store* store() const { return store_.load(); }
  artifacts::BlobStore* blobs() const { return blobs_.get(); }
  void SetBackends(std::unique_ptr<store::Store> store,
                   std::unique_ptr<artifacts::BlobStore> blobs);

  // Shutdown began: idle Synchronize calls return at once; long-polls wake.
  void SetDraining();
  bool draining() const { return draining_; }
  // Started on a read-only data dir: `why` (e.g. "Read-only file system").
  void SetReadOnly(const std::string& why) { read_only_why_ = why; }
  // Why the data dir takes no writes ("" if it does): known since start-up,
  // or probed now (the file system may have turned read-only under us).
  std::string ReadOnlyReason() const;

  // Runs `body` (returning absl::Status) as RPC `method`: checks the caller's
  // token for `role`, answers UNAVAILABLE while the index is being opened,
  // turns an exception into INTERNAL, maps the status, and records it.
  template <typename F>
  grpc::Status Handle(const char* method, grpc::ServerContext* ctx, Role role,
                      F&& body) {
    const auto t0 = std::chrono::steady_clock::now();
    grpc::Status result = Admit(ctx, role);
    if (result.ok()) {
      absl::Status s;
      try {
        s = body();
      } catch (const std::exception& e) {
        s = absl::InternalError(
            absl::StrCat(method, ": unexpected exception: ", e.what()));
      }
      result = ToGrpcStatus(s);
    }
    return Finish(method, ctx, t0, std::move(result));
  }

 private:
  // The token check, then availability.
  grpc::Status Admit(grpc::ServerContext* ctx, Role role) const;
  // The read-only refusal, the latency metric and the warning log.
  grpc::Status Finish(const char* method, grpc::ServerContext* ctx,
                      std::chrono::steady_clock::time_point t0,
                      grpc::Status result);
  // A write RPC that failed inside SQLite or the blob store because the data
  // dir is read-only (no row or blob was written: SQLite refuses the first
  // write of the transaction, which rolls back) gets the read-only refusal.
  grpc::Status ExplainReadOnly(const char* method,
                               const grpc::Status& failed) const;

  const ServerConfig config_;
  const Authorizer auth_;
  CoordMetrics* const metrics_;
  const int64_t started_ms_;
  std::unique_ptr<store::Store> store_owned_;
  std::atomic<store::Store*> store_{nullptr};
  std::unique_ptr<artifacts::BlobStore> blobs_;
  std::atomic<bool> draining_{false};
  std::string read_only_why_;  // set before serving, then constant
};

}  // namespace mtmarl::service

#endif  // MTMARL_SERVER_SERVICE_SERVICE_CONTEXT_H_

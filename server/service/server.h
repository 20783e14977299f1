// File: server/service/server.h
//
// CoordServer: the running coordinator (mtcoord). Owns the gRPC server
// (Coordinator, WorkerService, ArtifactService, grpc.health.v1, reflection),
// the services' shared context (service_context.h: the SQLite Store, the blob
// store), Prometheus metrics, and one timer thread: the lease reaper and the
// artifact GC. The services are one class each (coordinator_service.h,
// worker_service.h, artifact_service.h); this file builds and starts the
// grpc::Server and wires them. Start order: lock the data dir, bind
// with health NOT_SERVING (RPCs answer UNAVAILABLE), migrate/open the index,
// then SERVING. Shutdown: NOT_SERVING, wake long-polls, drain in-flight RPCs.
// A read-only data dir (docs/reliability.md "Disk full and read-only data
// dir") is served read-only: reads answer, write RPCs are refused (admin:
// FAILED_PRECONDITION, worker: UNAVAILABLE, so workers keep their work and
// retry) with a message naming the data dir and the fix; the same refusal once
// the file system turns read-only under a running coordinator.
//
// Thread-safe; Shutdown() may be called from any thread (e.g. a signal
// watcher) once.
#ifndef MTMARL_SERVER_SERVICE_SERVER_H_
#define MTMARL_SERVER_SERVICE_SERVER_H_

#include <atomic>
#include <condition_variable>
#include <cstdint>
#include <functional>
#include <memory>
#include <mutex>
#include <string>
#include <thread>

#include "absl/status/statusor.h"
#include "server/service/server_config.h"

namespace grpc {
class Server;
class ServerBuilder;
}  // namespace grpc

namespace mtmarl::store {
class Store;
}

namespace mtmarl::service {

class ArtifactService;
class CoordMetrics;
class CoordinatorService;
class ServiceContext;
class WorkerService;

class CoordServer {
 public:
  static absl::StatusOr<std::unique_ptr<CoordServer>> Start(
      const ServerConfig& config);
  ~CoordServer();
  CoordServer(const CoordServer&) = delete;
  CoordServer& operator=(const CoordServer&) = delete;

  // The bound gRPC port.
  int port() const { return port_; }
  std::string address() const;
  // Drains and stops (idempotent). Leases stay in the index; after a restart
  // their workers get one TTL of grace to re-attach.
  void Shutdown();
  // Blocks until Shutdown() completed.
  void Wait();
  store::Store* store() const;
  CoordMetrics* metrics() const { return metrics_.get(); }
  // Runs one reaper / GC pass now (tests, CollectGarbage RPC).
  absl::Status ReapOnce();
  // Started on a read-only data dir (see above).
  bool read_only() const { return !read_only_reason_.empty(); }

 private:
  CoordServer() = default;
  void TimerLoop();

  ServerConfig config_;
  int port_ = 0;
  int lock_fd_ = -1;
  // Why the data dir was read-only at start ("" = writable).
  std::string read_only_reason_;
  std::unique_ptr<CoordMetrics> metrics_;
  // What the services share, then one object per gRPC service.
  std::unique_ptr<ServiceContext> context_;
  std::unique_ptr<CoordinatorService> coordinator_;
  std::unique_ptr<WorkerService> worker_;
  std::unique_ptr<ArtifactService> artifacts_;
  std::unique_ptr<grpc::Server> server_;
  std::thread timer_;
  std::mutex mu_;
  std::condition_variable cv_;
  bool stopping_ = false;
  bool stopped_ = false;
  std::once_flag shutdown_once_;
};

// Applies the thread-pool settings of `config` (min/max pollers) to a
// builder; coord_bench uses it so that its raw-gRPC floor server runs with
// the same threads as the coordinator.
void ConfigureServerThreads(const ServerConfig& config,
                            grpc::ServerBuilder* builder);

// Online backup of <data_dir>/index.db into out_path through a read-only
// connection (safe while mtcoord runs).
absl::Status BackupIndex(const std::string& data_dir,
                         const std::string& out_path);

}  // namespace mtmarl::service

#endif  // MTMARL_SERVER_SERVICE_SERVER_H_

// File: server/service/server.h
//
// CoordServer: the running coordinator (mtcoord). Owns the gRPC server
// (Coordinator, WorkerService, ArtifactService, grpc.health.v1, reflection),
// the SQLite Store, the blob store, Prometheus metrics, and two timer threads:
// the lease reaper and the artifact GC. Start order: lock the data dir, bind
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

namespace grpc {
class Server;
class ServerBuilder;
}  // namespace grpc

namespace mtmarl::store {
class Store;
}
namespace mtmarl::sweep {
class TaskCatalog;
}

namespace mtmarl::service {

class CoordMetrics;
class Services;

// Every setting of mtcoord; docs/coordinator.md "Configuration" lists them.
struct ServerConfig {
  // Data directory: index.db (SQLite), blobs/, uploads/, mtcoord.lock.
  std::string data_dir;
  // gRPC listen address; "127.0.0.1:0" picks a free port (see port()).
  std::string listen = "127.0.0.1:7070";
  // Prometheus /metrics listen address; empty = off.
  std::string metrics_listen;
  // Lease timing (docs/coordinator.md, 'Worker protocol').
  int64_t heartbeat_interval_ms = 10000;
  int64_t lease_ttl_ms = 60000;
  // An idle Synchronize is held up to this long (+-20 % jitter) waiting for
  // work.
  int64_t long_poll_ms = 30000;
  // Lease reaper period.
  int64_t reaper_interval_ms = 5000;
  // Retry backoff base * 2^(n-1), capped.
  int64_t backoff_base_ms = 10000;
  int64_t backoff_max_ms = 300000;
  // Artifact GC period and minimum age of an unreferenced blob.
  int64_t gc_interval_ms = 600000;
  int64_t gc_min_age_ms = 3600000;
  // Largest request accepted (gRPC answers RESOURCE_EXHAUSTED above it).
  int max_message_bytes = 16 << 20;
  // SQLite PRAGMA synchronous ("NORMAL" or "FULL").
  std::string synchronous = "NORMAL";
  int read_connections = 4;
  // gRPC synchronous-server thread pool. Each RPC runs on a pool thread; a
  // thread that finishes an RPC goes back to polling unless more than
  // max_pollers already poll, in which case it exits (and a later burst
  // creates a new one). gRPC's defaults (1 / 2) therefore create and destroy
  // a thread per RPC under load (measured: pthread_create + page faults
  // were the top cost at 200 workers); keeping up to max_pollers idle threads
  // costs only their stacks. Long-polls hold a thread each, so the pool is
  // not capped.
  int min_pollers = 1;
  int max_pollers = 256;
  // Group-commit heartbeats (store::StoreConfig::group_commit).
  bool group_commit = true;
  // Bearer tokens (empty admin token = auth off; refused beyond loopback).
  std::string admin_token;
  std::string worker_token;
  // TLS: server certificate chain and key (PEM files); optional client CA for
  // mTLS; require_client_cert makes it mandatory.
  std::string tls_cert_file;
  std::string tls_key_file;
  std::string tls_client_ca_file;
  bool require_client_cert = false;
  // Allow a non-loopback bind without TLS (tokens travel in clear text).
  bool allow_plaintext = false;
  // Clock in Unix ms (tests inject a fake one); default system clock.
  std::function<int64_t()> clock;
  // Task names for sweep validation; null = envs/registry
  // (RegistryTaskCatalog).
  const sweep::TaskCatalog* catalog = nullptr;
};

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
  std::unique_ptr<Services> services_;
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

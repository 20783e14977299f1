// File: server/service/server_config.h
//
// ServerConfig: every setting of mtcoord (docs/coordinator.md
// "Configuration"), shared by CoordServer (server.h) and the services it
// wires (service_context.h). A plain value; copy it freely.
#ifndef MTMARL_SERVER_SERVICE_SERVER_CONFIG_H_
#define MTMARL_SERVER_SERVICE_SERVER_CONFIG_H_

#include <cstdint>
#include <functional>
#include <string>

namespace mtmarl::sweep {
class TaskCatalog;
}

namespace mtmarl::service {

// Every setting of mtcoord; docs/coordinator.md "Configuration" lists them.
struct ServerConfig {
  // Data directory: index.db (SQLite), blobs/, uploads/, mtcoord.lock.
  std::string data_dir;
  // gRPC listen address; "127.0.0.1:0" picks a free port (see port()).
  std::string listen = "127.0.0.1:7070";
  // Prometheus /metrics listen address; empty = off.
  std::string metrics_listen;
  // Web console (and /metrics beside it) listen address; empty = off.
  // mtcoord starts it (server/console/console.h) once the server is up.
  std::string http_listen;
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

}  // namespace mtmarl::service

#endif  // MTMARL_SERVER_SERVICE_SERVER_CONFIG_H_

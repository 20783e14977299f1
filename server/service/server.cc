// File: server/service/server.cc
//
// CoordServer (see server.h): checks the configuration, locks the data dir,
// builds and starts the grpc::Server with the three services over one
// ServiceContext, opens the index, and runs the reaper/GC timer; the
// services themselves are in coordinator_service.cc, worker_service.cc and
// artifact_service.cc.
#include "server/service/server.h"

#include <fcntl.h>
#include <sys/file.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <chrono>
#include <cstring>
#include <vector>

#include "absl/strings/str_cat.h"
#include "common/file_util.h"
#include "common/logging.h"
#include "common/status_macros.h"
#include "grpcpp/ext/proto_server_reflection_plugin.h"
#include "grpcpp/grpcpp.h"
#include "grpcpp/health_check_service_interface.h"
#include "server/artifacts/blob_store.h"
#include "server/service/artifact_service.h"
#include "server/service/auth.h"
#include "server/service/coordinator_service.h"
#include "server/service/metrics.h"
#include "server/service/service_context.h"
#include "server/service/worker_service.h"
#include "server/store/store.h"

namespace mtmarl::service {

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
  srv->context_ =
      std::make_unique<ServiceContext>(srv->config_, srv->metrics_.get());
  srv->coordinator_ = std::make_unique<CoordinatorService>(srv->context_.get());
  srv->worker_ = std::make_unique<WorkerService>(srv->context_.get());
  srv->artifacts_ = std::make_unique<ArtifactService>(srv->context_.get());
  if (srv->read_only()) {
    MT_LOG(WARNING) << ReadOnlyMessage(config.data_dir, srv->read_only_reason_);
    srv->context_->SetReadOnly(srv->read_only_reason_);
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
        MakeReflectionAuthInterceptorFactory(srv->context_->authorizer()));
    builder.experimental().SetInterceptorCreators(std::move(interceptors));
  }
  builder.RegisterService(srv->coordinator_.get());
  builder.RegisterService(srv->worker_.get());
  builder.RegisterService(srv->artifacts_.get());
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
  srv->context_->SetBackends(std::move(*store), std::move(*blobs));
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
  return context_ ? context_->store() : nullptr;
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
      const std::string why = context_->ReadOnlyReason();
      if (why.empty()) {
        MT_LOG(ERROR) << "reaper: " << s;
      } else if (!told_read_only) {
        MT_LOG(ERROR) << "reaper: " << s << ": "
                      << ReadOnlyMessage(config_.data_dir, why);
      }
      told_read_only = !why.empty();
    }
    if (!read_only() && SystemNowMs() >= next_gc) {
      s = coordinator_->RunGc(config_.gc_min_age_ms, nullptr);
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
    context_->SetDraining();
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
  return store::BackupDatabaseFile(data_dir + "/index.db", out_path);
}

}  // namespace mtmarl::service

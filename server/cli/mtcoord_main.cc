// mtcoord: the mtmarl coordinator.
//
//   mtcoord --data-dir DIR --listen ADDR [--config FILE] [flags]   serve
//   mtcoord backup --data-dir DIR --out FILE                       online
//   backup mtcoord check --data-dir DIR PRAGMA quick_check
//
// Flags override the config file (YAML, same keys with '_' or '-'); see
// docs/coordinator.md "Configuration". SIGTERM/SIGINT drain and exit 0.
#include <signal.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cstdio>
#include <iostream>
#include <map>
#include <string>
#include <thread>

#include "CLI/CLI.hpp"
#include "absl/synchronization/mutex.h"
#include "common/logging.h"
#include "common/provenance.h"
#include "google/protobuf/stubs/common.h"
#include "grpcpp/grpcpp.h"
#include "server/console/console.h"
#include "server/service/auth.h"
#include "server/service/metrics.h"
#include "server/service/server.h"
#include "server/store/db.h"
#include "sqlite3.h"
#include "yaml-cpp/yaml.h"

namespace {

using mtmarl::service::ServerConfig;

// Applies a YAML config file onto `config`; unknown keys are an error.
bool ApplyConfigFile(const std::string& path, ServerConfig* c,
                     std::string* token_file, std::string* worker_token_file,
                     std::string* log_format, std::string* error) {
  YAML::Node root;
  try {
    root = YAML::LoadFile(path);
  } catch (const YAML::Exception& e) {
    *error = path + ":" + std::to_string(e.mark.line + 1) + ":" +
             std::to_string(e.mark.column + 1) + ": " + e.msg;
    return false;
  }
  if (!root.IsMap()) {
    *error = path + ": expected a mapping of settings";
    return false;
  }
  for (const auto& kv : root) {
    std::string key = kv.first.Scalar();
    for (char& ch : key) {
      if (ch == '-') ch = '_';
    }
    const YAML::Node& v = kv.second;
    try {
      if (key == "data_dir")
        c->data_dir = v.as<std::string>();
      else if (key == "listen")
        c->listen = v.as<std::string>();
      else if (key == "metrics_listen")
        c->metrics_listen = v.as<std::string>();
      else if (key == "http_listen")
        c->http_listen = v.as<std::string>();
      else if (key == "heartbeat_interval_ms")
        c->heartbeat_interval_ms = v.as<int64_t>();
      else if (key == "lease_ttl_ms")
        c->lease_ttl_ms = v.as<int64_t>();
      else if (key == "long_poll_ms")
        c->long_poll_ms = v.as<int64_t>();
      else if (key == "reaper_interval_ms")
        c->reaper_interval_ms = v.as<int64_t>();
      else if (key == "backoff_base_ms")
        c->backoff_base_ms = v.as<int64_t>();
      else if (key == "backoff_max_ms")
        c->backoff_max_ms = v.as<int64_t>();
      else if (key == "gc_interval_ms")
        c->gc_interval_ms = v.as<int64_t>();
      else if (key == "gc_min_age_ms")
        c->gc_min_age_ms = v.as<int64_t>();
      else if (key == "max_message_bytes")
        c->max_message_bytes = v.as<int>();
      else if (key == "synchronous")
        c->synchronous = v.as<std::string>();
      else if (key == "read_connections")
        c->read_connections = v.as<int>();
      else if (key == "token_file")
        *token_file = v.as<std::string>();
      else if (key == "worker_token_file")
        *worker_token_file = v.as<std::string>();
      else if (key == "tls_cert")
        c->tls_cert_file = v.as<std::string>();
      else if (key == "tls_key")
        c->tls_key_file = v.as<std::string>();
      else if (key == "tls_client_ca")
        c->tls_client_ca_file = v.as<std::string>();
      else if (key == "require_client_cert")
        c->require_client_cert = v.as<bool>();
      else if (key == "allow_plaintext")
        c->allow_plaintext = v.as<bool>();
      else if (key == "log_format")
        *log_format = v.as<std::string>();
      else {
        *error = path + ":" + std::to_string(kv.first.Mark().line + 1) +
                 ": unknown setting '" + kv.first.Scalar() + "'";
        return false;
      }
    } catch (const YAML::Exception& e) {
      *error = path + ":" + std::to_string(v.Mark().line + 1) +
               ": bad value for '" + kv.first.Scalar() + "': " + e.msg;
      return false;
    }
  }
  return true;
}

int Backup(int argc, char** argv) {
  CLI::App app{
      "mtcoord backup: online copy of the coordinator's index (SQLite backup "
      "API)"};
  std::string data_dir, out;
  app.add_option("--data-dir", data_dir, "the coordinator's data directory")
      ->required();
  app.add_option("--out", out, "backup file to create (must not exist)")
      ->required();
  CLI11_PARSE(app, argc, argv);
  absl::Status s = mtmarl::service::BackupIndex(data_dir, out);
  if (!s.ok()) {
    std::cerr << "mtcoord backup: " << s.message() << "\n";
    return 1;
  }
  std::cout << "backup written to " << out << "\n";
  return 0;
}

int Check(int argc, char** argv) {
  CLI::App app{"mtcoord check: PRAGMA quick_check of the index (read-only)"};
  std::string data_dir;
  app.add_option("--data-dir", data_dir, "the coordinator's data directory")
      ->required();
  CLI11_PARSE(app, argc, argv);
  mtmarl::store::DbOptions opts;
  opts.read_only = true;
  // On a read-only data dir a WAL-mode index opens only as immutable (no -shm
  // can be created); a non-empty WAL is read through its existing -shm.
  struct stat wal;
  opts.immutable = access(data_dir.c_str(), W_OK) != 0 &&
                   !(stat((data_dir + "/index.db-wal").c_str(), &wal) == 0 &&
                     wal.st_size > 0);
  auto db = mtmarl::store::Db::Open(data_dir + "/index.db", opts);
  if (!db.ok()) {
    std::cerr << "mtcoord check: " << db.status().message() << "\n";
    return 1;
  }
  auto stmt = (*db)->Prepare("PRAGMA quick_check");
  if (!stmt.ok()) {
    std::cerr << "mtcoord check: " << stmt.status().message() << "\n";
    return 1;
  }
  int bad = 0;
  while (true) {
    auto row = stmt->Step();
    if (!row.ok()) {
      std::cerr << "mtcoord check: " << row.status().message() << "\n";
      return 1;
    }
    if (!*row) break;
    const std::string line = stmt->Text(0);
    std::cout << line << "\n";
    if (line != "ok") ++bad;
  }
  return bad == 0 ? 0 : 2;
}

}  // namespace

int main(int argc, char** argv) {
  // Debian's Abseil is built with Mutex deadlock detection on: every
  // absl::Mutex lock (gRPC uses them on each call) then goes through a global
  // lock-graph under a global spin lock. Measured at ~2-4 % of the heartbeat
  // CPU and a serialisation point; mtcoord's own locks are std::mutex.
  absl::SetMutexDeadlockDetectionMode(absl::OnDeadlockCycle::kIgnore);
  if (argc > 1 && std::string(argv[1]) == "backup")
    return Backup(argc - 1, argv + 1);
  if (argc > 1 && std::string(argv[1]) == "check")
    return Check(argc - 1, argv + 1);
  int skip = (argc > 1 && std::string(argv[1]) == "serve") ? 1 : 0;

  CLI::App app{
      "mtcoord: the mtmarl coordinator (sweeps -> jobs -> leases, SQLite "
      "index)\n"
      "  mtcoord --data-dir DIR --listen ADDR [--config FILE]\n"
      "  mtcoord backup --data-dir DIR --out FILE\n"
      "  mtcoord check --data-dir DIR"};
  mtmarl::AddLibraryVersion("gRPC", grpc::Version());
  mtmarl::AddLibraryVersion(
      "protobuf",
      google::protobuf::internal::VersionString(GOOGLE_PROTOBUF_VERSION));
  mtmarl::AddLibraryVersion("SQLite", sqlite3_libversion());
  app.set_version_flag("--version",
                       [] { return mtmarl::VersionText("mtcoord"); });
  ServerConfig defaults;
  std::string config_file, data_dir, listen, metrics_listen, http_listen,
      token_file, worker_token_file;
  std::string tls_cert, tls_key, tls_ca, synchronous, log_format = "text";
  int64_t heartbeat = 0, ttl = 0, long_poll = 0, reaper = 0, backoff_base = 0,
          backoff_max = 0;
  int max_msg = 0;
  bool require_client_cert = false, allow_plaintext = false;
  app.add_option("--config", config_file,
                 "YAML settings file (flags override it)");
  app.add_option("--data-dir", data_dir, "data directory (index.db, blobs/)");
  app.add_option("--listen", listen, "gRPC address (default 127.0.0.1:7070)");
  app.add_option("--metrics-listen", metrics_listen,
                 "Prometheus /metrics address (default off)");
  app.add_option("--http-listen", http_listen,
                 "web console address, /metrics beside it (default off)");
  app.add_option(
      "--token-file", token_file,
      "admin bearer token file (chmod 600); else $MTMARL_COORD_TOKEN");
  app.add_option(
      "--worker-token-file", worker_token_file,
      "optional worker-only token file; else $MTMARL_COORD_WORKER_TOKEN");
  app.add_option("--tls-cert", tls_cert, "server certificate chain (PEM)");
  app.add_option("--tls-key", tls_key, "server private key (PEM)");
  app.add_option("--tls-client-ca", tls_ca,
                 "CA for client certificates (mTLS)");
  app.add_flag("--require-client-cert", require_client_cert,
               "reject clients without a cert");
  app.add_flag("--allow-plaintext", allow_plaintext,
               "allow a non-loopback bind without TLS (trusted networks only)");
  app.add_option("--heartbeat-ms", heartbeat,
                 "worker heartbeat interval (default 10000)");
  app.add_option("--lease-ttl-ms", ttl, "lease TTL (default 60000)");
  app.add_option("--long-poll-ms", long_poll,
                 "idle Synchronize hold (default 30000)");
  app.add_option("--reaper-ms", reaper, "lease reaper period (default 5000)");
  app.add_option("--backoff-base-ms", backoff_base,
                 "retry backoff base (default 10000)");
  app.add_option("--backoff-max-ms", backoff_max,
                 "retry backoff cap (default 300000)");
  app.add_option("--max-message-bytes", max_msg,
                 "largest request (default 16 MiB)");
  app.add_option("--synchronous", synchronous,
                 "SQLite synchronous: NORMAL (default) or FULL")
      ->check(CLI::IsMember({"NORMAL", "FULL"}));
  app.add_option("--log-format", log_format, "text (default) or json")
      ->check(CLI::IsMember({"text", "json"}));
  try {
    app.parse(argc - skip, argv + skip);
  } catch (const CLI::ParseError& e) {
    return app.exit(e);
  }

  ServerConfig config = defaults;
  std::string cfg_token_file, cfg_worker_token_file, cfg_log_format;
  if (!config_file.empty()) {
    std::string error;
    if (!ApplyConfigFile(config_file, &config, &cfg_token_file,
                         &cfg_worker_token_file, &cfg_log_format, &error)) {
      std::cerr << "mtcoord: " << error << "\n";
      return 2;
    }
  }
  if (app.count("--log-format") == 0 && !cfg_log_format.empty())
    log_format = cfg_log_format;
  mtmarl::SetLogComponent("mtcoord");
  if (log_format == "json") mtmarl::SetLogFormat(mtmarl::LogFormat::kJson);
  if (!data_dir.empty()) config.data_dir = data_dir;
  if (!listen.empty()) config.listen = listen;
  if (!metrics_listen.empty()) config.metrics_listen = metrics_listen;
  if (!http_listen.empty()) config.http_listen = http_listen;
  if (!tls_cert.empty()) config.tls_cert_file = tls_cert;
  if (!tls_key.empty()) config.tls_key_file = tls_key;
  if (!tls_ca.empty()) config.tls_client_ca_file = tls_ca;
  if (require_client_cert) config.require_client_cert = true;
  if (allow_plaintext) config.allow_plaintext = true;
  if (heartbeat > 0) config.heartbeat_interval_ms = heartbeat;
  if (ttl > 0) config.lease_ttl_ms = ttl;
  if (long_poll > 0) config.long_poll_ms = long_poll;
  if (reaper > 0) config.reaper_interval_ms = reaper;
  if (backoff_base > 0) config.backoff_base_ms = backoff_base;
  if (backoff_max > 0) config.backoff_max_ms = backoff_max;
  if (max_msg > 0) config.max_message_bytes = max_msg;
  if (!synchronous.empty()) config.synchronous = synchronous;
  if (token_file.empty()) token_file = cfg_token_file;
  if (worker_token_file.empty()) worker_token_file = cfg_worker_token_file;
  auto admin = mtmarl::service::LoadToken(token_file, "MTMARL_COORD_TOKEN");
  if (!admin.ok()) {
    std::cerr << "mtcoord: " << admin.status().message() << "\n";
    return 2;
  }
  auto worker = mtmarl::service::LoadToken(worker_token_file,
                                           "MTMARL_COORD_WORKER_TOKEN");
  if (!worker.ok()) {
    std::cerr << "mtcoord: " << worker.status().message() << "\n";
    return 2;
  }
  config.admin_token = *admin;
  config.worker_token = *worker;
  if (config.admin_token.empty() && !config.worker_token.empty()) {
    std::cerr
        << "mtcoord: a worker token needs an admin token too (--token-file)\n";
    return 2;
  }

  // Signals are handled by a dedicated thread (sigwait), so block them first.
  sigset_t set;
  sigemptyset(&set);
  sigaddset(&set, SIGTERM);
  sigaddset(&set, SIGINT);
  pthread_sigmask(SIG_BLOCK, &set, nullptr);

  auto server = mtmarl::service::CoordServer::Start(config);
  if (!server.ok()) {
    std::cerr << "mtcoord: " << server.status().message() << "\n";
    return 1;
  }
  // Machine-readable line for scripts and tests that pass --listen host:0.
  std::printf("mtcoord listening on %s\n", (*server)->address().c_str());
  // Second line only with --metrics-listen (host:0 picks the port).
  if (!(*server)->metrics()->address().empty()) {
    std::printf("mtcoord metrics on http://%s/metrics\n",
                (*server)->metrics()->address().c_str());
  }
  // The web console reads the server's Store; it stops before the server.
  std::unique_ptr<mtmarl::console::ConsoleServer> console;
  if (!config.http_listen.empty()) {
    mtmarl::console::ConsoleConfig cc;
    cc.listen = config.http_listen;
    cc.admin_token = config.admin_token;
    cc.worker_token = config.worker_token;
    cc.tls_cert_file = config.tls_cert_file;
    cc.tls_key_file = config.tls_key_file;
    cc.allow_plaintext = config.allow_plaintext;
    mtmarl::service::CoordMetrics* metrics = (*server)->metrics();
    cc.metrics_text = [metrics] { return metrics->Render(); };
    auto started =
        mtmarl::console::ConsoleServer::Start(cc, (*server)->store());
    if (!started.ok()) {
      std::cerr << "mtcoord: " << started.status().message() << "\n";
      (*server)->Shutdown();
      (*server)->Wait();
      return 1;
    }
    console = std::move(*started);
    // Third line only with --http-listen (host:0 picks the port).
    std::printf("mtcoord console on %s\n", console->url().c_str());
  }
  std::fflush(stdout);
  std::thread signals([&] {
    int sig = 0;
    sigwait(&set, &sig);
    MT_LOG(INFO) << "received signal " << sig << ", shutting down";
    (*server)->Shutdown();
  });
  (*server)->Wait();
  console.reset();
  // Wake the signal thread if Shutdown came from elsewhere.
  pthread_kill(signals.native_handle(), SIGTERM);
  signals.join();
  return 0;
}

// File: server/console/console.h
//
// ConsoleServer: mtcoord's read-only web console (docs/console.md). An HTTP
// (or, when the coordinator has TLS, HTTPS) server on its own address
// (--http-listen) that serves
//   /              the pages (one page shell; app.js draws sweeps, a sweep's
//                  grid, a job, training curves, results),
//   /static/NAME   the embedded assets (assets.h),
//   /api/...       JSON read from the Store's query API (console_api.cc),
//   /metrics       the same Prometheus text as --metrics-listen,
//   /login         a form that sets an HttpOnly session cookie.
// With a token configured, every path but /login needs it: the
// `Authorization: Bearer` header (admin or worker token, as for the gRPC
// API) or the session cookie /login set. Pages without it redirect to
// /login, everything else answers 401. Without a token the console binds
// only on loopback (the gRPC API's rule); off loopback without TLS it needs
// allow_plaintext.
//
// Owns the civetweb server and its handler threads, and with TLS the
// TlsFront that terminates it (tls_front.h); borrows the Store and the
// metrics_text callback's target (they must outlive it). Thread-safe.
#ifndef MTMARL_SERVER_CONSOLE_CONSOLE_H_
#define MTMARL_SERVER_CONSOLE_CONSOLE_H_

#include <functional>
#include <memory>
#include <string>

#include "absl/status/statusor.h"

class CivetServer;

namespace mtmarl::store {
class Store;
}

namespace mtmarl::console {

class TlsFront;

struct ConsoleConfig {
  // host:port; port 0 picks a free one. Required.
  std::string listen;
  // Tokens of the gRPC API (empty admin token = authentication off, loopback
  // only).
  std::string admin_token;
  std::string worker_token;
  // The coordinator's TLS certificate chain and key (PEM files): when set,
  // the console speaks HTTPS only.
  std::string tls_cert_file;
  std::string tls_key_file;
  // Allow a non-loopback bind without TLS (as --allow-plaintext).
  bool allow_plaintext = false;
  // civetweb handler threads.
  int threads = 4;
  // Prometheus text for /metrics; unset = no /metrics on the console.
  std::function<std::string()> metrics_text;
};

class ConsoleServer {
 public:
  static absl::StatusOr<std::unique_ptr<ConsoleServer>> Start(
      const ConsoleConfig& config, store::Store* store);
  ~ConsoleServer();  // stops serving
  ConsoleServer(const ConsoleServer&) = delete;
  ConsoleServer& operator=(const ConsoleServer&) = delete;

  // "host:port" bound (the port picked for port 0).
  const std::string& address() const { return address_; }
  // "http://host:port/" or "https://host:port/".
  std::string url() const;

  // Internals shared with the handlers (console.cc, console_api.cc).
  struct Impl;

 private:
  ConsoleServer() = default;
  std::unique_ptr<Impl> impl_;
  std::unique_ptr<TlsFront> front_;
  std::unique_ptr<CivetServer> server_;
  std::string address_;
  bool tls_ = false;
};

}  // namespace mtmarl::console

#endif  // MTMARL_SERVER_CONSOLE_CONSOLE_H_

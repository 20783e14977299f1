// File: server/console/tls_front.h
//
// TlsFront: the console's HTTPS listener. Debian 12's civetweb (1.15) loads
// OpenSSL by dlopen and looks up OpenSSL 1.1 names that OpenSSL 3 no longer
// exports (SSL_get_peer_certificate), so its own TLS cannot start there.
// TlsFront terminates TLS with OpenSSL 3 (linked) on the public address and
// relays each connection's bytes to the console's civetweb listener on a
// loopback port of the same process. docs/console.md "TLS".
//
// Owns the listening socket, the SSL_CTX, an accept thread and one thread per
// open connection (at most max_connections; more are closed at once).
// Thread-safe; the destructor stops accepting, closes every connection and
// joins the threads.
#ifndef MTMARL_SERVER_CONSOLE_TLS_FRONT_H_
#define MTMARL_SERVER_CONSOLE_TLS_FRONT_H_

#include <atomic>
#include <condition_variable>
#include <memory>
#include <mutex>
#include <string>
#include <thread>

#include "absl/status/statusor.h"

typedef struct ssl_ctx_st SSL_CTX;

namespace mtmarl::console {

struct TlsFrontConfig {
  std::string listen;        // host:port (port 0 picks one)
  std::string cert_file;     // PEM certificate chain
  std::string key_file;      // PEM private key
  int backend_port = 0;      // the civetweb listener on 127.0.0.1
  int max_connections = 64;  // relaying threads at once
};

class TlsFront {
 public:
  static absl::StatusOr<std::unique_ptr<TlsFront>> Start(
      const TlsFrontConfig& config);
  ~TlsFront();
  int port() const { return port_; }

 private:
  TlsFront() = default;
  void AcceptLoop();
  void Relay(int client_fd);

  TlsFrontConfig config_;
  SSL_CTX* ctx_ = nullptr;
  int listen_fd_ = -1;
  int wake_[2] = {-1, -1};  // a pipe: written once to stop every loop
  int port_ = 0;
  std::atomic<int> open_{0};
  std::thread acceptor_;
  // Relay threads are detached; the destructor waits on done_ until open_
  // is 0.
  std::mutex mu_;
  std::condition_variable done_;
};

}  // namespace mtmarl::console

#endif  // MTMARL_SERVER_CONSOLE_TLS_FRONT_H_

#include "server/console/tls_front.h"

#include <arpa/inet.h>
#include <fcntl.h>
#include <netdb.h>
#include <netinet/in.h>
#include <openssl/err.h>
#include <openssl/ssl.h>
#include <poll.h>
#include <sys/socket.h>
#include <unistd.h>

#include <cstring>

#include "absl/strings/str_cat.h"

namespace mtmarl::console {
namespace {

std::string SslError() {
  char buf[256];
  ERR_error_string_n(ERR_get_error(), buf, sizeof(buf));
  return buf;
}

// Writes all of `data` to a plain socket.
bool WriteAll(int fd, const char* data, size_t n) {
  while (n > 0) {
    const ssize_t w = ::send(fd, data, n, MSG_NOSIGNAL);
    if (w <= 0) return false;
    data += w;
    n -= static_cast<size_t>(w);
  }
  return true;
}

}  // namespace

absl::StatusOr<std::unique_ptr<TlsFront>> TlsFront::Start(
    const TlsFrontConfig& config) {
  auto f = std::unique_ptr<TlsFront>(new TlsFront());
  f->config_ = config;
  f->ctx_ = SSL_CTX_new(TLS_server_method());
  if (f->ctx_ == nullptr) return absl::InternalError("SSL_CTX_new failed");
  SSL_CTX_set_min_proto_version(f->ctx_, TLS1_2_VERSION);
  if (SSL_CTX_use_certificate_chain_file(f->ctx_, config.cert_file.c_str()) !=
      1)
    return absl::InvalidArgumentError(
        absl::StrCat("--tls-cert ", config.cert_file, ": ", SslError()));
  if (SSL_CTX_use_PrivateKey_file(f->ctx_, config.key_file.c_str(),
                                  SSL_FILETYPE_PEM) != 1 ||
      SSL_CTX_check_private_key(f->ctx_) != 1)
    return absl::InvalidArgumentError(
        absl::StrCat("--tls-key ", config.key_file, ": ", SslError()));

  const size_t colon = config.listen.rfind(':');
  std::string host = config.listen.substr(0, colon);
  if (host.size() > 1 && host.front() == '[')
    host = host.substr(1, host.size() - 2);
  const std::string port = config.listen.substr(colon + 1);
  addrinfo hints{};
  hints.ai_socktype = SOCK_STREAM;
  hints.ai_flags = AI_PASSIVE | AI_NUMERICSERV;
  addrinfo* res = nullptr;
  if (getaddrinfo(host.c_str(), port.c_str(), &hints, &res) != 0 || !res)
    return absl::InvalidArgumentError(
        absl::StrCat("cannot resolve ", config.listen));
  f->listen_fd_ = ::socket(res->ai_family, SOCK_STREAM | SOCK_CLOEXEC, 0);
  const int one = 1;
  setsockopt(f->listen_fd_, SOL_SOCKET, SO_REUSEADDR, &one, sizeof(one));
  const bool bound =
      f->listen_fd_ >= 0 &&
      ::bind(f->listen_fd_, res->ai_addr, res->ai_addrlen) == 0 &&
      ::listen(f->listen_fd_, 64) == 0;
  freeaddrinfo(res);
  if (!bound)
    return absl::UnavailableError(absl::StrCat(
        "cannot serve the console on ", config.listen, ": ", strerror(errno)));
  sockaddr_storage ss{};
  socklen_t len = sizeof(ss);
  getsockname(f->listen_fd_, reinterpret_cast<sockaddr*>(&ss), &len);
  f->port_ = ntohs(ss.ss_family == AF_INET6
                       ? reinterpret_cast<sockaddr_in6*>(&ss)->sin6_port
                       : reinterpret_cast<sockaddr_in*>(&ss)->sin_port);
  if (pipe2(f->wake_, O_CLOEXEC) != 0)
    return absl::InternalError("pipe2 failed");
  f->acceptor_ = std::thread([p = f.get()] { p->AcceptLoop(); });
  return f;
}

TlsFront::~TlsFront() {
  if (wake_[1] >= 0) (void)::write(wake_[1], "x", 1);
  if (acceptor_.joinable()) acceptor_.join();
  {
    std::unique_lock<std::mutex> lock(mu_);
    done_.wait(lock, [this] { return open_.load() == 0; });
  }
  if (listen_fd_ >= 0) ::close(listen_fd_);
  for (int fd : wake_) {
    if (fd >= 0) ::close(fd);
  }
  if (ctx_) SSL_CTX_free(ctx_);
}

void TlsFront::AcceptLoop() {
  while (true) {
    pollfd fds[2] = {{listen_fd_, POLLIN, 0}, {wake_[0], POLLIN, 0}};
    if (::poll(fds, 2, -1) < 0) {
      if (errno == EINTR) continue;
      return;
    }
    if (fds[1].revents) return;
    if (!(fds[0].revents & POLLIN)) continue;
    const int fd = ::accept4(listen_fd_, nullptr, nullptr, SOCK_CLOEXEC);
    if (fd < 0) continue;
    if (open_.load() >= config_.max_connections) {
      ::close(fd);
      continue;
    }
    open_.fetch_add(1);
    std::thread([this, fd] {
      Relay(fd);
      ::close(fd);
      std::lock_guard<std::mutex> lock(mu_);
      open_.fetch_sub(1);
      done_.notify_all();
    }).detach();
  }
}

void TlsFront::Relay(int client_fd) {
  // A handshake or a request that stalls does not hold a thread for long.
  timeval tv{30, 0};
  setsockopt(client_fd, SOL_SOCKET, SO_RCVTIMEO, &tv, sizeof(tv));
  setsockopt(client_fd, SOL_SOCKET, SO_SNDTIMEO, &tv, sizeof(tv));
  SSL* ssl = SSL_new(ctx_);
  SSL_set_fd(ssl, client_fd);
  const int backend = ::socket(AF_INET, SOCK_STREAM | SOCK_CLOEXEC, 0);
  sockaddr_in sa{};
  sa.sin_family = AF_INET;
  sa.sin_port = htons(static_cast<uint16_t>(config_.backend_port));
  sa.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  if (SSL_accept(ssl) == 1 && backend >= 0 &&
      ::connect(backend, reinterpret_cast<sockaddr*>(&sa), sizeof(sa)) == 0) {
    char buf[16384];
    bool open = true;
    while (open) {
      // Bytes OpenSSL already decrypted are not visible to poll.
      if (SSL_pending(ssl) == 0) {
        pollfd fds[3] = {{client_fd, POLLIN, 0},
                         {backend, POLLIN, 0},
                         {wake_[0], POLLIN, 0}};
        if (::poll(fds, 3, 30000) <= 0 || fds[2].revents) break;
        if (fds[1].revents) {
          const ssize_t n = ::recv(backend, buf, sizeof(buf), 0);
          if (n <= 0 || SSL_write(ssl, buf, static_cast<int>(n)) <= 0) break;
          continue;
        }
        if (!fds[0].revents) continue;
      }
      const int n = SSL_read(ssl, buf, sizeof(buf));
      open = n > 0 && WriteAll(backend, buf, static_cast<size_t>(n));
    }
    SSL_shutdown(ssl);
  }
  if (backend >= 0) ::close(backend);
  SSL_free(ssl);
}

}  // namespace mtmarl::console

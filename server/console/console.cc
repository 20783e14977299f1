// ConsoleServer: start, TLS, authentication and routing. The JSON endpoints
// are in console_api.cc; the pages are static (assets/) and draw themselves
// from those endpoints.
#include "server/console/console.h"

#include <openssl/crypto.h>
#include <openssl/evp.h>
#include <openssl/hmac.h>

#include <cstring>
#include <map>
#include <string>
#include <vector>

#include "CivetServer.h"
#include "absl/strings/match.h"
#include "absl/strings/str_cat.h"
#include "civetweb.h"
#include "common/status_macros.h"
#include "server/console/assets.h"
#include "server/console/console_internal.h"
#include "server/console/tls_front.h"
#include "server/service/auth.h"

namespace mtmarl::console {
namespace {

constexpr char kCookie[] = "mtconsole";

// SameSite=Lax, not Strict: a link to the console from elsewhere (a chat, a
// report) opens signed in; the console has no state-changing request besides
// /login, so Lax gives away nothing to cross-site forgery.
//
// The session cookie's value for `token`: an HMAC of a fixed label keyed by
// the token, so the cookie is not the token itself (a leaked cookie does not
// open the gRPC API) yet needs no server-side session table.
std::string SessionValue(const std::string& token) {
  static constexpr char kLabel[] = "mtmarl console session v1";
  unsigned char mac[EVP_MAX_MD_SIZE];
  unsigned int len = 0;
  HMAC(EVP_sha256(), token.data(), static_cast<int>(token.size()),
       reinterpret_cast<const unsigned char*>(kLabel), sizeof(kLabel) - 1, mac,
       &len);
  static constexpr char kHex[] = "0123456789abcdef";
  std::string out;
  for (unsigned int i = 0; i < len; ++i) {
    out.push_back(kHex[mac[i] >> 4]);
    out.push_back(kHex[mac[i] & 15]);
  }
  return out;
}

bool SecretEquals(const std::string& a, const std::string& b) {
  return !a.empty() && a.size() == b.size() &&
         CRYPTO_memcmp(a.data(), b.data(), a.size()) == 0;
}

const char* ContentType(const std::string& name) {
  if (absl::EndsWith(name, ".js")) return "text/javascript; charset=utf-8";
  if (absl::EndsWith(name, ".css")) return "text/css; charset=utf-8";
  if (absl::EndsWith(name, ".html")) return "text/html; charset=utf-8";
  if (absl::EndsWith(name, ".png")) return "image/png";
  return "text/plain; charset=utf-8";
}

// The page paths app.js draws; each is served the same shell (index.html).
bool IsPage(const std::string& path) {
  return path == "/" || path == "/sweep" || path == "/job" ||
         path == "/curves" || path == "/results";
}

// civetweb reports its start-up errors (a port in use) through log_message
// on the starting thread; Start hands them on in this thread_local.
thread_local std::string* start_error = nullptr;

// civetweb's own start-up errors (bind, TLS) become the Start error.
int LogMessage(const mg_connection* /*conn*/, const char* message) {
  if (start_error != nullptr && start_error->empty()) *start_error = message;
  return 1;
}

class Router : public CivetHandler {
 public:
  explicit Router(ConsoleServer::Impl* impl) : impl_(impl) {}
  bool handleGet(CivetServer*, mg_connection* conn) override {
    impl_->Route(conn, /*post=*/false);
    return true;
  }
  bool handlePost(CivetServer*, mg_connection* conn) override {
    impl_->Route(conn, /*post=*/true);
    return true;
  }

 private:
  ConsoleServer::Impl* impl_;
};

}  // namespace

void Send(mg_connection* conn, int status, const std::string& content_type,
          const std::string& body, const std::string& extra_headers) {
  const char* reason = mg_get_response_code_text(conn, status);
  mg_printf(conn,
            "HTTP/1.1 %d %s\r\n"
            "Content-Type: %s\r\n"
            "Content-Length: %zu\r\n"
            "Cache-Control: no-store\r\n"
            "X-Content-Type-Options: nosniff\r\n"
            "X-Frame-Options: DENY\r\n"
            "Referrer-Policy: no-referrer\r\n"
            "Content-Security-Policy: default-src 'self'; "
            "style-src 'self' 'unsafe-inline'; img-src 'self' data:\r\n"
            "%s\r\n",
            status, reason, content_type.c_str(), body.size(),
            extra_headers.c_str());
  mg_write(conn, body.data(), body.size());
}

void SendJsonError(mg_connection* conn, int status,
                   const std::string& message) {
  std::string escaped;
  for (char c : message) {
    if (c == '"' || c == '\\') escaped.push_back('\\');
    if (static_cast<unsigned char>(c) >= 0x20) escaped.push_back(c);
  }
  Send(conn, status, "application/json",
       absl::StrCat("{\"error\":\"", escaped, "\"}"));
}

ConsoleServer::Impl::Impl(const ConsoleConfig& c, store::Store* s)
    : config(c), store(s) {
  if (!config.admin_token.empty())
    sessions.push_back(SessionValue(config.admin_token));
  if (!config.worker_token.empty())
    sessions.push_back(SessionValue(config.worker_token));
}

ConsoleServer::Impl::~Impl() = default;

bool ConsoleServer::Impl::Authorized(mg_connection* conn) const {
  if (config.admin_token.empty()) return true;  // loopback only (Start)
  if (const char* h = mg_get_header(conn, "Authorization")) {
    const std::string value = h;
    if (absl::StartsWith(value, "Bearer ")) {
      const std::string token = value.substr(7);
      if (SecretEquals(token, config.admin_token) ||
          SecretEquals(token, config.worker_token))
        return true;
    }
  }
  std::string cookie;
  if (CivetServer::getCookie(conn, kCookie, cookie) > 0) {
    for (const std::string& s : sessions) {
      if (SecretEquals(cookie, s)) return true;
    }
  }
  return false;
}

void ConsoleServer::Impl::Login(mg_connection* conn, bool post) {
  const mg_request_info* info = mg_get_request_info(conn);
  std::string next = "/";
  if (info->query_string != nullptr) {
    CivetServer::getParam(info->query_string, strlen(info->query_string),
                          "next", next);
  }
  // Only a local path: no open redirect to another site.
  if (next.empty() || next[0] != '/' || absl::StartsWith(next, "//") ||
      next.find('\\') != std::string::npos)
    next = "/";
  std::string message;
  if (post) {
    std::string body;
    char buf[1024];
    int n;
    while (body.size() < 8192 && (n = mg_read(conn, buf, sizeof(buf))) > 0)
      body.append(buf, n);
    std::string token;
    CivetServer::getParam(body, "token", token);
    if (SecretEquals(token, config.admin_token) ||
        SecretEquals(token, config.worker_token)) {
      const std::string cookie = absl::StrCat(
          "Set-Cookie: ", kCookie, "=", SessionValue(token),
          "; Path=/; HttpOnly; SameSite=Lax", tls ? "; Secure" : "", "\r\n");
      Send(conn, 303, "text/plain; charset=utf-8", "signed in\n",
           absl::StrCat(cookie, "Location: ", next, "\r\n"));
      return;
    }
    message = "<p class=\"error\" role=\"alert\">That token is not valid.</p>";
  }
  std::string escaped_next;
  for (char c : next) {
    if (c == '"' || c == '<' || c == '>' || c == '&')
      absl::StrAppend(&escaped_next, "&#", static_cast<int>(c), ";");
    else
      escaped_next.push_back(c);
  }
  Send(conn, post ? 401 : 200, "text/html; charset=utf-8",
       absl::StrCat(
           "<!doctype html><html lang=\"en\"><head><meta charset=\"utf-8\">"
           "<meta name=\"viewport\" content=\"width=device-width\">"
           "<title>mtmarl console: sign in</title>"
           "<link rel=\"stylesheet\" href=\"/login.css\"></head><body>"
           "<main class=\"login\"><h1>mtmarl console</h1>",
           message, "<form method=\"post\" action=\"/login?next=", escaped_next,
           "\"><label for=\"token\">Coordinator token</label>"
           "<input id=\"token\" name=\"token\" type=\"password\" "
           "autocomplete=\"current-password\" required autofocus>"
           "<button type=\"submit\">Sign in</button></form>"
           "<p>The token of the coordinator's gRPC API (mtcoord "
           "--token-file).</p></main></body></html>"));
}

void ConsoleServer::Impl::Route(mg_connection* conn, bool post) {
  const mg_request_info* info = mg_get_request_info(conn);
  const std::string path = info->local_uri ? info->local_uri : "/";
  if (path == "/login") return Login(conn, post);
  if (path == "/login.css") {  // the sign-in page's style, open to all
    return ServeAsset(conn, "style.css");
  }
  if (!Authorized(conn)) {
    if (!post && IsPage(path)) {
      std::string target = path;
      if (info->query_string) absl::StrAppend(&target, "?", info->query_string);
      std::string encoded(target.size() * 3 + 1, '\0');
      mg_url_encode(target.c_str(), encoded.data(), encoded.size());
      encoded.resize(strlen(encoded.c_str()));
      Send(conn, 303, "text/plain; charset=utf-8", "sign in first\n",
           absl::StrCat("Location: /login?next=", encoded, "\r\n"));
    } else {
      SendJsonError(conn, 401, "this console needs the coordinator's token");
    }
    return;
  }
  if (post) return SendJsonError(conn, 405, "the console is read-only");
  if (IsPage(path)) return ServeAsset(conn, "index.html");
  if (absl::StartsWith(path, "/static/"))
    return ServeAsset(conn, path.substr(strlen("/static/")));
  if (absl::StartsWith(path, "/api/")) return Api(conn, path.substr(5));
  if (path == "/metrics" && config.metrics_text) {
    return Send(conn, 200, "text/plain; version=0.0.4; charset=utf-8",
                config.metrics_text());
  }
  SendJsonError(conn, 404, "no such page");
}

void ConsoleServer::Impl::ServeAsset(mg_connection* conn,
                                     const std::string& name) {
  for (const Asset& a : EmbeddedAssets()) {
    if (name == a.name) {
      return Send(conn, 200, ContentType(name),
                  std::string(reinterpret_cast<const char*>(a.data), a.size));
    }
  }
  SendJsonError(conn, 404, "no such file");
}

absl::StatusOr<std::unique_ptr<ConsoleServer>> ConsoleServer::Start(
    const ConsoleConfig& config, store::Store* store) {
  const size_t colon = config.listen.rfind(':');
  if (config.listen.empty() || colon == std::string::npos)
    return absl::InvalidArgumentError(absl::StrCat(
        "--http-listen wants host:port, got '", config.listen, "'"));
  const bool loopback = service::IsLoopbackAddress(config.listen);
  const bool tls = !config.tls_cert_file.empty();
  if (!loopback && config.admin_token.empty())
    return absl::FailedPreconditionError(
        absl::StrCat("the console on ", config.listen,
                     " is off loopback: it needs a token (--token-file or "
                     "$MTMARL_COORD_TOKEN)"));
  if (!loopback && !tls && !config.allow_plaintext)
    return absl::FailedPreconditionError(absl::StrCat(
        "the console on ", config.listen,
        " is off loopback: pass --tls-cert/--tls-key, or --allow-plaintext "
        "on a trusted network"));
  if (tls && config.tls_key_file.empty())
    return absl::InvalidArgumentError("--tls-cert needs --tls-key");

  auto srv = std::unique_ptr<ConsoleServer>(new ConsoleServer());
  srv->impl_ = std::make_unique<Impl>(config, store);
  srv->impl_->tls = tls;
  srv->tls_ = tls;
  std::string host = config.listen.substr(0, colon);
  if (host == "localhost") host = "127.0.0.1";
  // With TLS, civetweb listens on a loopback port of its own and TlsFront
  // serves the configured address (tls_front.h says why).
  const std::string ports =
      tls ? "127.0.0.1:0"
          : absl::StrCat(host, ":", config.listen.substr(colon + 1));
  const std::vector<std::string> options = {
      "listening_ports",       ports,
      "num_threads",           std::to_string(config.threads),
      "request_timeout_ms",    "30000",
      "enable_keep_alive",     "yes",
      "keep_alive_timeout_ms", "5000",
  };
  CivetCallbacks callbacks;
  callbacks.log_message = LogMessage;
  std::string error;
  start_error = &error;
  try {
    srv->server_ = std::make_unique<CivetServer>(options, &callbacks);
  } catch (const std::exception& e) {
    start_error = nullptr;
    return absl::UnavailableError(
        absl::StrCat("cannot serve the console on ", config.listen, ": ",
                     error.empty() ? e.what() : error));
  }
  start_error = nullptr;
  srv->impl_->router = std::make_unique<Router>(srv->impl_.get());
  srv->server_->addHandler("/", srv->impl_->router.get());
  const std::vector<int> bound = srv->server_->getListeningPorts();
  if (bound.empty()) return absl::InternalError("civetweb bound no port");
  int port = bound.front();
  if (tls) {
    TlsFrontConfig front;
    front.listen = config.listen;
    front.cert_file = config.tls_cert_file;
    front.key_file = config.tls_key_file;
    front.backend_port = port;
    ASSIGN_OR_RETURN(srv->front_, TlsFront::Start(front));
    port = srv->front_->port();
  }
  srv->address_ = absl::StrCat(config.listen.substr(0, colon + 1), port);
  return srv;
}

ConsoleServer::~ConsoleServer() {
  front_.reset();
  if (server_) server_->close();
}

std::string ConsoleServer::url() const {
  return absl::StrCat(tls_ ? "https://" : "http://", address_, "/");
}

}  // namespace mtmarl::console

// The console in-process over loopback: a Store filled by console_fixture,
// requests over a plain socket (and OpenSSL for HTTPS). Checks that every
// page, asset and JSON endpoint refuses without the token, that the bearer
// header and /login's cookie open them, that Start refuses an unprotected
// non-loopback bind, and that the JSON holds what the store holds.
#include "server/console/console.h"

#include <arpa/inet.h>
#include <netinet/in.h>
#include <openssl/ssl.h>
#include <sys/socket.h>
#include <unistd.h>

#include <cstdlib>
#include <fstream>
#include <sstream>

#include "common/file_util.h"
#include "common/status_matchers.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "nlohmann/json.hpp"
#include "server/console/console_fixture.h"

namespace mtmarl::console {
namespace {

using json = nlohmann::json;
using ::mtmarl::testing::StatusIs;
using ::testing::HasSubstr;

constexpr char kAdmin[] = "admin-token-0123456789";
constexpr char kWorker[] = "worker-token-0123456789";

struct Response {
  int status = 0;
  std::string headers, body;
  json Json() const { return json::parse(body); }
};

// One HTTP/1.0 request to 127.0.0.1:port; `tls` speaks HTTPS (no
// certificate check: the test's own self-signed certificate).
Response Http(const std::string& address, const std::string& method,
              const std::string& path, const std::string& headers = "",
              const std::string& body = "", bool tls = false) {
  Response r;
  const int port = std::stoi(address.substr(address.rfind(':') + 1));
  const int fd = ::socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in sa{};
  sa.sin_family = AF_INET;
  sa.sin_port = htons(port);
  sa.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  if (::connect(fd, reinterpret_cast<sockaddr*>(&sa), sizeof(sa)) != 0) {
    ::close(fd);
    return r;
  }
  SSL_CTX* ctx = nullptr;
  SSL* ssl = nullptr;
  if (tls) {
    ctx = SSL_CTX_new(TLS_client_method());
    ssl = SSL_new(ctx);
    SSL_set_fd(ssl, fd);
    if (SSL_connect(ssl) != 1) {
      SSL_free(ssl);
      SSL_CTX_free(ctx);
      ::close(fd);
      return r;
    }
  }
  std::string req = method + " " + path + " HTTP/1.0\r\nHost: localhost\r\n" +
                    headers + "Content-Length: " + std::to_string(body.size()) +
                    "\r\n\r\n" + body;
  if (tls)
    SSL_write(ssl, req.data(), static_cast<int>(req.size()));
  else
    (void)::write(fd, req.data(), req.size());
  std::string raw;
  char buf[4096];
  while (true) {
    const int n = tls ? SSL_read(ssl, buf, sizeof(buf))
                      : static_cast<int>(::read(fd, buf, sizeof(buf)));
    if (n <= 0) break;
    raw.append(buf, n);
  }
  if (tls) {
    SSL_free(ssl);
    SSL_CTX_free(ctx);
  }
  ::close(fd);
  const size_t end = raw.find("\r\n\r\n");
  if (raw.size() < 12 || end == std::string::npos) return r;
  r.status = std::stoi(raw.substr(9, 3));
  r.headers = raw.substr(0, end + 2);  // each line ends in CRLF
  r.body = raw.substr(end + 4);
  return r;
}

Response Get(const std::string& address, const std::string& path,
             const std::string& headers = "") {
  return Http(address, "GET", path, headers);
}

std::string Bearer(const std::string& token) {
  return "Authorization: Bearer " + token + "\r\n";
}

class ConsoleTest : public ::testing::Test {
 protected:
  void SetUp() override {
    ASSERT_OK_AND_ASSIGN(dir_, MakeTempDir("console_test"));
    ASSERT_OK_AND_ASSIGN(store_, OpenDemoStore(dir_ + "/index.db"));
    ASSERT_OK_AND_ASSIGN(ids_, PopulateDemo(store_.get()));
  }
  void TearDown() override {
    console_.reset();
    store_.reset();
    RemoveAll(dir_).IgnoreError();
  }
  void StartConsole(ConsoleConfig config) {
    if (config.listen.empty()) config.listen = "127.0.0.1:0";
    ASSERT_OK_AND_ASSIGN(console_, ConsoleServer::Start(config, store_.get()));
    addr_ = console_->address();
  }
  ConsoleConfig WithTokens() {
    ConsoleConfig c;
    c.admin_token = kAdmin;
    c.worker_token = kWorker;
    c.metrics_text = [] { return std::string("mtcoord_up 1\n"); };
    return c;
  }

  std::string dir_;
  std::unique_ptr<store::Store> store_;
  DemoJobs ids_;
  std::unique_ptr<ConsoleServer> console_;
  std::string addr_;
};

// Every path the console serves, with a query that finds something.
std::vector<std::string> AllPaths(const DemoJobs& ids) {
  return {"/",
          "/sweep?id=live",
          "/job?id=" + ids.done_train,
          "/curves?id=live",
          "/results?id=done",
          "/static/app.js",
          "/static/uplot.min.js",
          "/static/style.css",
          "/metrics",
          "/api/sweeps",
          "/api/sweep?id=live",
          "/api/job?id=" + ids.done_train,
          "/api/logs?job=" + ids.done_train,
          "/api/sweep_metrics?id=live",
          "/api/results?sweep=done"};
}

TEST_F(ConsoleTest, EveryPathRefusesWithoutTheTokenAndOpensWithIt) {
  StartConsole(WithTokens());
  for (const std::string& path : AllPaths(ids_)) {
    SCOPED_TRACE(path);
    const bool page = path.find("/api/") == std::string::npos &&
                      path.find("/static/") == std::string::npos &&
                      path != "/metrics";
    Response none = Get(addr_, path);
    if (page) {
      EXPECT_EQ(none.status, 303);
      EXPECT_THAT(none.headers, HasSubstr("Location: /login?next="));
    } else {
      EXPECT_EQ(none.status, 401);
    }
    EXPECT_EQ(none.body.find("done"), std::string::npos);  // nothing leaks
    EXPECT_EQ(Get(addr_, path, Bearer("wrong")).status, none.status);
    EXPECT_EQ(Get(addr_, path, "Cookie: mtconsole=forged\r\n").status,
              none.status);
    EXPECT_EQ(Get(addr_, path, Bearer(kAdmin)).status, 200);
    EXPECT_EQ(Get(addr_, path, Bearer(kWorker)).status, 200);
  }
  // Read-only: no POST but /login.
  EXPECT_EQ(Http(addr_, "POST", "/api/sweeps", Bearer(kAdmin)).status, 405);
}

TEST_F(ConsoleTest, LoginSetsAnHttpOnlySessionCookie) {
  StartConsole(WithTokens());
  Response form = Get(addr_, "/login?next=/sweep%3Fid%3Dlive");
  EXPECT_EQ(form.status, 200);
  EXPECT_THAT(form.body, HasSubstr("type=\"password\""));
  Response bad =
      Http(addr_, "POST", "/login",
           "Content-Type: application/x-www-form-urlencoded\r\n", "token=nope");
  EXPECT_EQ(bad.status, 401);
  EXPECT_EQ(bad.headers.find("Set-Cookie"), std::string::npos);
  Response ok = Http(addr_, "POST", "/login?next=/sweep%3Fid%3Dlive",
                     "Content-Type: application/x-www-form-urlencoded\r\n",
                     std::string("token=") + kAdmin);
  ASSERT_EQ(ok.status, 303);
  EXPECT_THAT(ok.headers, HasSubstr("Location: /sweep?id=live"));
  EXPECT_THAT(ok.headers, HasSubstr("HttpOnly"));
  EXPECT_THAT(ok.headers, HasSubstr("SameSite=Lax"));
  const size_t at = ok.headers.find("mtconsole=");
  ASSERT_NE(at, std::string::npos);
  const std::string cookie =
      ok.headers.substr(at, ok.headers.find(';', at) - at);
  // The cookie is not the token itself.
  EXPECT_EQ(cookie.find(kAdmin), std::string::npos);
  EXPECT_EQ(Get(addr_, "/api/sweeps", "Cookie: " + cookie + "\r\n").status,
            200);
  // Off-site redirects are not followed.
  Response off = Http(addr_, "POST", "/login?next=//evil.example/", "",
                      std::string("token=") + kAdmin);
  EXPECT_THAT(off.headers, HasSubstr("Location: /\r\n"));
}

TEST_F(ConsoleTest, NoTokenIsLoopbackOnlyAndPlaintextNeedsConsent) {
  ConsoleConfig open;
  open.listen = "0.0.0.0:0";
  EXPECT_THAT(ConsoleServer::Start(open, store_.get()),
              StatusIs(absl::StatusCode::kFailedPrecondition,
                       HasSubstr("needs a token")));
  ConsoleConfig plain = WithTokens();
  plain.listen = "0.0.0.0:0";
  EXPECT_THAT(ConsoleServer::Start(plain, store_.get()),
              StatusIs(absl::StatusCode::kFailedPrecondition,
                       HasSubstr("--allow-plaintext")));
  plain.allow_plaintext = true;
  ASSERT_OK_AND_ASSIGN(auto off, ConsoleServer::Start(plain, store_.get()));
  EXPECT_EQ(Get(off->address(), "/api/sweeps").status, 401);
  // Loopback without a token: open (as the gRPC API).
  StartConsole(ConsoleConfig());
  EXPECT_EQ(Get(addr_, "/api/sweeps").status, 200);
}

TEST_F(ConsoleTest, JsonHoldsWhatTheStoreHolds) {
  StartConsole(ConsoleConfig());
  json sweeps = Get(addr_, "/api/sweeps").Json();
  std::map<std::string, json> by_name;
  std::map<std::string, json> kinds;
  for (const json& s : sweeps["sweeps"]) {
    by_name[s["sweep"]["name"]] = s["sweep"];
    kinds[s["sweep"]["name"]] = s["kinds"];
  }
  ASSERT_EQ(by_name.size(), 2u);
  EXPECT_EQ(by_name["done"]["status"], "succeeded");
  EXPECT_EQ(by_name["done"]["jobs_by_state"]["SUCCEEDED"], 4);
  EXPECT_EQ(by_name["live"]["jobs_by_state"]["RUNNING"], 1);
  EXPECT_EQ(by_name["live"]["jobs_by_state"]["FAILED"], 1);
  // Per kind: the live sweep's 2 collects are done, 1 of 2 trains (FAILED)
  // and 1 of 2 evals (UPSTREAM_FAILED).
  EXPECT_EQ(kinds["live"]["COLLECT"], json({{"total", 2}, {"done", 2}}));
  EXPECT_EQ(kinds["live"]["TRAIN"], json({{"total", 2}, {"done", 1}}));
  EXPECT_EQ(kinds["live"]["EVAL"], json({{"total", 2}, {"done", 1}}));
  EXPECT_EQ(kinds["done"]["EVAL"], json({{"total", 1}, {"done", 1}}));

  json live = Get(addr_, "/api/sweep?id=live").Json();
  std::map<std::string, std::string> state;
  for (const json& j : live["jobs"]) state[j["id"]] = j["state"];
  EXPECT_EQ(live["jobs"].size(), 6u);  // 2 collects, 2 trains, 2 evals
  EXPECT_EQ(state[ids_.live_running_train], "RUNNING");
  EXPECT_EQ(state[ids_.live_failed_train], "FAILED");
  ASSERT_EQ(live["failures"].size(), 1u);
  EXPECT_EQ(live["failures"][0]["job"], ids_.live_failed_train);
  EXPECT_EQ(live["failures"][0]["log_tail"].back(), "boom");

  json job = Get(addr_, "/api/job?id=" + ids_.done_train).Json();
  EXPECT_EQ(job["detail"]["job"]["state"], "SUCCEEDED");
  EXPECT_EQ(job["detail"]["checkpoints"].size(), 2u);
  EXPECT_EQ(job["detail"]["attempts"][0]["worker_id"], "w-gpu");
  json logs = Get(addr_, "/api/logs?job=" + ids_.done_train).Json();
  ASSERT_EQ(logs["lines"].size(), 2u);
  // Following: after the last seq there is nothing new.
  json more = Get(addr_, "/api/logs?job=" + ids_.done_train +
                             "&after=" + logs["last_seq"].get<std::string>())
                  .Json();
  EXPECT_EQ(more.value("lines", json::array()).size(), 0u);

  json curves = Get(addr_, "/api/sweep_metrics?id=live").Json();
  ASSERT_EQ(curves["jobs"].size(), 2u);
  size_t points = 0;
  for (const json& j : curves["jobs"]) points += j["metrics"]["points"].size();
  EXPECT_EQ(points, 5u);  // 3 of the running train, 2 of the failed one

  v1::QueryResultsRequest q;
  q.set_sweep("done");
  ASSERT_OK_AND_ASSIGN(auto want, store_->QueryResults(q));
  json got = Get(addr_, "/api/results?sweep=done").Json();
  ASSERT_EQ(got["rows"].size(), static_cast<size_t>(want.rows_size()));
  ASSERT_GT(want.rows_size(), 0);
  EXPECT_DOUBLE_EQ(got["rows"][0]["mean"].get<double>(), want.rows(0).mean());
  EXPECT_EQ(got["rows"][0]["n"], want.rows(0).n());

  EXPECT_EQ(Get(addr_, "/api/sweep?id=nope").status, 404);
  EXPECT_EQ(Get(addr_, "/api/nope").status, 404);
  EXPECT_EQ(Get(addr_, "/nope").status, 404);
}

TEST_F(ConsoleTest, AssetsAreTheVendoredFiles) {
  StartConsole(ConsoleConfig());
  const char* src = std::getenv("MTMARL_SOURCE_DIR");
  ASSERT_NE(src, nullptr);
  std::ifstream f(std::string(src) + "/server/console/assets/uplot.min.js");
  std::stringstream want;
  want << f.rdbuf();
  Response r = Get(addr_, "/static/uplot.min.js");
  EXPECT_EQ(r.status, 200);
  EXPECT_THAT(r.headers, HasSubstr("text/javascript"));
  EXPECT_EQ(r.body, want.str());
  EXPECT_THAT(Get(addr_, "/").body, HasSubstr("/static/app.js"));
}

TEST_F(ConsoleTest, HttpsWhenTheCoordinatorHasTls) {
  const std::string key = dir_ + "/key.pem", cert = dir_ + "/cert.pem";
  const std::string cmd = "openssl req -x509 -newkey rsa:2048 -nodes -keyout " +
                          key + " -out " + cert +
                          " -days 1 -subj /CN=localhost >/dev/null 2>&1";
  if (std::system(cmd.c_str()) != 0)
    GTEST_SKIP() << "openssl CLI not available";
  ConsoleConfig c = WithTokens();
  c.tls_cert_file = cert;
  c.tls_key_file = key;
  StartConsole(c);
  EXPECT_THAT(console_->url(), HasSubstr("https://"));
  Response r = Http(addr_, "GET", "/api/sweeps", Bearer(kAdmin), "", true);
  EXPECT_EQ(r.status, 200);
  EXPECT_EQ(Http(addr_, "GET", "/api/sweeps", "", "", true).status, 401);
  // No clear text on the TLS port.
  EXPECT_NE(Get(addr_, "/api/sweeps", Bearer(kAdmin)).status, 200);
  Response login =
      Http(addr_, "POST", "/login", "", std::string("token=") + kAdmin, true);
  EXPECT_THAT(login.headers, HasSubstr("; Secure"));
  c.tls_key_file = cert;  // not a key
  EXPECT_FALSE(ConsoleServer::Start(c, store_.get()).ok());
}

}  // namespace
}  // namespace mtmarl::console

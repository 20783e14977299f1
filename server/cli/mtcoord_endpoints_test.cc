// The real mtcoord process's operations endpoints, seen from another process
// (this test) over 127.0.0.1, as Prometheus and a load balancer see them:
// - /metrics fetched over HTTP (--metrics-listen 127.0.0.1:0, the port from
//   mtcoord's "mtcoord metrics on" line): 200, the text exposition format,
//   every documented family, and values that follow what the coordinator did
//   (a submitted sweep's jobs by state, the Submit RPC counted, a worker
//   alive);
// - grpc.health.v1.Health/Check: SERVING for the server ("") and NOT_FOUND
//   for a service it does not have, with no token although the Coordinator
//   requires one.
// Label integration; a few seconds.
#include <arpa/inet.h>
#include <netinet/in.h>
#include <signal.h>
#include <sys/socket.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <regex>
#include <string>
#include <thread>

#include "common/file_util.h"
#include "common/status_matchers.h"
#include "gmock/gmock.h"
#include "grpcpp/generic/generic_stub.h"
#include "grpcpp/grpcpp.h"
#include "gtest/gtest.h"
#include "rpc/client.h"

namespace {

using ::testing::ContainsRegex;
using ::testing::HasSubstr;
using ::testing::StartsWith;

constexpr char kToken[] = "endpoints-test-admin-token-0123456789";

std::string Binary() {
  const char* dir = std::getenv("MTMARL_BINARY_DIR");
  return std::string(dir ? dir : ".") + "/bin/mtcoord";
}

// The real mtcoord, started with both endpoints on ephemeral ports. Reads
// its two machine-readable stdout lines; SIGKILLed by the destructor if the
// test did not stop it.
class Coordinator {
 public:
  bool Start(const std::string& data_dir, const std::string& token_file) {
    int pipefd[2];
    if (pipe(pipefd) != 0) return false;
    pid_ = fork();
    if (pid_ == 0) {
      dup2(pipefd[1], 1);
      close(pipefd[0]);
      execl(Binary().c_str(), "mtcoord", "--data-dir", data_dir.c_str(),
            "--listen", "127.0.0.1:0", "--metrics-listen", "127.0.0.1:0",
            "--token-file", token_file.c_str(), "--reaper-ms", "100",
            static_cast<char*>(nullptr));
      _exit(127);
    }
    close(pipefd[1]);
    out_ = fdopen(pipefd[0], "r");
    grpc_ = After(Line(), "mtcoord listening on ");
    const std::string m = Line();
    const std::string prefix = "mtcoord metrics on http://";
    if (m.rfind(prefix, 0) == 0 && m.size() > prefix.size() + 8 &&
        m.compare(m.size() - 8, 8, "/metrics") == 0) {
      metrics_ = m.substr(prefix.size(), m.size() - prefix.size() - 8);
    }
    return !grpc_.empty() && !metrics_.empty();
  }
  // SIGTERM, then the exit code (-1 if it did not exit within 30 s).
  int Stop() {
    ::kill(pid_, SIGTERM);
    for (int i = 0; i < 300; ++i) {
      int status = 0;
      if (waitpid(pid_, &status, WNOHANG) == pid_) {
        pid_ = -1;
        return WIFEXITED(status) ? WEXITSTATUS(status) : -1;
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(100));
    }
    return -1;
  }
  ~Coordinator() {
    if (pid_ > 0) {
      ::kill(pid_, SIGKILL);
      waitpid(pid_, nullptr, 0);
    }
    if (out_ != nullptr) fclose(out_);
  }
  const std::string& grpc_address() const { return grpc_; }
  const std::string& metrics_address() const { return metrics_; }

 private:
  std::string Line() {
    char line[512] = {0};
    if (out_ == nullptr || !fgets(line, sizeof(line), out_)) return "";
    std::string s(line);
    while (!s.empty() && (s.back() == '\n' || s.back() == '\r')) s.pop_back();
    return s;
  }
  static std::string After(const std::string& s, const std::string& prefix) {
    return s.rfind(prefix, 0) == 0 ? s.substr(prefix.size()) : "";
  }
  pid_t pid_ = -1;
  FILE* out_ = nullptr;  // kept open: mtcoord may log to stdout later
  std::string grpc_, metrics_;
};

struct HttpResponse {
  int status = 0;
  std::string headers;  // lower-cased
  std::string body;
};

// GET `path` from "127.0.0.1:port" over a plain TCP socket (HTTP/1.0, so the
// server closes the connection after the body).
HttpResponse HttpGet(const std::string& address, const std::string& path) {
  HttpResponse r;
  const size_t colon = address.rfind(':');
  const int fd = ::socket(AF_INET, SOCK_STREAM, 0);
  if (fd < 0 || colon == std::string::npos) return r;
  sockaddr_in sa{};
  sa.sin_family = AF_INET;
  sa.sin_port =
      htons(static_cast<uint16_t>(std::stoi(address.substr(colon + 1))));
  ::inet_pton(AF_INET, address.substr(0, colon).c_str(), &sa.sin_addr);
  timeval tv{5, 0};
  ::setsockopt(fd, SOL_SOCKET, SO_RCVTIMEO, &tv, sizeof(tv));
  if (::connect(fd, reinterpret_cast<sockaddr*>(&sa), sizeof(sa)) != 0) {
    ::close(fd);
    return r;
  }
  const std::string req = "GET " + path + " HTTP/1.0\r\nHost: " + address +
                          "\r\nAccept: text/plain\r\n\r\n";
  (void)!::write(fd, req.data(), req.size());
  std::string raw;
  char buf[8192];
  ssize_t n;
  while ((n = ::read(fd, buf, sizeof(buf))) > 0) raw.append(buf, n);
  ::close(fd);
  const size_t end = raw.find("\r\n\r\n");
  if (raw.rfind("HTTP/1.", 0) != 0 || end == std::string::npos) return r;
  r.status = std::atoi(raw.c_str() + raw.find(' ') + 1);
  r.headers = raw.substr(0, end);
  for (char& c : r.headers) c = static_cast<char>(std::tolower(c));
  r.body = raw.substr(end + 4);
  return r;
}

// The value of one sample line ("name{labels} value"), or -1 if absent.
double Sample(const std::string& body, const std::string& series) {
  const std::string key = "\n" + series + " ";
  const size_t at = ("\n" + body).find(key);
  if (at == std::string::npos) return -1;
  return std::atof(body.c_str() + at + key.size() - 1);
}

// grpc.health.v1.Health/Check{service} through a generic stub (no
// generated code for health.proto); the serialised response in `response`.
grpc::Status HealthCheck(const std::string& address, const std::string& service,
                         std::string* response) {
  auto ch = grpc::CreateChannel(address, grpc::InsecureChannelCredentials());
  grpc::GenericStub stub(ch);
  grpc::CompletionQueue cq;
  grpc::ClientContext ctx;
  ctx.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(5));
  // HealthCheckRequest: field 1 (service), length-delimited.
  std::string req;
  if (!service.empty()) {
    req.push_back(0x0a);
    req.push_back(static_cast<char>(service.size()));
    req += service;
  }
  grpc::Slice slice(req);
  grpc::ByteBuffer request(&slice, 1), resp;
  auto call =
      stub.PrepareUnaryCall(&ctx, "/grpc.health.v1.Health/Check", request, &cq);
  call->StartCall();
  grpc::Status status;
  call->Finish(&resp, &status, reinterpret_cast<void*>(1));
  void* tag;
  bool ok;
  cq.Next(&tag, &ok);
  std::vector<grpc::Slice> slices;
  (void)resp.Dump(&slices);
  response->clear();
  for (const auto& s : slices)
    response->append(reinterpret_cast<const char*>(s.begin()), s.size());
  return status;
}

class MtcoordEndpointsTest : public ::testing::Test {
 protected:
  void SetUp() override {
    ASSERT_OK_AND_ASSIGN(dir_, mtmarl::MakeTempDir("mtcoord_endpoints_test"));
    token_file_ = dir_ + "/token";
    std::ofstream(token_file_) << kToken << "\n";
    ::chmod(token_file_.c_str(), 0600);
    ASSERT_TRUE(coord_.Start(dir_ + "/data", token_file_))
        << "mtcoord did not print both addresses";
  }
  void TearDown() override {
    if (!::testing::Test::HasFailure()) (void)mtmarl::RemoveAll(dir_);
  }
  std::string dir_, token_file_;
  Coordinator coord_;
};

TEST_F(MtcoordEndpointsTest, MetricsAreServedOverHttpAndFollowTheCoordinator) {
  HttpResponse r = HttpGet(coord_.metrics_address(), "/metrics");
  ASSERT_EQ(r.status, 200) << coord_.metrics_address() << "\n" << r.headers;
  // The Prometheus text exposition format (prometheus-cpp 1.0 labels it
  // "text/plain; charset=utf-8").
  EXPECT_THAT(r.headers, ContainsRegex("\ncontent-type: text/plain"));
  for (const char* family :
       {"# TYPE mtcoord_jobs gauge", "# TYPE mtcoord_queue_depth gauge",
        "# TYPE mtcoord_workers_alive gauge",
        "# TYPE mtcoord_leases_expired_total counter"}) {
    EXPECT_THAT(r.body, HasSubstr(family));
  }
  EXPECT_EQ(Sample(r.body, "mtcoord_jobs{state=\"QUEUED\"}"), 0) << r.body;
  EXPECT_EQ(Sample(r.body, "mtcoord_workers_alive"), 0) << r.body;
  EXPECT_EQ(HttpGet(coord_.metrics_address(), "/nope").status, 404);

  // A sweep of one collect, one train and one eval job, and a worker that
  // registers (takes the collect job and keeps it).
  mtmarl::rpc::Config cc;
  cc.address = coord_.grpc_address();
  cc.token = kToken;
  ASSERT_OK_AND_ASSIGN(auto client, mtmarl::rpc::Client::Create(cc));
  mtmarl::v1::SubmitRequest sub;
  sub.set_spec_yaml(
      "name: endpoints\nenv: lbf\nalgorithms: [bc]\nseeds: [0]\n"
      "train_tasks: [8x8-2p-2f]\ntest_tasks: [12x12-4p-5f]\n"
      "dataset: {rollouts: 2, quality: all}\n"
      "eval: {episodes: 4, checkpoint: best, on: [test]}\n");
  ASSERT_OK_AND_ASSIGN(auto submitted, client->Submit(sub));
  const int jobs = submitted.num_collect_jobs() + submitted.num_train_jobs() +
                   submitted.num_eval_jobs();
  ASSERT_EQ(jobs, 3);
  mtmarl::v1::SynchronizeRequest sync;
  sync.mutable_worker()->set_worker_id("w1");
  sync.mutable_worker()->add_queues("cpu");
  ASSERT_OK_AND_ASSIGN(auto lease, client->Synchronize(sync));
  ASSERT_TRUE(lease.has_assignment());

  // The gauges are refreshed by the reaper (every 100 ms here).
  std::string body;
  double queued = -1, blocked = -1, leased = -1, alive = -1;
  for (int i = 0; i < 100; ++i) {
    body = HttpGet(coord_.metrics_address(), "/metrics").body;
    queued = Sample(body, "mtcoord_jobs{state=\"QUEUED\"}");
    blocked = Sample(body, "mtcoord_jobs{state=\"BLOCKED\"}");
    leased = Sample(body, "mtcoord_jobs{state=\"LEASED\"}") +
             Sample(body, "mtcoord_jobs{state=\"RUNNING\"}");
    alive = Sample(body, "mtcoord_workers_alive");
    if (leased == 1 && alive == 1) break;
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
  }
  EXPECT_EQ(leased, 1) << body;
  EXPECT_EQ(queued + blocked, jobs - 1) << body;
  EXPECT_EQ(alive, 1) << body;
  // The RPCs this test made, counted by method and code (0 = OK).
  EXPECT_EQ(Sample(body, "mtcoord_rpcs_total{code=\"0\",method=\"Submit\"}"), 1)
      << body;
  EXPECT_GE(
      Sample(body, "mtcoord_rpcs_total{code=\"0\",method=\"Synchronize\"}"), 1)
      << body;
  EXPECT_EQ(
      Sample(body, "mtcoord_rpc_duration_seconds_count{method=\"Submit\"}"), 1)
      << body;
  EXPECT_EQ(coord_.Stop(), 0);
}

TEST_F(MtcoordEndpointsTest, HealthAnswersAnotherProcessWithoutAToken) {
  std::string resp;
  grpc::Status st = HealthCheck(coord_.grpc_address(), "", &resp);
  ASSERT_TRUE(st.ok()) << st.error_code() << " " << st.error_message();
  // HealthCheckResponse{status: SERVING}: field 1, varint 1.
  EXPECT_EQ(resp, std::string("\x08\x01", 2));
  st = HealthCheck(coord_.grpc_address(), "no.such.Service", &resp);
  EXPECT_EQ(st.error_code(), grpc::StatusCode::NOT_FOUND) << st.error_message();
  // The Coordinator itself does require the token.
  mtmarl::rpc::Config cc;
  cc.address = coord_.grpc_address();
  ASSERT_OK_AND_ASSIGN(auto no_token, mtmarl::rpc::Client::Create(cc));
  EXPECT_EQ(no_token->GetServerInfo().status().code(),
            absl::StatusCode::kUnauthenticated);
  EXPECT_EQ(coord_.Stop(), 0);
}

}  // namespace

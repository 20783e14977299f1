// R5 (docs/reliability.md): authentication and TLS of a real mtcoord process.
// - Every RPC of every mtmarl.v1 service (enumerated from the descriptors, so
//   a new RPC is covered automatically) without a token and with a wrong one
//   is UNAUTHENTICATED; the worker token on an admin RPC is
//   PERMISSION_DENIED; the right token passes authentication.
// - End to end: mtctl with no / a wrong token exits 2 with one line, with the
//   worker token cannot submit; an mtworker with a wrong token gets no work,
//   one with the worker token runs it.
// - TLS (a self-signed certificate made with the openssl CLI): mtctl and
//   mtworker work through it; plaintext to the TLS port and TLS with the wrong
//   CA fail cleanly (exit 2, one line, no hang).
#include <signal.h>
#include <sys/stat.h>

#include <algorithm>
#include <chrono>
#include <fstream>
#include <set>
#include <thread>

#include "common/file_util.h"
#include "gmock/gmock.h"
#include "google/protobuf/descriptor.h"
#include "grpcpp/generic/generic_stub.h"
#include "grpcpp/grpcpp.h"
#include "gtest/gtest.h"
#include "mtmarl/v1/artifacts.grpc.pb.h"
#include "mtmarl/v1/coordinator.grpc.pb.h"
#include "mtmarl/v1/worker.grpc.pb.h"
#include "tests/reliability/rel_util.h"

namespace mtmarl::rel {
namespace {

using json = nlohmann::json;
using ::testing::HasSubstr;

const std::set<std::string> kAdminOnly = {"Submit", "Cancel", "Pause",
                                          "Resume", "Retry",  "CollectGarbage"};

std::vector<std::pair<std::string, std::string>> AllMethods() {
  std::vector<std::pair<std::string, std::string>> out;
  // Reached through a message of each file, so the descriptors are linked.
  const google::protobuf::ServiceDescriptor* services[] = {
      v1::SubmitRequest::descriptor()->file()->FindServiceByName("Coordinator"),
      v1::SynchronizeRequest::descriptor()->file()->FindServiceByName(
          "WorkerService"),
      v1::UploadChunk::descriptor()->file()->FindServiceByName(
          "ArtifactService")};
  for (const auto* d : services) {
    if (d == nullptr) continue;
    for (int i = 0; i < d->method_count(); ++i)
      out.emplace_back("/" + d->full_name() + "/" + d->method(i)->name(),
                       d->method(i)->name());
  }
  return out;
}

bool Await(grpc::CompletionQueue* cq, void* want) {
  void* tag = nullptr;
  bool ok = false;
  while (cq->Next(&tag, &ok)) {
    if (tag == want) return ok;
  }
  return false;
}

// One call of any shape (unary or streaming) with an empty request message.
grpc::Status RawCall(const std::shared_ptr<grpc::Channel>& channel,
                     const std::string& method, const std::string& token) {
  grpc::GenericStub stub(channel);
  grpc::ClientContext ctx;
  if (!token.empty()) ctx.AddMetadata("authorization", "Bearer " + token);
  ctx.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(10));
  grpc::CompletionQueue cq;
  auto call = stub.PrepareCall(&ctx, method, &cq);
  int tags[5];
  call->StartCall(&tags[0]);
  grpc::Status status;
  if (Await(&cq, &tags[0])) {
    grpc::Slice empty("");
    grpc::ByteBuffer req(&empty, 1);
    call->Write(req, &tags[1]);
    if (Await(&cq, &tags[1])) {
      call->WritesDone(&tags[2]);
      Await(&cq, &tags[2]);
    }
    grpc::ByteBuffer resp;
    call->Read(&resp, &tags[3]);
    Await(&cq, &tags[3]);
  }
  call->Finish(&status, &tags[4]);
  Await(&cq, &tags[4]);
  cq.Shutdown();
  void* t;
  bool ok;
  while (cq.Next(&t, &ok)) {
  }
  return status;
}

// mtctl's own error lines ("mtctl: ..."); gRPC's C core may add log lines of
// its own (see docs/reliability.md, R5 findings).
int MtctlLines(const std::string& err) {
  int n = 0;
  size_t at = 0;
  while (at < err.size()) {
    size_t end = err.find('\n', at);
    if (end == std::string::npos) end = err.size();
    if (err.compare(at, 6, "mtctl:") == 0) ++n;
    at = end + 1;
  }
  return n;
}

void WriteSecret(const std::string& path, const std::string& text) {
  std::ofstream(path) << text << "\n";
  ::chmod(path.c_str(), 0600);
}

class AuthTlsTest : public ::testing::Test {
 protected:
  void SetUp() override {
    auto dir = MakeTempDir("rel-r5");
    ASSERT_TRUE(dir.ok());
    root_ = *dir;
    ::setenv("HOME", root_.c_str(), 1);
    ::unsetenv("MTCTL_TOKEN");
    ::unsetenv("MTCTL_TOKEN_FILE");
    ::unsetenv("MTMARL_COORD_TOKEN");
    admin_ = root_ + "/admin.token";
    worker_ = root_ + "/worker.token";
    wrong_ = root_ + "/wrong.token";
    WriteSecret(admin_, "admin-token-0123456789abcdef");
    WriteSecret(worker_, "worker-token-0123456789abcdef");
    WriteSecret(wrong_, "not-the-token-0123456789abcd");
  }
  void TearDown() override {
    for (auto* c : {&worker_proc_, &coord_}) {
      c->Signal(SIGTERM);
      c->Wait(10);
    }
    if (!HasFailure()) (void)RemoveAll(root_);
  }
  std::string Ctl(const std::vector<std::string>& args, e2e::RunResult* r,
                  const std::vector<std::string>& global = {}) {
    std::vector<std::string> argv = {e2e::Bin("mtctl"), "--coordinator", addr_,
                                     "--timeout", "5"};
    argv.insert(argv.end(), global.begin(), global.end());
    argv.insert(argv.end(), args.begin(), args.end());
    *r = e2e::RunProgram(argv, 60);
    return r->out;
  }
  std::string Submit(const std::vector<std::string>& global) {
    const std::string file = root_ + "/sweep.yaml";
    std::ofstream(file)
        << "name: r5\nenv: lbf\nalgorithms: [bc]\nseeds: [0]\n"
           "train_tasks: [8x8-2p-2f]\ntest_tasks: [12x12-4p-5f]\n"
           "dataset: {rollouts: 2, quality: all}\n"
           "collect: {episodes_per_rollout: 1}\n";
    e2e::RunResult r;
    std::vector<std::string> argv = {"--format", "json", "submit", file};
    Ctl(argv, &r, global);
    EXPECT_EQ(r.exit_code, 0) << r.err;
    json j = json::parse(r.out, nullptr, false);
    return j.is_object() ? j["sweep_id"].get<std::string>() : "";
  }
  std::string CollectState(const std::string& sweep,
                           const std::vector<std::string>& global) {
    e2e::RunResult r;
    Ctl({"--format", "json", "jobs", "--sweep", sweep, "--kind", "collect"}, &r,
        global);
    json j = json::parse(r.out, nullptr, false);
    if (!j.is_array() || j.empty()) return "";
    return j[0]["state"];
  }

  std::string root_, addr_, admin_, worker_, wrong_;
  Child coord_, worker_proc_;
};

TEST_F(AuthTlsTest, EveryRpcChecksTheToken) {
  addr_ =
      StartCoord(&coord_, root_ + "/coord", "127.0.0.1:0", root_ + "/coord.log",
                 {"--token-file", admin_, "--worker-token-file", worker_});
  ASSERT_FALSE(addr_.empty()) << Tail(root_ + "/coord.log");
  auto channel = grpc::CreateChannel(addr_, grpc::InsecureChannelCredentials());
  const auto methods = AllMethods();
  ASSERT_GE(methods.size(), 25u);  // 16 + 5 + 4 today
  const std::string admin_token = "admin-token-0123456789abcdef";
  const std::string worker_token = "worker-token-0123456789abcdef";
  for (const auto& [path, name] : methods) {
    SCOPED_TRACE(path);
    EXPECT_EQ(RawCall(channel, path, "").error_code(),
              grpc::StatusCode::UNAUTHENTICATED);
    EXPECT_EQ(
        RawCall(channel, path, "wrong-token-0123456789abcdef").error_code(),
        grpc::StatusCode::UNAUTHENTICATED);
    const grpc::Status as_worker = RawCall(channel, path, worker_token);
    if (kAdminOnly.count(name)) {
      EXPECT_EQ(as_worker.error_code(), grpc::StatusCode::PERMISSION_DENIED);
    } else {
      EXPECT_NE(as_worker.error_code(), grpc::StatusCode::UNAUTHENTICATED);
      EXPECT_NE(as_worker.error_code(), grpc::StatusCode::PERMISSION_DENIED);
    }
    const grpc::Status as_admin = RawCall(channel, path, admin_token);
    EXPECT_NE(as_admin.error_code(), grpc::StatusCode::UNAUTHENTICATED)
        << as_admin.error_message();
    EXPECT_NE(as_admin.error_code(), grpc::StatusCode::PERMISSION_DENIED)
        << as_admin.error_message();
  }
  // Health stays open by design (probes carry no token).
  EXPECT_TRUE(RawCall(channel, "/grpc.health.v1.Health/Check", "").ok());

  // mtctl: no token, a wrong one -> exit 2, one line.
  for (const std::vector<std::string>& global :
       {std::vector<std::string>{}, {"--token-file", wrong_}}) {
    e2e::RunResult r;
    Ctl({"jobs"}, &r, global);
    EXPECT_EQ(r.exit_code, 2) << r.err;
    EXPECT_EQ(MtctlLines(r.err), 1) << r.err;
  }
  // The worker token may read but not submit.
  e2e::RunResult r;
  Ctl({"jobs"}, &r, {"--token-file", worker_});
  EXPECT_EQ(r.exit_code, 0) << r.err;
  const std::string file = root_ + "/s.yaml";
  std::ofstream(file) << "name: x\nenv: lbf\nalgorithms: [bc]\n"
                         "train_tasks: [8x8-2p-2f]\n";
  Ctl({"submit", file}, &r, {"--token-file", worker_});
  EXPECT_NE(r.exit_code, 0);
  EXPECT_THAT(r.err,
              ::testing::AnyOf(HasSubstr("permission"), HasSubstr("PERMISSION"),
                               HasSubstr("admin")))
      << r.err;

  // mtworker with a wrong token gets nothing; with the worker token it works.
  const std::string sweep = Submit({"--token-file", admin_});
  ASSERT_FALSE(sweep.empty());
  ASSERT_TRUE(StartWorker(&worker_proc_, addr_, "bad", root_ + "/cache-bad",
                          root_ + "/bad.log", "cpu", {"--token-file", wrong_}));
  std::this_thread::sleep_for(std::chrono::seconds(3));
  EXPECT_EQ(CollectState(sweep, {"--token-file", admin_}), "QUEUED");
  worker_proc_.Signal(SIGKILL);
  ASSERT_TRUE(StartWorker(&worker_proc_, addr_, "good", root_ + "/cache-good",
                          root_ + "/good.log", "cpu",
                          {"--token-file", worker_}));
  EXPECT_TRUE(e2e::WaitFor(
      [&] {
        return CollectState(sweep, {"--token-file", admin_}) == "SUCCEEDED";
      },
      60))
      << Tail(root_ + "/good.log");
}

TEST_F(AuthTlsTest, TlsWorksAndPlaintextToTlsFailsCleanly) {
  const std::string cert = root_ + "/cert.pem", key = root_ + "/key.pem";
  e2e::RunResult gen = e2e::RunProgram(
      {"/usr/bin/openssl", "req", "-x509", "-newkey", "rsa:2048", "-nodes",
       "-keyout", key, "-out", cert, "-days", "2", "-subj", "/CN=localhost",
       "-addext", "subjectAltName=IP:127.0.0.1,DNS:localhost"},
      60);
  ASSERT_EQ(gen.exit_code, 0) << gen.err;
  ::chmod(key.c_str(), 0600);
  // A second, unrelated CA for the wrong-CA case.
  const std::string other = root_ + "/other.pem";
  gen = e2e::RunProgram(
      {"/usr/bin/openssl", "req", "-x509", "-newkey", "rsa:2048", "-nodes",
       "-keyout", root_ + "/other.key", "-out", other, "-days", "2", "-subj",
       "/CN=localhost", "-addext", "subjectAltName=IP:127.0.0.1"},
      60);
  ASSERT_EQ(gen.exit_code, 0) << gen.err;

  addr_ = StartCoord(
      &coord_, root_ + "/coord", "127.0.0.1:0", root_ + "/coord.log",
      {"--token-file", admin_, "--tls-cert", cert, "--tls-key", key});
  ASSERT_FALSE(addr_.empty()) << Tail(root_ + "/coord.log");
  const std::vector<std::string> tls = {"--tls-ca", cert, "--token-file",
                                        admin_};
  e2e::RunResult r;
  Ctl({"status"}, &r, tls);
  EXPECT_EQ(r.exit_code, 0) << r.err;

  // Plaintext mtctl to the TLS port: exit 2, one line, well within the limit.
  const auto t0 = std::chrono::steady_clock::now();
  Ctl({"jobs"}, &r, {"--token-file", admin_});
  const double took =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - t0)
          .count();
  EXPECT_EQ(r.exit_code, 2) << r.err;
  EXPECT_EQ(MtctlLines(r.err), 1) << r.err;
  // Only mtctl's line (gRPC's own log lines are folded into it), naming the
  // likely cause.
  EXPECT_EQ(std::count(r.err.begin(), r.err.end(), '\n'), 1) << r.err;
  EXPECT_THAT(r.err, HasSubstr("pass --tls-ca")) << r.err;
  EXPECT_LT(took, 30);
  // Raw plaintext gRPC: UNAVAILABLE, not a hang or a crash of the server.
  auto plain = grpc::CreateChannel(addr_, grpc::InsecureChannelCredentials());
  const grpc::Status st = RawCall(plain, "/mtmarl.v1.Coordinator/GetServerInfo",
                                  "admin-token-0123456789abcdef");
  EXPECT_EQ(st.error_code(), grpc::StatusCode::UNAVAILABLE)
      << st.error_message();
  // A CA that did not sign the server's certificate: refused.
  Ctl({"jobs"}, &r, {"--tls-ca", other, "--token-file", admin_});
  EXPECT_EQ(r.exit_code, 2) << r.err;
  EXPECT_EQ(MtctlLines(r.err), 1) << r.err;
  EXPECT_EQ(std::count(r.err.begin(), r.err.end(), '\n'), 1) << r.err;
  EXPECT_THAT(r.err, HasSubstr("TLS handshake")) << r.err;
  // The server is still fine, and a TLS worker runs a job end to end.
  ASSERT_TRUE(coord_.Alive());
  const std::string sweep = Submit(tls);
  ASSERT_FALSE(sweep.empty());
  ASSERT_TRUE(StartWorker(&worker_proc_, addr_, "tls", root_ + "/cache",
                          root_ + "/w.log", "cpu",
                          {"--tls-ca", cert, "--token-file", admin_}));
  EXPECT_TRUE(
      e2e::WaitFor([&] { return CollectState(sweep, tls) == "SUCCEEDED"; }, 60))
      << Tail(root_ + "/w.log");
}

}  // namespace
}  // namespace mtmarl::rel

// Integration tests: a real CoordServer on 127.0.0.1 (ephemeral port), a real
// SQLite file, the real C++ client. Timing-sensitive cases use short leases
// (heartbeat 100 ms, TTL 400 ms) and bounded waits, never fixed sleeps as
// assertions.
#include <chrono>
#include <cstdlib>
#include <memory>
#include <string>
#include <thread>

#include "common/file_util.h"
#include "common/sha256.h"
#include "common/status_matchers.h"
#include "gmock/gmock.h"
#include "grpcpp/generic/generic_stub.h"
#include "grpcpp/grpcpp.h"
#include "gtest/gtest.h"
#include "rpc/artifacts.h"
#include "rpc/client.h"
#include "server/service/auth.h"
#include "server/service/metrics.h"
#include "server/service/server.h"
#include "server/sweep/task_catalog.h"

namespace mtmarl::service {
namespace {

using ::mtmarl::testing::StatusIs;
using ::testing::ContainsRegex;
using ::testing::HasSubstr;
using ::testing::Not;

const sweep::TaskCatalog& Catalog() {
  static const sweep::StaticTaskCatalog catalog({
      {"lbf/8x8-2p-2f", "train"},
      {"lbf/10x10-3p-3f", "train"},
      {"lbf/12x12-4p-5f", "test"},
  });
  return catalog;
}

constexpr const char* kSweep = R"(name: it
env: lbf
algorithms: [oryx]
seeds: [0]
train_tasks: [8x8-2p-2f]
dataset: {rollouts: 4}
retries: {errors: 1, lost: 2}
)";

const std::string kAdminToken = "admin-token-0123456789abcdef";
const std::string kWorkerToken = "worker-token-0123456789abcdef";

class ServiceTest : public ::testing::Test {
 protected:
  void SetUp() override {
    ASSERT_OK_AND_ASSIGN(dir_, MakeTempDir("coord_service_test"));
  }
  void TearDown() override {
    server_.reset();
    RemoveAll(dir_).IgnoreError();
  }
  ServerConfig Config() {
    ServerConfig c;
    c.data_dir = dir_ + "/data";
    c.listen = "127.0.0.1:0";
    c.heartbeat_interval_ms = 100;
    c.lease_ttl_ms = 400;
    c.long_poll_ms = 2000;
    c.reaper_interval_ms = 50;
    c.backoff_base_ms = 10;
    c.backoff_max_ms = 20;
    c.catalog = &Catalog();
    return c;
  }
  void StartServer(ServerConfig c) {
    auto s = CoordServer::Start(c);
    ASSERT_TRUE(s.ok()) << s.status();
    server_ = std::move(*s);
  }
  std::shared_ptr<rpc::Client> Client(const std::string& token = "") {
    rpc::Config cc;
    cc.address = server_->address();
    cc.token = token;
    cc.deadline_s = 10;
    auto c = rpc::Client::Create(cc);
    EXPECT_TRUE(c.ok()) << c.status();
    return std::move(*c);
  }
  v1::SynchronizeRequest Idle(const std::string& id, const std::string& queue,
                              int wait_ms = 0) {
    v1::SynchronizeRequest r;
    r.mutable_worker()->set_worker_id(id);
    r.mutable_worker()->add_queues(queue);
    r.set_max_wait_ms(wait_ms);
    return r;
  }
  v1::Assignment MustLease(rpc::Client* c, const std::string& queue) {
    auto r = c->Synchronize(Idle("w-" + queue, queue, 2000));
    EXPECT_TRUE(r.ok()) << r.status();
    EXPECT_TRUE(r->has_assignment()) << r->DebugString();
    return r->assignment();
  }
  absl::StatusOr<v1::SynchronizeResponse> Beat(rpc::Client* c,
                                               const v1::Assignment& a) {
    v1::SynchronizeRequest r = Idle("w", "cpu");
    *r.mutable_lease() = a.lease();
    r.mutable_progress()->set_step(1);
    return c->Synchronize(r);
  }
  void SubmitSweep(rpc::Client* c) {
    v1::SubmitRequest req;
    req.set_spec_yaml(kSweep);
    ASSERT_OK_AND_ASSIGN(auto resp, c->Submit(req));
    ASSERT_EQ(resp.new_jobs(), 3);
  }
  std::string JobState(rpc::Client* c, const std::string& id) {
    v1::GetJobRequest req;
    req.set_job_id(id);
    v1::JobDetail d;
    EXPECT_OK(c->Call(&v1::Coordinator::Stub::GetJob, req, &d, "GetJob"));
    return v1::JobState_Name(d.job().state());
  }
  // Polls until `pred` holds or 5 s pass.
  template <typename F>
  bool Eventually(F pred) {
    for (int i = 0; i < 250; ++i) {
      if (pred()) return true;
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
    return pred();
  }

  std::string dir_;
  std::unique_ptr<CoordServer> server_;
};

// Generic unary call (for grpc.health.v1 without generated code).
grpc::Status GenericUnary(const std::shared_ptr<grpc::Channel>& ch,
                          const std::string& method, const std::string& request,
                          std::string* response) {
  grpc::GenericStub stub(ch);
  grpc::CompletionQueue cq;
  grpc::ClientContext ctx;
  ctx.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(5));
  grpc::Slice slice(request);
  grpc::ByteBuffer req(&slice, 1), resp;
  auto call = stub.PrepareUnaryCall(&ctx, method, req, &cq);
  call->StartCall();
  grpc::Status status;
  call->Finish(&resp, &status, reinterpret_cast<void*>(1));
  void* tag;
  bool ok;
  cq.Next(&tag, &ok);
  std::vector<grpc::Slice> slices;
  resp.Dump(&slices);
  response->clear();
  for (const auto& s : slices)
    response->append(reinterpret_cast<const char*>(s.begin()), s.size());
  return status;
}

// Reflection (v1alpha) over a generic stream: one
// ServerReflectionRequest{list_services: ""} (field 7); `text` gets the bytes
// of every answer. Returns the call's final status.
grpc::Status ReflectionListServices(const std::shared_ptr<grpc::Channel>& ch,
                                    const std::string& token,
                                    std::string* text) {
  grpc::GenericStub stub(ch);
  grpc::CompletionQueue cq;
  grpc::ClientContext ctx;
  ctx.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(5));
  if (!token.empty()) ctx.AddMetadata("authorization", "Bearer " + token);
  auto call = stub.PrepareCall(
      &ctx, "/grpc.reflection.v1alpha.ServerReflection/ServerReflectionInfo",
      &cq);
  void* tag;
  bool ok;
  call->StartCall(reinterpret_cast<void*>(1));
  cq.Next(&tag, &ok);
  grpc::Slice slice(std::string("\x3a\x00", 2));
  grpc::ByteBuffer req(&slice, 1), out;
  call->Write(req, reinterpret_cast<void*>(2));
  cq.Next(&tag, &ok);
  call->Read(&out, reinterpret_cast<void*>(3));
  cq.Next(&tag, &ok);
  if (ok) {
    std::vector<grpc::Slice> slices;
    out.Dump(&slices);
    for (const auto& s : slices)
      text->append(reinterpret_cast<const char*>(s.begin()), s.size());
  }
  call->WritesDone(reinterpret_cast<void*>(4));
  cq.Next(&tag, &ok);
  grpc::Status st;
  call->Finish(&st, reinterpret_cast<void*>(5));
  while (cq.Next(&tag, &ok) && tag != reinterpret_cast<void*>(5)) {
  }
  return st;
}

TEST_F(ServiceTest, HealthAnswersWithoutTokenAndReflectionNeedsIt) {
  ServerConfig c = Config();
  c.admin_token = kAdminToken;
  c.worker_token = kWorkerToken;
  StartServer(c);
  auto ch = grpc::CreateChannel(server_->address(),
                                grpc::InsecureChannelCredentials());
  std::string resp;
  // HealthCheckRequest{service: ""} is empty; SERVING = field 1 varint 1.
  ASSERT_TRUE(GenericUnary(ch, "/grpc.health.v1.Health/Check", "", &resp).ok());
  EXPECT_EQ(resp, std::string("\x08\x01", 2));
  // Reflection without a token (or with a wrong one): UNAUTHENTICATED and
  // nothing of the schema.
  for (const std::string token : {"", "wrong-token-0123456789"}) {
    std::string text;
    grpc::Status st = ReflectionListServices(ch, token, &text);
    EXPECT_EQ(st.error_code(), grpc::StatusCode::UNAUTHENTICATED)
        << "token '" << token << "': " << st.error_message();
    EXPECT_THAT(text, Not(HasSubstr("mtmarl.v1")));
  }
  // With the admin or the worker token: answered.
  for (const std::string token : {kAdminToken, kWorkerToken}) {
    std::string text;
    grpc::Status st = ReflectionListServices(ch, token, &text);
    EXPECT_TRUE(st.ok()) << st.error_message();
    EXPECT_THAT(text, HasSubstr("mtmarl.v1.Coordinator"));
    EXPECT_THAT(text, HasSubstr("mtmarl.v1.WorkerService"));
    EXPECT_THAT(text, HasSubstr("mtmarl.v1.ArtifactService"));
  }
}

TEST_F(ServiceTest, ReflectionAnswersWithoutTokenWhenAuthIsOff) {
  StartServer(Config());
  auto ch = grpc::CreateChannel(server_->address(),
                                grpc::InsecureChannelCredentials());
  std::string text;
  grpc::Status st = ReflectionListServices(ch, "", &text);
  EXPECT_TRUE(st.ok()) << st.error_message();
  EXPECT_THAT(text, HasSubstr("mtmarl.v1.Coordinator"));
}

TEST_F(ServiceTest, AuthOnRequiresTheTokenAndSeparatesRoles) {
  ServerConfig c = Config();
  c.admin_token = kAdminToken;
  c.worker_token = kWorkerToken;
  StartServer(c);
  EXPECT_THAT(
      Client()->GetServerInfo(),
      StatusIs(absl::StatusCode::kUnauthenticated, HasSubstr("MTCTL_TOKEN")));
  EXPECT_THAT(Client("wrong-token-0123456789")->GetServerInfo(),
              StatusIs(absl::StatusCode::kUnauthenticated));
  EXPECT_OK(Client(kAdminToken)->GetServerInfo());
  auto worker = Client(kWorkerToken);
  EXPECT_OK(worker->GetServerInfo());
  EXPECT_OK(worker->Synchronize(Idle("w", "cpu")));
  v1::SubmitRequest req;
  req.set_spec_yaml(kSweep);
  EXPECT_THAT(worker->Submit(req),
              StatusIs(absl::StatusCode::kPermissionDenied));
  EXPECT_OK(Client(kAdminToken)->Submit(req));
}

// RFC 7235 section 2.1: the auth scheme is case-insensitive.
TEST(AuthorizerTest, BearerSchemeIsCaseInsensitive) {
  const Authorizer auth(kAdminToken, "");
  for (const std::string scheme :
       {"Bearer ", "bearer ", "BEARER ", "bEaReR "}) {
    const std::string value = scheme + kAdminToken;
    const std::multimap<grpc::string_ref, grpc::string_ref> md{
        {"authorization", value}};
    EXPECT_TRUE(auth.Check(md, Role::kAdmin).ok()) << scheme;
  }
  const std::string basic = "Basic " + kAdminToken;
  const std::multimap<grpc::string_ref, grpc::string_ref> md{
      {"authorization", basic}};
  EXPECT_EQ(auth.Check(md, Role::kAdmin).error_code(),
            grpc::StatusCode::UNAUTHENTICATED);
}

TEST_F(ServiceTest, AuthOffOnLoopbackAndRefusedBeyondIt) {
  StartServer(Config());
  EXPECT_OK(Client()->GetServerInfo());
  ServerConfig open = Config();
  open.data_dir = dir_ + "/other";
  open.listen = "0.0.0.0:0";
  EXPECT_THAT(CoordServer::Start(open),
              StatusIs(absl::StatusCode::kFailedPrecondition,
                       HasSubstr("without a bearer token")));
  open.admin_token = kAdminToken;
  EXPECT_THAT(
      CoordServer::Start(open),
      StatusIs(absl::StatusCode::kFailedPrecondition, HasSubstr("clear text")));
}

TEST_F(ServiceTest, TlsAndMutualTls) {
  const std::string key = dir_ + "/key.pem", cert = dir_ + "/cert.pem";
  const std::string cmd =
      "openssl req -x509 -newkey rsa:2048 -nodes -keyout " + key + " -out " +
      cert +
      " -days 1 -subj /CN=localhost -addext "
      "subjectAltName=DNS:localhost,IP:127.0.0.1 >/dev/null 2>&1";
  if (std::system(cmd.c_str()) != 0)
    GTEST_SKIP() << "openssl CLI not available";
  ServerConfig c = Config();
  c.tls_cert_file = cert;
  c.tls_key_file = key;
  c.tls_client_ca_file = cert;  // self-signed: the cert is its own CA
  c.require_client_cert = true;
  StartServer(c);
  rpc::Config cc;
  cc.address = server_->address();
  cc.tls_ca_file = cert;
  cc.deadline_s = 5;
  ASSERT_OK_AND_ASSIGN(auto no_cert, rpc::Client::Create(cc));
  EXPECT_THAT(no_cert->GetServerInfo(),
              StatusIs(absl::StatusCode::kUnavailable));
  cc.client_cert_file = cert;
  cc.client_key_file = key;
  ASSERT_OK_AND_ASSIGN(auto with_cert, rpc::Client::Create(cc));
  EXPECT_OK(with_cert->GetServerInfo());
  // A plaintext client cannot talk to a TLS server.
  EXPECT_THAT(Client()->GetServerInfo(),
              StatusIs(absl::StatusCode::kUnavailable,
                       HasSubstr("the coordinator at " + server_->address())));
}

TEST_F(ServiceTest, SecondCoordinatorOnTheSameDataDirIsRefused) {
  StartServer(Config());
  EXPECT_THAT(CoordServer::Start(Config()),
              StatusIs(absl::StatusCode::kFailedPrecondition,
                       HasSubstr("already owns")));
}

TEST_F(ServiceTest, DryRunCreatesNothingAndBadSweepListsProblems) {
  StartServer(Config());
  auto c = Client();
  v1::SubmitRequest req;
  req.set_spec_yaml(kSweep);
  req.set_dry_run(true);
  ASSERT_OK_AND_ASSIGN(auto dry, c->Submit(req));
  EXPECT_TRUE(dry.dry_run());
  EXPECT_EQ(dry.num_cells(), 1);
  EXPECT_EQ(dry.jobs_size(), 3);
  v1::ListSweepsResponse sweeps;
  ASSERT_OK(c->Call(&v1::Coordinator::Stub::ListSweeps, v1::ListSweepsRequest(),
                    &sweeps, "ListSweeps"));
  EXPECT_EQ(sweeps.sweeps_size(), 0);
  v1::SubmitRequest bad;
  bad.set_file_name("bad.yaml");
  bad.set_spec_yaml(
      "name: b\nenv: lbf\nalgorithms: [oryx]\ndataset: {rollouts: 1}\n"
      "train_tasks: [9x9-2p-2f]\nmodle: {}\n");
  EXPECT_THAT(
      c->Submit(bad),
      StatusIs(absl::StatusCode::kInvalidArgument,
               ::testing::AllOf(
                   HasSubstr("bad.yaml:5:15: train_tasks: unknown task"),
                   HasSubstr("bad.yaml:6:1: unknown key 'modle'"))));
  ASSERT_OK(c->Call(&v1::Coordinator::Stub::ListSweeps, v1::ListSweepsRequest(),
                    &sweeps, "ListSweeps"));
  EXPECT_EQ(sweeps.sweeps_size(), 0);
  // Unknown ids and oversized requests get their codes.
  v1::GetJobRequest gj;
  gj.set_job_id("t-unknown");
  v1::JobDetail d;
  EXPECT_THAT(c->Call(&v1::Coordinator::Stub::GetJob, gj, &d, "GetJob"),
              StatusIs(absl::StatusCode::kNotFound, HasSubstr("t-unknown")));
  v1::GetSweepRequest gs;
  gs.set_sweep("nope");
  v1::Sweep sw;
  EXPECT_THAT(c->Call(&v1::Coordinator::Stub::GetSweep, gs, &sw, "GetSweep"),
              StatusIs(absl::StatusCode::kNotFound));
}

TEST_F(ServiceTest, OversizedMessageIsResourceExhausted) {
  ServerConfig cfg = Config();
  cfg.max_message_bytes = 64 << 10;
  StartServer(cfg);
  v1::SubmitRequest req;
  req.set_spec_yaml(std::string(100 << 10, '#'));
  EXPECT_THAT(Client()->Submit(req),
              StatusIs(absl::StatusCode::kResourceExhausted));
}

TEST_F(ServiceTest, WorkerProtocolEndToEnd) {
  StartServer(Config());
  auto c = Client();
  SubmitSweep(c.get());
  // An idle gpu worker long-polls; train is blocked, so it gets Idle.
  ASSERT_OK_AND_ASSIGN(auto idle, c->Synchronize(Idle("g", "gpu")));
  EXPECT_TRUE(idle.has_idle());
  // Collect.
  v1::Assignment col = MustLease(c.get(), "cpu");
  ASSERT_EQ(col.kind(), v1::COLLECT);
  EXPECT_EQ(col.heartbeat_interval_ms(), 100);
  ASSERT_OK_AND_ASSIGN(auto beat, Beat(c.get(), col));
  ASSERT_TRUE(beat.has_continue_());
  EXPECT_EQ(beat.continue_().state(), v1::RUNNING);
  ASSERT_OK_AND_ASSIGN(
      std::string digest,
      rpc::UploadBytes(*c, "dataset bytes", "dataset", &col.lease()));
  v1::ReportResultRequest rr;
  *rr.mutable_lease() = col.lease();
  rr.set_outcome(v1::ReportResultRequest::SUCCEEDED);
  auto* o = rr.add_outputs();
  o->set_name("dataset");
  o->set_digest(digest);
  ASSERT_OK_AND_ASSIGN(auto res, c->ReportResult(rr));
  EXPECT_EQ(res.state(), v1::SUCCEEDED);
  ASSERT_OK_AND_ASSIGN(auto dup, c->ReportResult(rr));  // idempotent
  EXPECT_TRUE(dup.duplicate());
  // Train: gets the dataset, commits a checkpoint, reports metrics and logs.
  v1::Assignment tr = MustLease(c.get(), "gpu");
  ASSERT_EQ(tr.kind(), v1::TRAIN);
  ASSERT_EQ(tr.inputs_size(), 1);
  EXPECT_EQ(tr.inputs(0).name(), "dataset/lbf/8x8-2p-2f");
  ASSERT_OK_AND_ASSIGN(std::string data,
                       rpc::DownloadBytes(*c, tr.inputs(0).digest()));
  EXPECT_EQ(data, "dataset bytes");
  ASSERT_OK_AND_ASSIGN(
      std::string ck,
      rpc::UploadBytes(*c, "weights", "checkpoint", &tr.lease()));
  v1::CommitCheckpointRequest cr;
  *cr.mutable_lease() = tr.lease();
  cr.set_step(50);
  cr.mutable_artifact()->set_digest(ck);
  cr.set_score(0.7);
  cr.set_has_score(true);
  v1::CommitCheckpointResponse crr;
  ASSERT_OK(c->Call(&v1::WorkerService::Stub::CommitCheckpoint, cr, &crr,
                    "CommitCheckpoint"));
  EXPECT_TRUE(crr.is_best());
  v1::AppendLogsRequest lr;
  *lr.mutable_lease() = tr.lease();
  lr.add_lines("step 50 loss 0.3");
  v1::AppendLogsResponse lresp;
  ASSERT_OK(
      c->Call(&v1::WorkerService::Stub::AppendLogs, lr, &lresp, "AppendLogs"));
  v1::GetJobLogsRequest glr;
  glr.set_job_id(tr.lease().job_id());
  v1::GetJobLogsResponse logs;
  ASSERT_OK(
      c->Call(&v1::Coordinator::Stub::GetJobLogs, glr, &logs, "GetJobLogs"));
  ASSERT_EQ(logs.lines_size(), 1);
  EXPECT_EQ(logs.lines(0).line(), "step 50 loss 0.3");
  rr.Clear();
  *rr.mutable_lease() = tr.lease();
  rr.set_outcome(v1::ReportResultRequest::SUCCEEDED);
  ASSERT_OK(c->ReportResult(rr));
  // Eval: gets the checkpoint, reports results; results query aggregates.
  v1::Assignment ev = MustLease(c.get(), "cpu");
  ASSERT_EQ(ev.kind(), v1::EVAL);
  ASSERT_EQ(ev.inputs_size(), 1);
  EXPECT_EQ(ev.inputs(0).digest(), ck);
  rr.Clear();
  *rr.mutable_lease() = ev.lease();
  rr.set_outcome(v1::ReportResultRequest::SUCCEEDED);
  auto* r = rr.add_results();
  r->set_task("lbf/12x12-4p-5f");
  r->set_split("test");
  r->set_metric("return");
  r->set_value(0.42);
  r->set_episodes(320);
  ASSERT_OK(c->ReportResult(rr));
  v1::QueryResultsRequest q;
  q.set_sweep("it");
  q.set_split("test");
  v1::QueryResultsResponse qr;
  ASSERT_OK(
      c->Call(&v1::Coordinator::Stub::QueryResults, q, &qr, "QueryResults"));
  ASSERT_EQ(qr.rows_size(), 1);
  EXPECT_DOUBLE_EQ(qr.rows(0).mean(), 0.42);
  EXPECT_EQ(qr.rows(0).key().at("algorithm"), "\"oryx\"");
  v1::GetSweepRequest gs;
  gs.set_sweep("it");
  v1::Sweep sw;
  ASSERT_OK(c->Call(&v1::Coordinator::Stub::GetSweep, gs, &sw, "GetSweep"));
  EXPECT_EQ(sw.status(), "succeeded");
  v1::ListWorkersResponse workers;
  ASSERT_OK(c->Call(&v1::Coordinator::Stub::ListWorkers,
                    v1::ListWorkersRequest(), &workers, "ListWorkers"));
  EXPECT_GE(workers.workers_size(), 2);
}

TEST_F(ServiceTest, LongPollReturnsAsSoonAsWorkArrives) {
  StartServer(Config());
  auto c = Client();
  const auto t0 = std::chrono::steady_clock::now();
  std::thread submitter([&] {
    std::this_thread::sleep_for(std::chrono::milliseconds(300));
    SubmitSweep(c.get());
  });
  ASSERT_OK_AND_ASSIGN(auto r, c->Synchronize(Idle("w", "cpu", 5000)));
  const double waited =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - t0)
          .count();
  submitter.join();
  EXPECT_TRUE(r.has_assignment());
  EXPECT_LT(waited, 1.5);  // woken by the submit, not by the 2 s hold
  EXPECT_GE(waited, 0.25);
}

TEST_F(ServiceTest, LeaseExpiryRequeuesAndStaleTokenIsRejected) {
  StartServer(Config());
  auto c = Client();
  SubmitSweep(c.get());
  v1::Assignment a = MustLease(c.get(), "cpu");
  // Silent worker: the reaper (every 50 ms) expires the 400 ms lease.
  ASSERT_TRUE(Eventually(
      [&] { return JobState(c.get(), a.lease().job_id()) == "QUEUED"; }));
  auto late = Beat(c.get(), a);
  EXPECT_THAT(late, StatusIs(absl::StatusCode::kFailedPrecondition,
                             HasSubstr("stale lease")));
  v1::ReportResultRequest rr;
  *rr.mutable_lease() = a.lease();
  rr.set_outcome(v1::ReportResultRequest::SUCCEEDED);
  EXPECT_THAT(c->ReportResult(rr),
              StatusIs(absl::StatusCode::kFailedPrecondition));
  v1::Assignment b = MustLease(c.get(), "cpu");
  EXPECT_EQ(b.lease().job_id(), a.lease().job_id());
  EXPECT_EQ(b.lease().attempt(), 2);
  // Exactly one expiry: the whole sample line (HasSubstr would also accept
  // "... 10").
  EXPECT_THAT(server_->metrics()->Render(),
              ContainsRegex("\nmtcoord_leases_expired_total 1\n"));
}

// A worker restarted under its name (new instance_id) gets its previous
// instance's lease released at its first call, not one lease TTL later.
TEST_F(ServiceTest, RestartedWorkerReleasesItsPreviousLeasesAtOnce) {
  ServerConfig config = Config();
  config.lease_ttl_ms = 60000;
  StartServer(config);
  auto c = Client();
  SubmitSweep(c.get());
  v1::SynchronizeRequest first = Idle("w", "cpu", 2000);
  first.mutable_worker()->set_instance_id("instance-1");
  ASSERT_OK_AND_ASSIGN(auto r1, c->Synchronize(first));
  ASSERT_TRUE(r1.has_assignment());
  const std::string job = r1.assignment().lease().job_id();
  EXPECT_EQ(JobState(c.get(), job), "LEASED");
  // The same instance calling again keeps its lease.
  first.set_max_wait_ms(0);
  ASSERT_OK(c->Synchronize(first).status());
  EXPECT_NE(JobState(c.get(), job), "QUEUED");
  v1::SynchronizeRequest again = Idle("w", "cpu", 2000);
  again.mutable_worker()->set_instance_id("instance-2");
  ASSERT_OK_AND_ASSIGN(auto r2, c->Synchronize(again));
  ASSERT_TRUE(r2.has_assignment()) << r2.DebugString();
  EXPECT_EQ(r2.assignment().lease().job_id(), job);
  EXPECT_EQ(r2.assignment().lease().attempt(), 2);
  v1::GetJobRequest req;
  req.set_job_id(job);
  v1::JobDetail d;
  ASSERT_OK(c->Call(&v1::Coordinator::Stub::GetJob, req, &d, "GetJob"));
  const v1::Attempt* first_attempt = nullptr;
  for (const auto& at : d.attempts())
    if (at.attempt() == 1) first_attempt = &at;
  ASSERT_NE(first_attempt, nullptr) << d.DebugString();
  EXPECT_EQ(first_attempt->outcome(), v1::LOST);
  EXPECT_THAT(first_attempt->message(), HasSubstr("restarted"));
  EXPECT_EQ(d.job().lost_count(), 1);
  EXPECT_EQ(d.job().error_count(), 0);
}

TEST_F(ServiceTest, CancellationReachesARunningJob) {
  StartServer(Config());
  auto c = Client();
  SubmitSweep(c.get());
  v1::Assignment a = MustLease(c.get(), "cpu");
  ASSERT_OK(Beat(c.get(), a));
  v1::ControlRequest cancel;
  cancel.set_sweep("it");
  v1::ControlResponse cr;
  ASSERT_OK(c->Call(&v1::Coordinator::Stub::Cancel, cancel, &cr, "Cancel"));
  EXPECT_EQ(cr.affected(), 3);
  ASSERT_OK_AND_ASSIGN(auto beat, Beat(c.get(), a));
  ASSERT_TRUE(beat.has_stop());
  EXPECT_EQ(beat.stop().reason(), v1::Stop::CANCELLED);
  v1::ReportResultRequest ack;
  *ack.mutable_lease() = a.lease();
  ack.set_outcome(v1::ReportResultRequest::CANCELLED);
  ASSERT_OK_AND_ASSIGN(auto res, c->ReportResult(ack));
  EXPECT_EQ(res.state(), v1::CANCELLED);
}

TEST_F(ServiceTest, RestartWithLeasesInFlightKeepsThem) {
  ServerConfig cfg = Config();
  cfg.lease_ttl_ms = 1500;
  cfg.heartbeat_interval_ms = 200;
  StartServer(cfg);
  v1::Assignment a;
  {
    auto c = Client();
    SubmitSweep(c.get());
    a = MustLease(c.get(), "cpu");
    ASSERT_OK(Beat(c.get(), a));
  }
  server_->Shutdown();
  server_.reset();
  // Down for longer than the TTL.
  std::this_thread::sleep_for(std::chrono::milliseconds(1700));
  StartServer(cfg);
  auto c = Client();
  EXPECT_EQ(JobState(c.get(), a.lease().job_id()), "RUNNING");
  ASSERT_OK_AND_ASSIGN(auto beat,
                       Beat(c.get(), a));  // re-attach with the same lease
  EXPECT_TRUE(beat.has_continue_());
  // Nothing was duplicated: the job is still on attempt 1.
  v1::GetJobRequest gj;
  gj.set_job_id(a.lease().job_id());
  v1::JobDetail d;
  ASSERT_OK(c->Call(&v1::Coordinator::Stub::GetJob, gj, &d, "GetJob"));
  EXPECT_EQ(d.job().attempt(), 1);
  EXPECT_EQ(d.attempts_size(), 1);
}

TEST_F(ServiceTest, InterruptedUploadResumesAndCorruptUploadIsDataLoss) {
  StartServer(Config());
  auto c = Client();
  std::string blob(3 << 20, '\0');
  for (size_t i = 0; i < blob.size(); ++i)
    blob[i] = static_cast<char>((i * 7919) % 251);
  const std::string digest = ArtifactDigest(blob);
  {
    // First stream: 1 MiB, then the client goes away without finish.
    auto ctx = c->Context();
    v1::UploadResponse resp;
    auto w = c->artifacts().Upload(ctx.get(), &resp);
    v1::UploadChunk chunk;
    chunk.set_digest(digest);
    chunk.set_total_size(blob.size());
    chunk.set_data(blob.substr(0, 1 << 20));
    ASSERT_TRUE(w->Write(chunk));
    w->WritesDone();
    ASSERT_TRUE(w->Finish().ok());
    EXPECT_FALSE(resp.complete());
    EXPECT_EQ(resp.committed_size(), 1 << 20);
  }
  v1::QueryUploadRequest q;
  q.set_digest(digest);
  v1::QueryUploadResponse qr;
  ASSERT_OK(
      c->Call(&v1::ArtifactService::Stub::QueryUpload, q, &qr, "QueryUpload"));
  EXPECT_EQ(qr.committed_size(), 1 << 20);
  // Writing at the wrong offset is refused with the resume point.
  {
    auto ctx = c->Context();
    v1::UploadResponse resp;
    auto w = c->artifacts().Upload(ctx.get(), &resp);
    v1::UploadChunk chunk;
    chunk.set_digest(digest);
    chunk.set_total_size(blob.size());
    chunk.set_write_offset(0);
    chunk.set_data("x");
    w->Write(chunk);
    w->WritesDone();
    EXPECT_THAT(c->Convert(w->Finish(), "Upload"),
                StatusIs(absl::StatusCode::kOutOfRange,
                         HasSubstr("resume from 1048576")));
  }
  // The client helper resumes from 1 MiB and completes.
  ASSERT_OK_AND_ASSIGN(std::string got,
                       rpc::UploadBytes(*c, blob, "checkpoint"));
  EXPECT_EQ(got, digest);
  const std::string path = dir_ + "/download.bin";
  ASSERT_OK(rpc::DownloadFile(*c, digest, path));
  ASSERT_OK_AND_ASSIGN(std::string back, ReadFile(path));
  EXPECT_TRUE(back == blob);
  // Corrupt: bytes that do not hash to the announced digest.
  const std::string claimed = ArtifactDigest("the real content");
  auto ctx = c->Context();
  v1::UploadResponse resp;
  auto w = c->artifacts().Upload(ctx.get(), &resp);
  v1::UploadChunk chunk;
  chunk.set_digest(claimed);
  chunk.set_total_size(16);
  chunk.set_data("the fake content");
  chunk.set_finish(true);
  w->Write(chunk);
  w->WritesDone();
  EXPECT_THAT(
      c->Convert(w->Finish(), "Upload"),
      StatusIs(absl::StatusCode::kDataLoss, HasSubstr("upload corrupt")));
  ASSERT_OK(c->Call(
      &v1::ArtifactService::Stub::QueryUpload,
      [&] {
        v1::QueryUploadRequest r;
        r.set_digest(claimed);
        return r;
      }(),
      &qr, "QueryUpload"));
  EXPECT_EQ(qr.committed_size(), 0);  // discarded
  EXPECT_FALSE(qr.complete());
}

TEST_F(ServiceTest, BackupWhileServing) {
  StartServer(Config());
  auto c = Client();
  SubmitSweep(c.get());
  const std::string out = dir_ + "/backup.db";
  ASSERT_OK(BackupIndex(dir_ + "/data", out));
  EXPECT_THAT(BackupIndex(dir_ + "/data", out),
              StatusIs(absl::StatusCode::kAlreadyExists));
  ASSERT_OK_AND_ASSIGN(std::string bytes, ReadFile(out));
  EXPECT_EQ(bytes.substr(0, 15), "SQLite format 3");
}

}  // namespace
}  // namespace mtmarl::service

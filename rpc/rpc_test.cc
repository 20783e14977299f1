// Unit tests of rpc/: address and token resolution, status conversion,
// retry timings, and calls against a port nobody listens on. Transfers
// against a real coordinator are in server/service/service_test.cc.
#include <cstdlib>
#include <string>

#include "common/file_util.h"
#include "common/status_matchers.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "proto/grpc_status.h"
#include "rpc/artifacts.h"
#include "rpc/client.h"
#include "rpc/resolve.h"
#include "rpc/retry.h"

namespace mtmarl::rpc {
namespace {

using ::mtmarl::testing::StatusIs;
using ::testing::AllOf;
using ::testing::HasSubstr;

MATCHER_P(IsOkAndHolds, value, "is OK and holds " + std::string(value)) {
  if (!arg.ok()) {
    *result_listener << "status is " << arg.status();
    return false;
  }
  *result_listener << "holds " << *arg;
  return *arg == value;
}

bool PathExists(const std::string& path) { return ReadFile(path).ok(); }

// Each test gets an empty HOME (for ~/.mtmarl/last-cluster) and no MTCTL_*.
class ResolveTest : public ::testing::Test {
 protected:
  void SetUp() override {
    ASSERT_OK_AND_ASSIGN(home_, MakeTempDir("rpc_test"));
    ::setenv("HOME", home_.c_str(), 1);
    for (const char* v : {"MTCTL_COORDINATOR", "MTCTL_DATA_DIR", "MTCTL_TOKEN",
                          "MTCTL_TOKEN_FILE"}) {
      ::unsetenv(v);
    }
  }
  void TearDown() override { (void)RemoveAll(home_); }
  std::string home_;
};

TEST_F(ResolveTest, AddressFlagThenEnvThenDataDirThenLastCluster) {
  EXPECT_THAT(ResolveCoordinatorAddress("", ""),
              StatusIs(absl::StatusCode::kNotFound,
                       HasSubstr("pass --coordinator HOST:PORT")));
  const std::string last = home_ + "/last", dir = home_ + "/dir";
  ASSERT_OK(MakeDirs(last));
  ASSERT_OK(MakeDirs(dir));
  ASSERT_OK(WriteFileAtomic(last + "/coordinator.addr", "127.0.0.1:3\n"));
  RememberLastCluster(last);
  EXPECT_EQ(LastClusterDir(), last);
  EXPECT_THAT(ResolveCoordinatorAddress("", ""), IsOkAndHolds("127.0.0.1:3"));
  // An explicit data dir without an address file is an error, not a fall
  // through to the last cluster.
  EXPECT_THAT(ResolveCoordinatorAddress("", dir),
              StatusIs(absl::StatusCode::kNotFound,
                       HasSubstr("no running local cluster in " + dir)));
  ASSERT_OK(WriteFileAtomic(dir + "/coordinator.addr", " 127.0.0.1:2 \n"));
  EXPECT_THAT(ResolveCoordinatorAddress("", dir), IsOkAndHolds("127.0.0.1:2"));
  ::setenv("MTCTL_DATA_DIR", dir.c_str(), 1);
  EXPECT_THAT(ResolveCoordinatorAddress("", ""), IsOkAndHolds("127.0.0.1:2"));
  ::setenv("MTCTL_COORDINATOR", "host:1", 1);
  EXPECT_THAT(ResolveCoordinatorAddress("", dir), IsOkAndHolds("host:1"));
  EXPECT_THAT(ResolveCoordinatorAddress("flag:9", dir), IsOkAndHolds("flag:9"));
  ForgetLastCluster(last);
  EXPECT_EQ(LastClusterDir(), "");
}

TEST_F(ResolveTest, TokenFileFlagThenEnvTokenThenEnvFile) {
  EXPECT_THAT(ResolveToken(""), IsOkAndHolds(""));
  const std::string a = home_ + "/a", b = home_ + "/b";
  ASSERT_OK(WriteFileAtomic(a, "token-a\n"));
  ASSERT_OK(WriteFileAtomic(b, "token-b\n"));
  ::setenv("MTCTL_TOKEN_FILE", b.c_str(), 1);
  EXPECT_THAT(ResolveToken(""), IsOkAndHolds("token-b"));
  ::setenv("MTCTL_TOKEN", " token-env ", 1);
  EXPECT_THAT(ResolveToken(""), IsOkAndHolds("token-env"));
  EXPECT_THAT(ResolveToken(a), IsOkAndHolds("token-a"));
  EXPECT_THAT(ResolveToken(home_ + "/missing"),
              StatusIs(absl::StatusCode::kNotFound,
                       HasSubstr("cannot read the token file")));
}

TEST(GrpcStatusTest, CodeAndMessageSurviveBothWays) {
  const grpc::Status g(grpc::StatusCode::FAILED_PRECONDITION, "stale lease");
  const absl::Status a = FromGrpcStatus(g);
  EXPECT_THAT(a, StatusIs(absl::StatusCode::kFailedPrecondition,
                          HasSubstr("stale lease")));
  const grpc::Status back = ToGrpcStatus(a);
  EXPECT_EQ(back.error_code(), grpc::StatusCode::FAILED_PRECONDITION);
  EXPECT_EQ(back.error_message(), "stale lease");
  EXPECT_OK(FromGrpcStatus(grpc::Status::OK));
  EXPECT_TRUE(ToGrpcStatus(absl::OkStatus()).ok());
}

std::shared_ptr<Client> MustCreate(Config config) {
  auto c = Client::Create(std::move(config));
  EXPECT_TRUE(c.ok()) << c.status();
  return c.ok() ? *c : nullptr;
}

TEST(ClientTest, CreateChecksItsInputs) {
  EXPECT_THAT(Client::Create(Config()),
              StatusIs(absl::StatusCode::kInvalidArgument));
  Config c;
  c.address = "127.0.0.1:1";
  c.tls_ca_file = "/nonexistent/ca.pem";
  EXPECT_THAT(Client::Create(c),
              StatusIs(absl::StatusCode::kNotFound, HasSubstr("--tls-ca")));
  EXPECT_EQ(Config().deadline_s, kDefaultDeadlineS);
}

TEST(ClientTest, ConvertMakesConnectionFailuresReadable) {
  Config config;
  config.address = "127.0.0.1:1";
  auto client = MustCreate(config);
  ASSERT_NE(client, nullptr);
  const absl::Status down = client->Convert(
      grpc::Status(grpc::StatusCode::UNAVAILABLE, "Connection refused"),
      "listing jobs");
  EXPECT_THAT(down, StatusIs(absl::StatusCode::kUnavailable,
                             HasSubstr("cannot reach the coordinator at "
                                       "127.0.0.1:1")));
  EXPECT_TRUE(IsConnectionError(down));
  const absl::Status auth = client->Convert(
      grpc::Status(grpc::StatusCode::UNAUTHENTICATED, ""), "submit");
  EXPECT_THAT(auth, StatusIs(absl::StatusCode::kUnauthenticated,
                             AllOf(HasSubstr("no or wrong token"),
                                   HasSubstr("MTCTL_TOKEN"))));
  EXPECT_TRUE(IsConnectionError(auth));
  const absl::Status slow = client->Convert(
      grpc::Status(grpc::StatusCode::DEADLINE_EXCEEDED, ""), "results");
  EXPECT_THAT(slow, StatusIs(absl::StatusCode::kDeadlineExceeded,
                             HasSubstr("did not answer in time (results)")));
  // Answers keep the server's code and message and are not connection
  // errors.
  const absl::Status missing = client->Convert(
      grpc::Status(grpc::StatusCode::NOT_FOUND, "no job t-1"), "job t-1");
  EXPECT_THAT(missing, StatusIs(absl::StatusCode::kNotFound, "no job t-1"));
  EXPECT_FALSE(IsConnectionError(missing));
  EXPECT_THAT(
      client->Convert(grpc::Status(grpc::StatusCode::INTERNAL, ""), "retry"),
      StatusIs(absl::StatusCode::kInternal, "retry failed"));
  EXPECT_OK(client->Convert(grpc::Status::OK, "x"));
  EXPECT_TRUE(IsConnectionError(MakeConnectionError(absl::UnknownError("x"))));
  EXPECT_FALSE(IsConnectionError(absl::UnknownError("x")));
}

// Port 1 on loopback refuses connections at once.
TEST(ClientTest, CallsToAClosedPortFailAsConnectionErrors) {
  Config config;
  config.address = "127.0.0.1:1";
  config.deadline_s = 5;
  auto client = MustCreate(config);
  ASSERT_NE(client, nullptr);
  const absl::Status info = client->GetServerInfo().status();
  EXPECT_THAT(
      info, StatusIs(absl::StatusCode::kUnavailable, HasSubstr("127.0.0.1:1")));
  EXPECT_TRUE(IsConnectionError(info));
  ASSERT_OK_AND_ASSIGN(std::string dir, MakeTempDir("rpc_test"));
  const std::string digest = "sha256:" + std::string(64, 'a');
  const absl::Status got = DownloadFile(*client, digest, dir + "/out");
  EXPECT_TRUE(IsConnectionError(got)) << got;
  EXPECT_FALSE(PathExists(dir + "/out"));
  EXPECT_TRUE(IsConnectionError(UploadBytes(*client, "x", "test").status()));
  (void)RemoveAll(dir);
}

TEST(RetryTest, ReconnectBackoffDoublesFrom100msTo500msWithJitter) {
  for (int i = 0; i < 200; ++i) {
    const double first = kReconnect.Delay(0);
    EXPECT_GE(first, 0.08);
    EXPECT_LE(first, 0.12);
    const double capped = kReconnect.Delay(50);
    EXPECT_GE(capped, 0.4);
    EXPECT_LE(capped, 0.6);
  }
  const Backoff no_jitter{0.1, 0.5, 0, 10};
  EXPECT_DOUBLE_EQ(no_jitter.Delay(1), 0.2);
  EXPECT_DOUBLE_EQ(no_jitter.Delay(2), 0.4);
  EXPECT_DOUBLE_EQ(no_jitter.Delay(3), 0.5);
}

TEST(RetryTest, TransferRetriesLastAboutSevenAndAHalfMinutes) {
  EXPECT_DOUBLE_EQ(kTransfer.Delay(0), 0.5);
  EXPECT_DOUBLE_EQ(kTransfer.Delay(5), 16);
  EXPECT_DOUBLE_EQ(kTransfer.Delay(6), 30);
  EXPECT_DOUBLE_EQ(kTransfer.Delay(19), 30);
  double total = 0;
  for (int i = 0; i < kTransferRetries; ++i) total += kTransfer.Delay(i);
  EXPECT_DOUBLE_EQ(total, 451.5);
  EXPECT_DOUBLE_EQ(kFollow.Delay(0), 2);
  EXPECT_DOUBLE_EQ(kFollow.Delay(7), 2);
}

TEST(RetryTest, TransientCodes) {
  for (auto code :
       {grpc::StatusCode::UNAVAILABLE, grpc::StatusCode::DEADLINE_EXCEEDED,
        grpc::StatusCode::ABORTED, grpc::StatusCode::RESOURCE_EXHAUSTED,
        grpc::StatusCode::UNKNOWN}) {
    EXPECT_TRUE(IsTransient(grpc::Status(code, ""))) << code;
  }
  for (auto code :
       {grpc::StatusCode::FAILED_PRECONDITION, grpc::StatusCode::NOT_FOUND,
        grpc::StatusCode::INVALID_ARGUMENT,
        grpc::StatusCode::UNAUTHENTICATED}) {
    EXPECT_FALSE(IsTransient(grpc::Status(code, ""))) << code;
  }
  EXPECT_FALSE(IsTransient(grpc::Status::OK));
  EXPECT_FALSE(IsTransient(absl::OkStatus()));
  EXPECT_TRUE(IsTransient(absl::ResourceExhaustedError("disk full")));
  EXPECT_FALSE(IsTransient(absl::DataLossError("bad bytes")));
}

}  // namespace
}  // namespace mtmarl::rpc

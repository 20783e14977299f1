// File: rpc/client.h
//
// The one C++ client of mtcoord, used by mtctl, mtworker, the tests and the
// benches. A Client owns one gRPC channel (plaintext, TLS against a CA file
// or the system roots, optionally with a client certificate for mutual TLS)
// and the stubs of the three services; it attaches the bearer token and a
// deadline to every call and turns failed calls into absl::Status values
// whose connection and credential failures read as one line naming the
// address (IsConnectionError() then holds: mtctl exits 2 for those).
//
// Where the address and the token come from (flags, $MTCTL_* variables, the
// local cluster's address file) is rpc/resolve.h; artifact transfer is
// rpc/artifacts.h; retry timings are rpc/retry.h.
//
// Thread-safe: a Client is shared by threads like a grpc::Channel.
#ifndef MTMARL_RPC_CLIENT_H_
#define MTMARL_RPC_CLIENT_H_

#include <memory>
#include <string>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "grpcpp/grpcpp.h"
#include "mtmarl/v1/artifacts.grpc.pb.h"
#include "mtmarl/v1/coordinator.grpc.pb.h"
#include "mtmarl/v1/worker.grpc.pb.h"

namespace mtmarl::rpc {

// Deadline of a unary call unless the caller or Config says otherwise
// (mtctl's --timeout default).
inline constexpr double kDefaultDeadlineS = 15;
// Submit expands and validates a whole sweep on the coordinator.
inline constexpr double kSubmitDeadlineS = 120;
// Artifact streams (upload, download): at least this, more for large blobs.
inline constexpr double kTransferDeadlineS = 600;

struct Config {
  // host:port of mtcoord; required (ResolveCoordinatorAddress finds one).
  std::string address;
  // Bearer token sent as "authorization: Bearer ..."; empty = none
  // (ResolveToken reads it from a file or the environment).
  std::string token;
  // PEM file of the CA that signed the coordinator's certificate. Set: TLS.
  // Empty and `tls` false: plaintext (fine on loopback; the coordinator
  // demands TLS and a token beyond it).
  std::string tls_ca_file;
  // TLS with the system's root certificates when tls_ca_file is empty.
  bool tls = false;
  // Client certificate and key (PEM) for mutual TLS; empty = none.
  std::string client_cert_file;
  std::string client_key_file;
  // Name checked against the server certificate instead of the address's
  // host; empty = the host.
  std::string server_name_override;
  // Default deadline of a unary call, in seconds.
  double deadline_s = kDefaultDeadlineS;
  // Largest message sent or received (downloads use 1 MiB chunks).
  int max_message_bytes = 64 << 20;
};

// The channel arguments every Client uses (exposed for coord_bench's raw
// gRPC floor): message limits, and reconnect timings short enough that a
// restarted coordinator is found again within about a second.
grpc::ChannelArguments ChannelArgumentsFor(const Config& config);

class Client {
 public:
  // INVALID_ARGUMENT for an empty address; NOT_FOUND for an unreadable
  // certificate file. Connects lazily (the first call).
  static absl::StatusOr<std::shared_ptr<Client>> Create(Config config);

  const Config& config() const { return config_; }
  const std::string& address() const { return config_.address; }
  std::shared_ptr<grpc::Channel> channel() const { return channel_; }
  v1::Coordinator::Stub& coordinator() const { return *coordinator_; }
  v1::WorkerService::Stub& worker() const { return *worker_; }
  v1::ArtifactService::Stub& artifacts() const { return *artifacts_; }

  // A context with the token and a deadline of `deadline_s` seconds
  // (<= 0: config().deadline_s).
  std::unique_ptr<grpc::ClientContext> Context(double deadline_s = 0) const;

  // grpc::Status -> absl::Status (proto/grpc_status.h), with unreachable
  // coordinators, TLS mismatches, timeouts and rejected credentials
  // rewritten into one readable line that names the address and `what`
  // was attempted; those are marked IsConnectionError. Other codes keep the
  // server's message (or "`what` failed" when it has none).
  absl::Status Convert(const grpc::Status& status,
                       const std::string& what) const;

  // One unary call on the stub of the method's service:
  //   v1::JobDetail d;
  //   RETURN_IF_ERROR(client->Call(&v1::Coordinator::Stub::GetJob, req, &d,
  //                                "job " + id));
  template <typename Stub, typename Req, typename Resp>
  absl::Status Call(grpc::Status (Stub::*method)(grpc::ClientContext*,
                                                 const Req&, Resp*),
                    const Req& request, Resp* response, const std::string& what,
                    double deadline_s = 0) const {
    auto ctx = Context(deadline_s);
    return Convert((StubOf<Stub>().*method)(ctx.get(), request, response),
                   what);
  }

  // The calls most callers make, with their deadlines.
  absl::StatusOr<v1::ServerInfo> GetServerInfo() const;  // 5 s
  absl::StatusOr<v1::SubmitResponse> Submit(             // kSubmitDeadlineS
      const v1::SubmitRequest& request) const;
  // The server holds an idle Synchronize up to max_wait_ms: the deadline is
  // the default plus that.
  absl::StatusOr<v1::SynchronizeResponse> Synchronize(
      const v1::SynchronizeRequest& request) const;
  absl::StatusOr<v1::ReportResultResponse> ReportResult(
      const v1::ReportResultRequest& request) const;

 private:
  explicit Client(Config config) : config_(std::move(config)) {}
  template <typename Stub>
  Stub& StubOf() const;

  Config config_;
  std::shared_ptr<grpc::Channel> channel_;
  std::unique_ptr<v1::Coordinator::Stub> coordinator_;
  std::unique_ptr<v1::WorkerService::Stub> worker_;
  std::unique_ptr<v1::ArtifactService::Stub> artifacts_;
};

template <>
inline v1::Coordinator::Stub& Client::StubOf<v1::Coordinator::Stub>() const {
  return *coordinator_;
}
template <>
inline v1::WorkerService::Stub& Client::StubOf<v1::WorkerService::Stub>()
    const {
  return *worker_;
}
template <>
inline v1::ArtifactService::Stub& Client::StubOf<v1::ArtifactService::Stub>()
    const {
  return *artifacts_;
}

// True for statuses Convert produced for an unreachable coordinator or
// rejected credentials, and for MakeConnectionError's.
bool IsConnectionError(const absl::Status& status);
// Marks `status` as a connection error.
absl::Status MakeConnectionError(absl::Status status);

}  // namespace mtmarl::rpc

#endif  // MTMARL_RPC_CLIENT_H_

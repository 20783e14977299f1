// File: server/client/coord_client.h
//
// CoordClient: a C++ client of mtcoord, used by the coordinator's tests
// (server/cli, server/service, tests/reliability) and coord_bench; mtctl and
// mtworker talk to mtcoord through client/ctl/rpc.h instead. Owns one
// gRPC channel (insecure on loopback, or TLS with optional client cert) and
// the three stubs; attaches the bearer token and a deadline to every call;
// turns gRPC failures into readable absl::Status values ("coordinator at ADDR
// is down or unreachable", "... rejected the token", ...) keeping the code.
// Also: resumable, sha256-verified artifact upload/download helpers.
//
// Thread-safe (gRPC stubs are); one instance per process is enough.
#ifndef MTMARL_SERVER_CLIENT_COORD_CLIENT_H_
#define MTMARL_SERVER_CLIENT_COORD_CLIENT_H_

#include <chrono>
#include <cstdint>
#include <memory>
#include <string>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "grpcpp/grpcpp.h"
#include "mtmarl/v1/artifacts.grpc.pb.h"
#include "mtmarl/v1/coordinator.grpc.pb.h"
#include "mtmarl/v1/worker.grpc.pb.h"

namespace mtmarl::coord {

struct ClientConfig {
  // host:port of mtcoord. Default from $MTMARL_COORD_ADDR, else 127.0.0.1:7070.
  std::string address;
  // Bearer token; if empty, read from token_file, else $MTMARL_COORD_TOKEN.
  std::string token;
  std::string token_file;
  // TLS: on when ca_file is set or tls = true (system roots).
  bool tls = false;
  std::string ca_file;
  // mTLS client certificate and key (PEM).
  std::string client_cert_file;
  std::string client_key_file;
  // Overrides the name checked against the server certificate.
  std::string server_name_override;
  // Default deadline for unary calls.
  int64_t deadline_ms = 30000;
  // Largest message received (downloads use 1 MiB chunks).
  int max_receive_bytes = 64 << 20;
};

class CoordClient {
 public:
  static absl::StatusOr<std::unique_ptr<CoordClient>> Create(
      ClientConfig config);

  v1::Coordinator::Stub& coordinator() { return *coordinator_; }
  v1::WorkerService::Stub& worker() { return *worker_; }
  v1::ArtifactService::Stub& artifacts() { return *artifacts_; }
  const std::string& address() const { return config_.address; }

  // A context with the token and a deadline (`deadline_ms` <= 0: default).
  std::unique_ptr<grpc::ClientContext> NewContext(
      int64_t deadline_ms = 0) const;
  // Readable status for a failed call of `method`.
  absl::Status ToStatus(const grpc::Status& status,
                        const std::string& method) const;

  // Unary call helper:
  //   v1::SubmitResponse resp;
  //   RETURN_IF_ERROR(client->Call(&v1::Coordinator::Stub::Submit,
  //                                client->coordinator(), req, &resp,
  //                                "Submit"));
  template <typename Stub, typename Req, typename Resp>
  absl::Status Call(grpc::Status (Stub::*method)(grpc::ClientContext*,
                                                 const Req&, Resp*),
                    Stub& stub, const Req& request, Resp* response,
                    const std::string& name, int64_t deadline_ms = 0) const {
    auto ctx = NewContext(deadline_ms);
    return ToStatus((stub.*method)(ctx.get(), request, response), name);
  }

  // Convenience wrappers for the most used calls.
  absl::StatusOr<v1::ServerInfo> GetServerInfo();
  absl::StatusOr<v1::SubmitResponse> Submit(const v1::SubmitRequest& request);
  // The server holds an idle Synchronize up to max_wait_ms: the deadline is
  // set a little above that.
  absl::StatusOr<v1::SynchronizeResponse> Synchronize(
      const v1::SynchronizeRequest& request);
  absl::StatusOr<v1::ReportResultResponse> ReportResult(
      const v1::ReportResultRequest& request);

  // Uploads `data` (whole blob) under its sha256, resuming from what the
  // server already holds; returns the digest. `lease` may be null.
  absl::StatusOr<std::string> UploadBytes(const std::string& data,
                                          const std::string& kind,
                                          const v1::Lease* lease = nullptr);
  // Same for a file (streamed in 1 MiB chunks).
  absl::StatusOr<std::string> UploadFile(const std::string& path,
                                         const std::string& kind,
                                         const v1::Lease* lease = nullptr);
  // Downloads a blob into memory and verifies its sha256 (DATA_LOSS on
  // mismatch).
  absl::StatusOr<std::string> DownloadBytes(const std::string& digest);
  // Downloads into `path` (atomically: temp file + rename), verifying sha256;
  // resumes a partial `path.part` left by an earlier interrupted download.
  absl::Status DownloadFile(const std::string& digest, const std::string& path);

 private:
  explicit CoordClient(ClientConfig config) : config_(std::move(config)) {}
  absl::StatusOr<std::string> UploadFrom(
      const std::string& digest, int64_t size,
      const std::function<absl::Status(int64_t, int64_t, std::string*)>& read,
      const std::string& kind, const v1::Lease* lease);

  ClientConfig config_;
  std::shared_ptr<grpc::Channel> channel_;
  std::unique_ptr<v1::Coordinator::Stub> coordinator_;
  std::unique_ptr<v1::WorkerService::Stub> worker_;
  std::unique_ptr<v1::ArtifactService::Stub> artifacts_;
};

}  // namespace mtmarl::coord

#endif  // MTMARL_SERVER_CLIENT_COORD_CLIENT_H_

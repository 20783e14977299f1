// File: client/ctl/rpc.h
//
// gRPC plumbing shared by mtctl and mtworker: where the coordinator is
// (flag, $MTCTL_COORDINATOR, the local cluster's address file), the bearer
// token (file or env), channel creation (insecure on loopback, TLS with
// --tls-ca), per-call contexts with deadlines, translation of grpc::Status
// into absl::Status with readable messages, and artifact download with
// sha256 verification. Functions are thread-safe; a Connection is shared by
// threads like a grpc::Channel.
#ifndef MTMARL_CLIENT_CTL_RPC_H_
#define MTMARL_CLIENT_CTL_RPC_H_

#include <chrono>
#include <memory>
#include <string>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "grpcpp/grpcpp.h"

namespace mtmarl::ctl {

struct ConnectionOptions {
  // host:port. Empty: resolved by ResolveCoordinatorAddress.
  std::string address;
  // Bearer token; empty: none.
  std::string token;
  // PEM file of the CA that signed the coordinator's certificate; empty =
  // plaintext (fine on loopback; the coordinator demands TLS + token beyond).
  std::string tls_ca_file;
  // Default deadline of a unary call.
  double timeout_s = 15;
};

// Address resolution order: `flag` → $MTCTL_COORDINATOR → <data_dir>/
// coordinator.addr for `data_dir` (flag or $MTCTL_DATA_DIR) → the cluster
// last started by `mtctl up` (~/.mtmarl/last-cluster). NOT_FOUND explains
// how to point mtctl at a coordinator.
absl::StatusOr<std::string> ResolveCoordinatorAddress(
    const std::string& flag, const std::string& data_dir);

// Token resolution: `token_file` flag → $MTCTL_TOKEN → $MTCTL_TOKEN_FILE.
// The file's content is trimmed. Empty = no token.
absl::StatusOr<std::string> ResolveToken(const std::string& token_file);

// Remembers/forgets the data dir of the last `mtctl up`.
void RememberLastCluster(const std::string& data_dir);
void ForgetLastCluster(const std::string& data_dir);
std::string LastClusterDir();

class Connection {
 public:
  static absl::StatusOr<std::shared_ptr<Connection>> Create(
      const ConnectionOptions& options);

  const std::string& address() const { return options_.address; }
  std::shared_ptr<grpc::Channel> channel() const { return channel_; }
  // A context with the token and a deadline of `timeout_s` (<= 0: default).
  std::unique_ptr<grpc::ClientContext> Context(double timeout_s = 0) const;
  // grpc::Status -> absl::Status; connection and auth failures become one
  // readable line naming the address (IsConnectionError() then holds).
  absl::Status Convert(const grpc::Status& status,
                       const std::string& what) const;

 private:
  ConnectionOptions options_;
  std::shared_ptr<grpc::Channel> channel_;
};

// True for statuses Convert produced for an unreachable coordinator or
// rejected credentials (mtctl exits 2 for these).
bool IsConnectionError(const absl::Status& status);
// Marks `status` as a connection error.
absl::Status MakeConnectionError(absl::Status status);

// Downloads artifact `digest` ("sha256:<hex>") to `path` atomically (temp
// file + rename), verifying size and sha256. Errors name the digest.
absl::Status DownloadArtifact(const Connection& conn, const std::string& digest,
                              const std::string& path);

// Uploads `path` as an artifact of `kind`, resuming a partial upload.
// Returns the digest. Lease fields may be empty (operator upload).
absl::StatusOr<std::string> UploadArtifact(
    const Connection& conn, const std::string& path, const std::string& kind,
    const std::string& job_id, int attempt, const std::string& lease_token);

// "sha256:<64 hex>" of a file's content.
absl::StatusOr<std::string> FileDigest(const std::string& path);

}  // namespace mtmarl::ctl

#endif  // MTMARL_CLIENT_CTL_RPC_H_

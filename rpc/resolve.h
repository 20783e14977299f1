// File: rpc/resolve.h
//
// Where the coordinator is and which token to send, for every program that
// talks to it (mtctl, mtworker). The environment variables are the ones
// docs/cli.md documents; flags win over them:
//   $MTCTL_COORDINATOR  host:port of the coordinator
//   $MTCTL_DATA_DIR     a local cluster's directory (its coordinator.addr)
//   $MTCTL_TOKEN        the bearer token itself
//   $MTCTL_TOKEN_FILE   a file holding the bearer token
//   $MTCTL_GRPC_LOG=1   also print gRPC's own log lines (rpc/client.cc)
// and ~/.mtmarl/last-cluster names the local cluster `mtctl up` started last.
// Thread-compatible: these read the environment and small files.
#ifndef MTMARL_RPC_RESOLVE_H_
#define MTMARL_RPC_RESOLVE_H_

#include <string>

#include "absl/status/statusor.h"

namespace mtmarl::rpc {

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
// The remembered data dir; empty if none.
std::string LastClusterDir();

}  // namespace mtmarl::rpc

#endif  // MTMARL_RPC_RESOLVE_H_

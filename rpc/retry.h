// File: rpc/retry.h
//
// Every retry timing of the coordinator's clients, in one place
// (docs/local-cluster.md "Coordinator away", docs/reliability.md):
//   kReconnect  mtworker's lease loop, heartbeats and result delivery while
//               the coordinator is away: 0.1 s doubling to 0.5 s (the cap is
//               mtworker's WorkerConfig::max_backoff_s), ±20 % jitter, no
//               limit; a restarted coordinator is picked up about a second
//               after it serves.
//   kTransfer   an upload or checkpoint commit the coordinator turned away
//               for now (restarting, out of disk, read-only data dir):
//               0.5 s doubling to 30 s, kTransferRetries retries (about 7.5
//               minutes in all) while the lease is held.
//   kFollow     `mtctl submit --wait` / `status --watch` riding out a
//               coordinator restart: every 2 s, kFollowRetries times.
// gRPC's own channel reconnect backoff (100 ms to 500 ms) is set with the
// channel arguments in rpc/client.cc. Thread-safe.
#ifndef MTMARL_RPC_RETRY_H_
#define MTMARL_RPC_RETRY_H_

#include "absl/status/status.h"
#include "grpcpp/support/status.h"

namespace mtmarl::rpc {

// Exponential backoff: initial_s · 2^min(failures, max_doublings), capped at
// max_s, times a uniform factor in [1 − jitter, 1 + jitter].
struct Backoff {
  double initial_s = 0.1;
  double max_s = 0.5;
  double jitter = 0.2;
  int max_doublings = 10;

  // Seconds to wait after `failures` failures in a row (0 = the first).
  double Delay(int failures) const;
};

inline constexpr Backoff kReconnect{0.1, 0.5, 0.2, 10};
inline constexpr Backoff kTransfer{0.5, 30, 0, 6};
inline constexpr int kTransferRetries = 20;
inline constexpr Backoff kFollow{2, 2, 0, 0};
inline constexpr int kFollowRetries = 30;
// Query-and-stream rounds of one UploadArtifact call: a stream the server
// cut (UNAVAILABLE, ABORTED) resumes at once from what it holds.
inline constexpr int kUploadRounds = 5;

// Failures worth retrying with the same request: the coordinator is away,
// slow, overloaded or restarting (UNAVAILABLE, DEADLINE_EXCEEDED, ABORTED,
// RESOURCE_EXHAUSTED, UNKNOWN). Anything else is an answer.
bool IsTransient(absl::StatusCode code);
bool IsTransient(const absl::Status& status);
bool IsTransient(const grpc::Status& status);

}  // namespace mtmarl::rpc

#endif  // MTMARL_RPC_RETRY_H_

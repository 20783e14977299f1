// File: rpc/artifacts.h
//
// Artifact transfer with a Client: content-addressed ("sha256:<64 hex>"),
// resumable, verified. Uploads ask the coordinator what it already holds and
// send only the rest in 1 MiB chunks (a blob it holds whole is only
// announced, so the index records its kind and producer); downloads land
// atomically (temp file + fsync + rename) after their sha256 is checked,
// and resume a partial `<path>.part` an interrupted download left. Errors
// name the digest. Thread-safe; concurrent downloads of one path are safe
// (the .part file is locked; a second writer uses a private temp file).
#ifndef MTMARL_RPC_ARTIFACTS_H_
#define MTMARL_RPC_ARTIFACTS_H_

#include <string>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "mtmarl/v1/jobs.pb.h"
#include "rpc/client.h"

namespace mtmarl::rpc {

// Uploads the file at `path` as an artifact of `kind` and returns its
// digest. `lease` (may be null: an operator's upload) names the producing
// job. A stream the coordinator cut resumes at once, up to kUploadRounds
// rounds (rpc/retry.h); a longer absence is the caller's to retry.
absl::StatusOr<std::string> UploadFile(const Client& client,
                                       const std::string& path,
                                       const std::string& kind,
                                       const v1::Lease* lease = nullptr);
// Same for bytes in memory.
absl::StatusOr<std::string> UploadBytes(const Client& client,
                                        const std::string& data,
                                        const std::string& kind,
                                        const v1::Lease* lease = nullptr);

// Downloads artifact `digest` to `path`, verifying size and sha256
// (DATA_LOSS on a mismatch; nothing is left at `path` then).
absl::Status DownloadFile(const Client& client, const std::string& digest,
                          const std::string& path);
// Downloads artifact `digest` into memory, verified the same way.
absl::StatusOr<std::string> DownloadBytes(const Client& client,
                                          const std::string& digest);

}  // namespace mtmarl::rpc

#endif  // MTMARL_RPC_ARTIFACTS_H_

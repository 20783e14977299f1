// File: worker/process/cache.h
//
// The worker's local content-addressed cache of artifacts under
// <cache_dir>: blobs/<hex> (verified by sha256 on download) and
// unpacked/<hex>/ (a tar blob extracted once). Files appear atomically
// (temp + rename), so concurrent slots and restarts never see partial data.
// Tar blobs are packed and unpacked by common/dir_archive.h (shared with
// `mtctl submit`, which packs imported datasets the same way).
// No eviction (documented in docs/local-cluster.md). Thread-safe.
#ifndef MTMARL_WORKER_PROCESS_CACHE_H_
#define MTMARL_WORKER_PROCESS_CACHE_H_

#include <memory>
#include <mutex>
#include <string>

#include "absl/status/statusor.h"
#include "rpc/client.h"

namespace mtmarl::worker {

class ArtifactCache {
 public:
  ArtifactCache(std::string dir, std::shared_ptr<rpc::Client> conn)
      : dir_(std::move(dir)), conn_(std::move(conn)) {}

  // Local path of blob `digest`, downloading it on a miss. Errors name the
  // digest ("cannot fetch artifact sha256:...: ...").
  absl::StatusOr<std::string> Fetch(const std::string& digest);
  // Directory holding the unpacked tar blob `digest`.
  absl::StatusOr<std::string> FetchDir(const std::string& digest);
  const std::string& dir() const { return dir_; }

 private:
  std::string dir_;
  std::shared_ptr<rpc::Client> conn_;
  std::mutex mu_;
};

}  // namespace mtmarl::worker

#endif  // MTMARL_WORKER_PROCESS_CACHE_H_

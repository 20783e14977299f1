// File: server/artifacts/blob_store.h
//
// BlobStore: content-addressed storage of artifacts (datasets, checkpoints)
// keyed by "sha256:<hex>", with resumable uploads. LocalBlobStore keeps
// blobs under <root>/blobs/<2 hex>/<64 hex> and partial uploads under
// <root>/uploads/<64 hex>.part, so an interrupted upload survives a
// coordinator restart. Other backends (S3, NFS) implement the same interface.
//
// Thread-safe. Concurrent uploads of one digest are refused (ABORTED); the
// upload that holds the digest's slot finishes first.
#ifndef MTMARL_SERVER_ARTIFACTS_BLOB_STORE_H_
#define MTMARL_SERVER_ARTIFACTS_BLOB_STORE_H_

#include <cstdint>
#include <memory>
#include <mutex>
#include <set>
#include <string>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"

namespace mtmarl::artifacts {

class BlobStore {
 public:
  virtual ~BlobStore() = default;
  // Size of a complete blob; NOT_FOUND if absent.
  virtual absl::StatusOr<int64_t> Size(const std::string& digest) = 0;
  // Bytes held for an unfinished upload (0 if none).
  virtual absl::StatusOr<int64_t> PartialSize(const std::string& digest) = 0;
  // Reserves the digest's upload slot (ABORTED if another upload holds it).
  virtual absl::Status BeginUpload(const std::string& digest) = 0;
  virtual void EndUpload(const std::string& digest) = 0;
  // Appends at `offset`, which must equal PartialSize (OUT_OF_RANGE otherwise).
  virtual absl::Status Append(const std::string& digest, int64_t offset,
                              absl::string_view data) = 0;
  // Verifies size and sha256 of the partial upload and publishes it.
  // DATA_LOSS on a mismatch (the partial upload is discarded).
  virtual absl::Status Finish(const std::string& digest,
                              int64_t total_size) = 0;
  // Reads up to `limit` bytes from `offset` into *out.
  virtual absl::Status Read(const std::string& digest, int64_t offset,
                            int64_t limit, std::string* out) = 0;
  // Deletes a blob; OK if it is already gone (idempotent GC).
  virtual absl::Status Delete(const std::string& digest) = 0;
};

class LocalBlobStore : public BlobStore {
 public:
  // Creates <root>/blobs and <root>/uploads.
  static absl::StatusOr<std::unique_ptr<LocalBlobStore>> Open(
      const std::string& root);

  absl::StatusOr<int64_t> Size(const std::string& digest) override;
  absl::StatusOr<int64_t> PartialSize(const std::string& digest) override;
  absl::Status BeginUpload(const std::string& digest) override;
  void EndUpload(const std::string& digest) override;
  absl::Status Append(const std::string& digest, int64_t offset,
                      absl::string_view data) override;
  absl::Status Finish(const std::string& digest, int64_t total_size) override;
  absl::Status Read(const std::string& digest, int64_t offset, int64_t limit,
                    std::string* out) override;
  absl::Status Delete(const std::string& digest) override;

  std::string BlobPath(const std::string& digest) const;
  std::string PartialPath(const std::string& digest) const;

 private:
  explicit LocalBlobStore(std::string root) : root_(std::move(root)) {}
  std::string root_;
  std::mutex mu_;
  std::set<std::string> uploading_;
};

}  // namespace mtmarl::artifacts

#endif  // MTMARL_SERVER_ARTIFACTS_BLOB_STORE_H_

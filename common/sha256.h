// File: common/sha256.h
//
// SHA-256 helpers (OpenSSL libcrypto) for content addressing: cell and job
// ids, artifact digests ("sha256:<64 hex>"), the digest of a file.
// Sha256Hasher is a streaming hasher owned by one thread; the free functions
// are thread-safe.
#ifndef MTMARL_COMMON_SHA256_H_
#define MTMARL_COMMON_SHA256_H_

#include <cstdint>
#include <memory>
#include <string>

#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"

namespace mtmarl {

// Lower-case hex SHA-256 of `data` (64 characters).
std::string Sha256Hex(absl::string_view data);

// The first `hex_chars` characters of Sha256Hex(data).
std::string ShortHash(absl::string_view data, int hex_chars = 16);

// "sha256:" + Sha256Hex(data).
std::string ArtifactDigest(absl::string_view data);

// True for "sha256:" followed by exactly 64 lower-case hex characters.
bool IsValidDigest(absl::string_view digest);

// ArtifactDigest of a file's content, read in 1 MiB blocks; `size` (may be
// null) receives the byte count. NOT_FOUND when it cannot be opened.
absl::StatusOr<std::string> FileArtifactDigest(const std::string& path,
                                               int64_t* size = nullptr);

// Incremental SHA-256.
class Sha256Hasher {
 public:
  Sha256Hasher();
  ~Sha256Hasher();
  Sha256Hasher(const Sha256Hasher&) = delete;
  Sha256Hasher& operator=(const Sha256Hasher&) = delete;
  void Update(absl::string_view data);
  // Hex digest; the hasher must not be updated afterwards.
  std::string FinishHex();

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace mtmarl

#endif  // MTMARL_COMMON_SHA256_H_

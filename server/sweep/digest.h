// File: server/sweep/digest.h
//
// SHA-256 helpers (OpenSSL libcrypto) for content addressing: cell and job
// ids, artifact digests ("sha256:<64 hex>"). Sha256Hasher is a streaming
// hasher owned by one thread; the free functions are thread-safe.
#ifndef MTMARL_SERVER_SWEEP_DIGEST_H_
#define MTMARL_SERVER_SWEEP_DIGEST_H_

#include <memory>
#include <string>

#include "absl/strings/string_view.h"

namespace mtmarl::sweep {

// Lower-case hex SHA-256 of `data` (64 characters).
std::string Sha256Hex(absl::string_view data);

// The first `hex_chars` characters of Sha256Hex(data).
std::string ShortHash(absl::string_view data, int hex_chars = 16);

// "sha256:" + Sha256Hex(data).
std::string ArtifactDigest(absl::string_view data);

// True for "sha256:" followed by exactly 64 lower-case hex characters.
bool IsValidDigest(absl::string_view digest);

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

}  // namespace mtmarl::sweep

#endif  // MTMARL_SERVER_SWEEP_DIGEST_H_

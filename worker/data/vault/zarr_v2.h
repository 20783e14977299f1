// File: worker/data/vault/zarr_v2.h
//
// The zarr v2 arrays a Flashbax vault keeps inside its OCDBT database
// (docs/datasets.md, "Flashbax vaults"): `.zarray` metadata of any shape
// and chunking (C order, little-endian or single-byte dtypes, filters null),
// chunk keys with the "." or "/" separator, and the chunk codecs tensorstore
// writes there: gzip (zlib), blosc 1.x (libblosc: lz4 and the other
// compressors it was built with, shuffles, memcpyed buffers) and null; zstd
// too. This is separate from worker/data/zarr.h, which serves our own
// datasets' narrower layout.
//
// Decoding a chunk returns the full chunk (zarr v2 pads edge chunks) or
// DATA_LOSS naming `where` when the stored bytes do not decode to exactly
// that size. Stateless functions; thread-safe.
#ifndef MTMARL_WORKER_DATA_VAULT_ZARR_V2_H_
#define MTMARL_WORKER_DATA_VAULT_ZARR_V2_H_

#include <cstdint>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"
#include "nlohmann/json.hpp"

namespace mtmarl::data::vault {

struct ZarrCompressor {
  enum class Id { kNone, kGzip, kBlosc, kZstd };
  Id id = Id::kNone;
  int level = 5;              // gzip / zstd level, blosc clevel
  std::string cname = "lz4";  // blosc
  int shuffle = -1;           // blosc: -1 auto, 0 none, 1 byte, 2 bit
  int blocksize = 0;          // blosc
};

struct ZarrArray {
  std::vector<int64_t> shape;
  std::vector<int64_t> chunks;
  std::string dtype;  // "<f4", "|b1", ...
  char kind = 'f';    // numpy kind: b i u f
  int item_size = 4;
  nlohmann::json fill_value;  // null = zeros
  ZarrCompressor compressor;
  char separator = '.';

  int64_t chunk_elements() const;
  int64_t chunk_bytes() const { return chunk_elements() * item_size; }
  // Number of chunks along dimension d.
  int64_t grid(size_t d) const;
  // "<i0>.<i1>..." (one index per dimension).
  std::string ChunkKey(const std::vector<int64_t>& index) const;
  // The chunk that is stored nowhere: fill_value repeated.
  std::string FillChunk() const;

  // INVALID_ARGUMENT for malformed or unsupported metadata (order "F",
  // filters, big-endian, object dtypes), naming `where`.
  static absl::StatusOr<ZarrArray> Parse(absl::string_view json,
                                         const std::string& where);
  nlohmann::json ToJson() const;
};

// Decodes stored chunk bytes to exactly chunk_bytes().
absl::StatusOr<std::string> DecodeZarrChunk(const ZarrArray& array,
                                            absl::string_view stored,
                                            const std::string& where);
// Encodes raw chunk bytes (chunk_bytes() long) with the array's compressor.
absl::StatusOr<std::string> EncodeZarrChunk(const ZarrArray& array,
                                            absl::string_view raw);

}  // namespace mtmarl::data::vault

#endif  // MTMARL_WORKER_DATA_VAULT_ZARR_V2_H_

// File: worker/data/zarr.h
//
// A minimal Zarr v2 array layer (directory store, "." dimension separator,
// C order, little-endian) for the offline datasets: a streaming chunk writer
// and a verifying chunk reader. Only what the datasets need is supported:
// chunking along the first (time) axis with every other axis whole, dtypes
// <f4 <i4 |u1 |b1, and compressor null (raw bytes) or numcodecs' "zstd"
// (a plain zstd frame with the content size in its header, which numcodecs
// 0.11 / python3-zarr 2.13 decode).
//
// Integrity: every chunk written is hashed (SHA-256 of the stored bytes, i.e.
// after compression); a reader given the expected hashes checks each chunk it
// loads and returns DATA_LOSS naming the file on a mismatch, a missing file or
// a chunk that does not decode to the full chunk size.
//
// Thread-safety: an ArrayWriter is single-threaded. ArrayReader::ReadChunk
// is thread-safe (const, no shared state); MapChunk is thread-safe too.
#ifndef MTMARL_WORKER_DATA_ZARR_H_
#define MTMARL_WORKER_DATA_ZARR_H_

#include <cstdint>
#include <map>
#include <memory>
#include <mutex>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"
#include "nlohmann/json.hpp"

namespace mtmarl::data {

enum class DType { kFloat32, kInt32, kUInt8, kBool };
int DTypeSize(DType dtype);
const char* DTypeZarrName(DType dtype);  // "<f4" | "<i4" | "|u1" | "|b1"
absl::StatusOr<DType> ParseZarrDType(absl::string_view name);

enum class Compressor { kNone, kZstd };
const char* CompressorName(Compressor compressor);  // "none" | "zstd"
// Accepts "none" / "raw" / "zstd"; INVALID_ARGUMENT otherwise.
absl::StatusOr<Compressor> ParseCompressor(absl::string_view name);

// Lower-case hex SHA-256 (OpenSSL libcrypto).
std::string Sha256Hex(const void* data, size_t size);

// Shape, chunking and encoding of one array. shape[0] is the number of rows
// (time steps); chunks = {chunk_rows, shape[1], shape[2], ...}.
struct ArrayMeta {
  std::vector<int64_t> shape;
  std::vector<int64_t> chunks;
  DType dtype = DType::kFloat32;
  Compressor compressor = Compressor::kZstd;
  int level = 3;  // zstd level

  int64_t rows() const { return shape.empty() ? 0 : shape[0]; }
  int64_t chunk_rows() const { return chunks.empty() ? 0 : chunks[0]; }
  // Elements of one row (product of the inner dimensions).
  int64_t row_elements() const;
  int64_t row_bytes() const { return row_elements() * DTypeSize(dtype); }
  int64_t chunk_bytes() const { return chunk_rows() * row_bytes(); }
  int64_t num_chunks() const;
  // Zarr v2 chunk key of time chunk `index`: "index.0.0" (one ".0" per inner
  // dim).
  std::string ChunkKey(int64_t index) const;
  // The `.zarray` document.
  nlohmann::json ToZarrJson() const;
  // Parses a `.zarray` document; `where` names the file in errors.
  // INVALID_ARGUMENT for anything this layer does not support.
  static absl::StatusOr<ArrayMeta> FromZarrJson(const nlohmann::json& zarray,
                                                const std::string& where);
};

// Picks the time-chunk length for rows of `row_bytes`: the power of two whose
// chunk is closest to, and not above, `target_bytes` (at least 16 rows).
int64_t ChooseChunkRows(int64_t row_bytes, int64_t target_bytes);

// Encodes / decodes one chunk's bytes. Decode checks the decoded size.
absl::StatusOr<std::string> EncodeChunk(Compressor compressor, int level,
                                        const void* raw, size_t size);
absl::Status DecodeChunk(Compressor compressor, absl::string_view stored,
                         void* raw, size_t size, const std::string& where);

// Flushes the filesystem holding `dir` to stable storage (syncfs): the
// durability point after a batch of chunk writes.
absl::Status SyncFilesystem(const std::string& dir);

// Streams rows into `<dir>/` (the array's directory): each full chunk is
// encoded and written as soon as it fills (temp file + rename, so never seen
// half-written; not fsync'ed per chunk: call SyncFilesystem at durability
// points). Owns the partial last chunk in memory. Not thread-safe.
class ArrayWriter {
 public:
  // `meta.shape[0]` is ignored (rows are counted as they are appended).
  // Creates `dir` if needed.
  static absl::StatusOr<std::unique_ptr<ArrayWriter>> Create(std::string dir,
                                                             ArrayMeta meta);

  // Appends `n` rows (n * row_bytes bytes).
  absl::Status Append(const void* rows, int64_t n);
  // Writes the partial last chunk (zero-padded, as zarr v2 stores edge
  // chunks) so everything appended so far is on disk.
  absl::Status Flush();
  // Flush, then writes `.zarray` with the final row count and `.zattrs`.
  absl::Status Finish(const nlohmann::json& attrs);

  // Resumes an array whose first `rows` rows are on disk in `dir` (e.g. after
  // an interrupted collection): reloads the partial last chunk. `hashes` are
  // the recorded hashes of the full chunks below it.
  absl::Status Restore(int64_t rows, std::map<int64_t, std::string> hashes);

  int64_t rows() const { return rows_; }
  const ArrayMeta& meta() const { return meta_; }
  const std::string& dir() const { return dir_; }
  // SHA-256 of the stored bytes of every chunk written, by chunk index.
  const std::map<int64_t, std::string>& chunk_hashes() const { return hashes_; }

 private:
  ArrayWriter() = default;
  absl::Status WriteChunk(int64_t index, const uint8_t* raw);

  std::string dir_;
  ArrayMeta meta_;
  int64_t rows_ = 0;
  std::vector<uint8_t> tail_;  // one chunk; rows_ % chunk_rows rows valid
  std::map<int64_t, std::string> hashes_;
};

// Reads the chunks of one array written by ArrayWriter (or any zarr v2 array
// within the supported subset).
class ArrayReader {
 public:
  // Opens `<dir>/.zarray`. `expected` maps chunk index -> SHA-256 hex; when
  // non-empty every chunk read is verified and a chunk missing from it is
  // DATA_LOSS. `label` prefixes error messages (e.g. the dataset dir).
  static absl::StatusOr<std::unique_ptr<ArrayReader>> Open(
      std::string dir, std::map<int64_t, std::string> expected = {});
  ~ArrayReader();
  ArrayReader(const ArrayReader&) = delete;
  ArrayReader& operator=(const ArrayReader&) = delete;

  const ArrayMeta& meta() const { return meta_; }
  const std::string& dir() const { return dir_; }

  // Reads, verifies and decodes chunk `index` into `out` (chunk_bytes()).
  absl::Status ReadChunk(int64_t index, std::vector<uint8_t>* out) const;
  // Uncompressed arrays only: maps chunk `index` read-only (verified once,
  // on first map) and returns its bytes; valid for the reader's lifetime.
  absl::StatusOr<const uint8_t*> MapChunk(int64_t index) const;
  // Reads rows [start, start + n) into `dst` through ReadChunk (no cache;
  // for streaming scans such as statistics).
  absl::Status ReadRows(int64_t start, int64_t n, void* dst) const;

 private:
  ArrayReader() = default;
  std::string ChunkPath(int64_t index) const;
  absl::Status Verify(int64_t index, const void* data, size_t size) const;

  std::string dir_;
  ArrayMeta meta_;
  std::map<int64_t, std::string> expected_;
  mutable std::mutex map_mu_;
  mutable std::vector<const uint8_t*> maps_;  // per chunk; nullptr = not mapped
  mutable std::vector<size_t> map_sizes_;
};

}  // namespace mtmarl::data

#endif  // MTMARL_WORKER_DATA_ZARR_H_

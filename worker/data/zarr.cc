#include "worker/data/zarr.h"

#include <fcntl.h>
#include <openssl/evp.h>
#include <sys/mman.h>
#include <sys/stat.h>
#include <unistd.h>
#include <zstd.h>

#include <cerrno>
#include <cstring>
#include <utility>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_join.h"
#include "common/file_util.h"
#include "common/status_macros.h"

namespace mtmarl::data {

int DTypeSize(DType dtype) {
  switch (dtype) {
    case DType::kFloat32:
    case DType::kInt32:
      return 4;
    case DType::kUInt8:
    case DType::kBool:
      return 1;
  }
  return 1;
}

const char* DTypeZarrName(DType dtype) {
  switch (dtype) {
    case DType::kFloat32:
      return "<f4";
    case DType::kInt32:
      return "<i4";
    case DType::kUInt8:
      return "|u1";
    case DType::kBool:
      return "|b1";
  }
  return "?";
}

absl::StatusOr<DType> ParseZarrDType(absl::string_view name) {
  if (name == "<f4") return DType::kFloat32;
  if (name == "<i4") return DType::kInt32;
  if (name == "|u1") return DType::kUInt8;
  if (name == "|b1") return DType::kBool;
  return absl::InvalidArgumentError(absl::StrCat(
      "unsupported zarr dtype '", name, "' (supported: <f4 <i4 |u1 |b1)"));
}

const char* CompressorName(Compressor compressor) {
  return compressor == Compressor::kZstd ? "zstd" : "none";
}

absl::StatusOr<Compressor> ParseCompressor(absl::string_view name) {
  if (name == "zstd") return Compressor::kZstd;
  if (name == "none" || name == "raw") return Compressor::kNone;
  return absl::InvalidArgumentError(
      absl::StrCat("unknown compressor '", name, "' (use zstd or none)"));
}

std::string Sha256Hex(const void* data, size_t size) {
  unsigned char digest[EVP_MAX_MD_SIZE];
  unsigned int len = 0;
  EVP_Digest(data, size, digest, &len, EVP_sha256(), nullptr);
  static const char kHex[] = "0123456789abcdef";
  std::string out(2 * len, '0');
  for (unsigned int i = 0; i < len; ++i) {
    out[2 * i] = kHex[digest[i] >> 4];
    out[2 * i + 1] = kHex[digest[i] & 15];
  }
  return out;
}

int64_t ArrayMeta::row_elements() const {
  int64_t n = 1;
  for (size_t i = 1; i < shape.size(); ++i) n *= shape[i];
  return n;
}

int64_t ArrayMeta::num_chunks() const {
  if (chunk_rows() <= 0) return 0;
  return (rows() + chunk_rows() - 1) / chunk_rows();
}

std::string ArrayMeta::ChunkKey(int64_t index) const {
  std::string key = absl::StrCat(index);
  for (size_t i = 1; i < shape.size(); ++i) key += ".0";
  return key;
}

nlohmann::json ArrayMeta::ToZarrJson() const {
  nlohmann::json j;
  j["zarr_format"] = 2;
  j["shape"] = shape;
  j["chunks"] = chunks;
  j["dtype"] = DTypeZarrName(dtype);
  if (compressor == Compressor::kZstd) {
    j["compressor"] = {{"id", "zstd"}, {"level", level}};
  } else {
    j["compressor"] = nullptr;
  }
  if (dtype == DType::kFloat32) {
    j["fill_value"] = 0.0;
  } else if (dtype == DType::kBool) {
    j["fill_value"] = false;
  } else {
    j["fill_value"] = 0;
  }
  j["order"] = "C";
  j["filters"] = nullptr;
  j["dimension_separator"] = ".";
  return j;
}

absl::StatusOr<ArrayMeta> ArrayMeta::FromZarrJson(const nlohmann::json& z,
                                                  const std::string& where) {
  auto bad = [&](absl::string_view what) {
    return absl::InvalidArgumentError(absl::StrCat(where, ": ", what));
  };
  try {
    if (!z.is_object()) return bad("not a JSON object");
    if (z.value("zarr_format", 0) != 2) return bad("zarr_format must be 2");
    ArrayMeta m;
    m.shape = z.at("shape").get<std::vector<int64_t>>();
    m.chunks = z.at("chunks").get<std::vector<int64_t>>();
    if (m.shape.empty() || m.shape.size() != m.chunks.size()) {
      return bad("shape and chunks must be non-empty and of equal rank");
    }
    for (size_t i = 0; i < m.shape.size(); ++i) {
      if (m.shape[i] < 0 || m.chunks[i] <= 0)
        return bad("negative shape or non-positive chunk");
      if (i > 0 && m.chunks[i] != m.shape[i]) {
        return bad("only chunking along the first axis is supported");
      }
    }
    ASSIGN_OR_RETURN(m.dtype, ParseZarrDType(z.at("dtype").get<std::string>()));
    if (z.value("order", std::string("C")) != "C")
      return bad("order must be \"C\"");
    if (z.contains("filters") && !z["filters"].is_null())
      return bad("filters are not supported");
    if (z.contains("dimension_separator") && z["dimension_separator"] != ".") {
      return bad("dimension_separator must be \".\"");
    }
    const nlohmann::json& c = z.at("compressor");
    if (c.is_null()) {
      m.compressor = Compressor::kNone;
    } else if (c.is_object() && c.value("id", "") == "zstd") {
      m.compressor = Compressor::kZstd;
      m.level = c.value("level", 3);
    } else {
      return bad(
          absl::StrCat("unsupported compressor ", c.dump(), " (null or zstd)"));
    }
    return m;
  } catch (const nlohmann::json::exception& e) {
    return bad(absl::StrCat("malformed .zarray: ", e.what()));
  }
}

int64_t ChooseChunkRows(int64_t row_bytes, int64_t target_bytes) {
  int64_t rows = 16;
  while (rows * 2 * row_bytes <= target_bytes) rows *= 2;
  return rows;
}

absl::StatusOr<std::string> EncodeChunk(Compressor compressor, int level,
                                        const void* raw, size_t size) {
  if (compressor == Compressor::kNone) {
    return std::string(static_cast<const char*>(raw), size);
  }
  std::string out(ZSTD_compressBound(size), '\0');
  // ZSTD_compress writes the content size into the frame header, which
  // numcodecs' Zstd.decode needs.
  const size_t n = ZSTD_compress(out.data(), out.size(), raw, size, level);
  if (ZSTD_isError(n)) {
    return absl::InternalError(
        absl::StrCat("zstd compression failed: ", ZSTD_getErrorName(n)));
  }
  out.resize(n);
  return out;
}

absl::Status DecodeChunk(Compressor compressor, absl::string_view stored,
                         void* raw, size_t size, const std::string& where) {
  if (compressor == Compressor::kNone) {
    if (stored.size() != size) {
      return absl::DataLossError(absl::StrCat(
          where, ": chunk has ", stored.size(), " bytes, expected ", size));
    }
    std::memcpy(raw, stored.data(), size);
    return absl::OkStatus();
  }
  const unsigned long long content =
      ZSTD_getFrameContentSize(stored.data(), stored.size());
  if (content == ZSTD_CONTENTSIZE_ERROR || content != size) {
    return absl::DataLossError(
        absl::StrCat(where, ": not a zstd frame of ", size, " bytes"));
  }
  const size_t n = ZSTD_decompress(raw, size, stored.data(), stored.size());
  if (ZSTD_isError(n) || n != size) {
    return absl::DataLossError(
        absl::StrCat(where, ": zstd decode failed (",
                     ZSTD_isError(n) ? ZSTD_getErrorName(n) : "short", ")"));
  }
  return absl::OkStatus();
}

// ---------------------------------------------------------------- writer ---

absl::StatusOr<std::unique_ptr<ArrayWriter>> ArrayWriter::Create(
    std::string dir, ArrayMeta meta) {
  if (meta.shape.empty() || meta.chunks.size() != meta.shape.size() ||
      meta.chunk_rows() <= 0) {
    return absl::InvalidArgumentError(
        absl::StrCat("bad array layout for ", dir));
  }
  RETURN_IF_ERROR(MakeDirs(dir));
  auto w = std::unique_ptr<ArrayWriter>(new ArrayWriter());
  w->dir_ = std::move(dir);
  w->meta_ = std::move(meta);
  w->meta_.shape[0] = 0;
  w->tail_.assign(static_cast<size_t>(w->meta_.chunk_bytes()), 0);
  return w;
}

absl::Status SyncFilesystem(const std::string& dir) {
  const int fd = ::open(dir.c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC);
  if (fd < 0) {
    return absl::InternalError(
        absl::StrCat("cannot open '", dir, "': ", std::strerror(errno)));
  }
  const int rc = ::syncfs(fd);
  const int err = errno;
  ::close(fd);
  if (rc != 0) {
    return absl::InternalError(
        absl::StrCat("syncfs '", dir, "': ", std::strerror(err)));
  }
  return absl::OkStatus();
}

absl::Status ArrayWriter::WriteChunk(int64_t index, const uint8_t* raw) {
  ASSIGN_OR_RETURN(
      std::string stored,
      EncodeChunk(meta_.compressor, meta_.level, raw, tail_.size()));
  hashes_[index] = Sha256Hex(stored.data(), stored.size());
  // Atomic (readers never see a partial chunk) but not fsync'ed: a per-chunk
  // fsync dominated collection time; SyncFilesystem() at each commit is the
  // durability point.
  AtomicWriteOptions no_fsync;
  no_fsync.fsync = false;
  return WriteFileAtomic(absl::StrCat(dir_, "/", meta_.ChunkKey(index)), stored,
                         no_fsync);
}

absl::Status ArrayWriter::Append(const void* rows, int64_t n) {
  const int64_t rb = meta_.row_bytes();
  const int64_t cr = meta_.chunk_rows();
  const uint8_t* src = static_cast<const uint8_t*>(rows);
  while (n > 0) {
    const int64_t in_chunk = rows_ % cr;
    const int64_t take = std::min(n, cr - in_chunk);
    std::memcpy(tail_.data() + in_chunk * rb, src,
                static_cast<size_t>(take * rb));
    rows_ += take;
    src += take * rb;
    n -= take;
    if (rows_ % cr == 0) {
      RETURN_IF_ERROR(WriteChunk(rows_ / cr - 1, tail_.data()));
      std::memset(tail_.data(), 0, tail_.size());
    }
  }
  meta_.shape[0] = rows_;
  return absl::OkStatus();
}

absl::Status ArrayWriter::Flush() {
  const int64_t cr = meta_.chunk_rows();
  if (rows_ % cr == 0) return absl::OkStatus();
  return WriteChunk(rows_ / cr,
                    tail_.data());  // tail beyond the valid rows is zero
}

absl::Status ArrayWriter::Finish(const nlohmann::json& attrs) {
  RETURN_IF_ERROR(Flush());
  meta_.shape[0] = rows_;
  RETURN_IF_ERROR(
      WriteFileAtomic(dir_ + "/.zarray", meta_.ToZarrJson().dump(2)));
  return WriteFileAtomic(dir_ + "/.zattrs", attrs.dump(2));
}

absl::Status ArrayWriter::Restore(int64_t rows,
                                  std::map<int64_t, std::string> hashes) {
  const int64_t cr = meta_.chunk_rows();
  rows_ = rows;
  meta_.shape[0] = rows;
  hashes_ = std::move(hashes);
  std::memset(tail_.data(), 0, tail_.size());
  const int64_t valid = rows % cr;
  if (valid == 0) return absl::OkStatus();
  // The partial chunk on disk may hold rows appended after the last commit
  // (the data are append-only and deterministic), so only its first `valid`
  // rows are taken; its hash is recomputed when it is next written.
  const std::string path = absl::StrCat(dir_, "/", meta_.ChunkKey(rows / cr));
  ASSIGN_OR_RETURN(std::string stored, ReadFile(path));
  std::vector<uint8_t> raw(tail_.size());
  RETURN_IF_ERROR(
      DecodeChunk(meta_.compressor, stored, raw.data(), raw.size(), path));
  std::memcpy(tail_.data(), raw.data(),
              static_cast<size_t>(valid * meta_.row_bytes()));
  return absl::OkStatus();
}

// ---------------------------------------------------------------- reader ---

absl::StatusOr<std::unique_ptr<ArrayReader>> ArrayReader::Open(
    std::string dir, std::map<int64_t, std::string> expected) {
  const std::string zpath = dir + "/.zarray";
  auto text = ReadFile(zpath);
  if (!text.ok()) {
    return absl::Status(text.status().code(),
                        absl::StrCat("cannot read zarr array metadata ", zpath,
                                     ": ", text.status().message()));
  }
  nlohmann::json z =
      nlohmann::json::parse(*text, nullptr, /*allow_exceptions=*/false);
  if (z.is_discarded())
    return absl::InvalidArgumentError(zpath + ": not valid JSON");
  ASSIGN_OR_RETURN(ArrayMeta meta, ArrayMeta::FromZarrJson(z, zpath));
  auto r = std::unique_ptr<ArrayReader>(new ArrayReader());
  r->dir_ = std::move(dir);
  r->meta_ = std::move(meta);
  r->expected_ = std::move(expected);
  r->maps_.assign(static_cast<size_t>(r->meta_.num_chunks()), nullptr);
  r->map_sizes_.assign(r->maps_.size(), 0);
  return r;
}

ArrayReader::~ArrayReader() {
  for (size_t i = 0; i < maps_.size(); ++i) {
    if (maps_[i] != nullptr)
      ::munmap(const_cast<uint8_t*>(maps_[i]), map_sizes_[i]);
  }
}

std::string ArrayReader::ChunkPath(int64_t index) const {
  return absl::StrCat(dir_, "/", meta_.ChunkKey(index));
}

absl::Status ArrayReader::Verify(int64_t index, const void* data,
                                 size_t size) const {
  if (expected_.empty()) return absl::OkStatus();
  auto it = expected_.find(index);
  if (it == expected_.end()) {
    return absl::DataLossError(absl::StrCat(
        ChunkPath(index), ": chunk not listed in the dataset manifest"));
  }
  const std::string got = Sha256Hex(data, size);
  if (got != it->second) {
    return absl::DataLossError(absl::StrCat(
        ChunkPath(index), ": chunk is corrupted or truncated (sha256 ", got,
        ", manifest says ", it->second, ")"));
  }
  return absl::OkStatus();
}

absl::Status ArrayReader::ReadChunk(int64_t index,
                                    std::vector<uint8_t>* out) const {
  if (index < 0 || index >= meta_.num_chunks()) {
    return absl::OutOfRangeError(
        absl::StrCat(dir_, ": chunk ", index, " out of range"));
  }
  const std::string path = ChunkPath(index);
  auto stored = ReadFile(path);
  if (!stored.ok()) {
    return absl::DataLossError(absl::StrCat(
        path,
        ": chunk file missing or unreadable: ", stored.status().message()));
  }
  RETURN_IF_ERROR(Verify(index, stored->data(), stored->size()));
  out->resize(static_cast<size_t>(meta_.chunk_bytes()));
  return DecodeChunk(meta_.compressor, *stored, out->data(), out->size(), path);
}

absl::StatusOr<const uint8_t*> ArrayReader::MapChunk(int64_t index) const {
  if (meta_.compressor != Compressor::kNone) {
    return absl::FailedPreconditionError(
        dir_ + ": MapChunk needs an uncompressed array");
  }
  if (index < 0 || index >= meta_.num_chunks()) {
    return absl::OutOfRangeError(
        absl::StrCat(dir_, ": chunk ", index, " out of range"));
  }
  std::lock_guard<std::mutex> lock(map_mu_);
  if (maps_[index] != nullptr) return maps_[index];
  const std::string path = ChunkPath(index);
  const size_t size = static_cast<size_t>(meta_.chunk_bytes());
  const int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
  if (fd < 0) {
    return absl::DataLossError(absl::StrCat(
        path, ": chunk file missing or unreadable: ", std::strerror(errno)));
  }
  struct stat st;
  if (::fstat(fd, &st) != 0 || static_cast<size_t>(st.st_size) != size) {
    ::close(fd);
    return absl::DataLossError(absl::StrCat(path, ": chunk has ", st.st_size,
                                            " bytes, expected ", size,
                                            " (truncated?)"));
  }
  void* p = ::mmap(nullptr, size, PROT_READ, MAP_PRIVATE, fd, 0);
  ::close(fd);
  if (p == MAP_FAILED) {
    return absl::InternalError(
        absl::StrCat(path, ": mmap failed: ", std::strerror(errno)));
  }
  absl::Status verified = Verify(index, p, size);
  if (!verified.ok()) {
    ::munmap(p, size);
    return verified;
  }
  maps_[index] = static_cast<const uint8_t*>(p);
  map_sizes_[index] = size;
  return maps_[index];
}

absl::Status ArrayReader::ReadRows(int64_t start, int64_t n, void* dst) const {
  if (start < 0 || n < 0 || start + n > meta_.rows()) {
    return absl::OutOfRangeError(absl::StrCat(dir_, ": rows [", start, ", ",
                                              start + n, ") outside [0, ",
                                              meta_.rows(), ")"));
  }
  const int64_t cr = meta_.chunk_rows();
  const int64_t rb = meta_.row_bytes();
  uint8_t* out = static_cast<uint8_t*>(dst);
  std::vector<uint8_t> chunk;
  while (n > 0) {
    const int64_t c = start / cr;
    const int64_t off = start % cr;
    const int64_t take = std::min(n, cr - off);
    RETURN_IF_ERROR(ReadChunk(c, &chunk));
    std::memcpy(out, chunk.data() + off * rb, static_cast<size_t>(take * rb));
    out += take * rb;
    start += take;
    n -= take;
  }
  return absl::OkStatus();
}

}  // namespace mtmarl::data

#include "worker/data/vault/ocdbt.h"

#include <zstd.h>

#include <algorithm>
#include <cstring>
#include <functional>
#include <utility>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "common/status_macros.h"

namespace mtmarl::data::vault {
namespace {

// Bound on the paths a data-file table may expand to (prefix sharing).
constexpr uint64_t kMaxTablePathBytes = 16 << 20;

const std::array<uint32_t, 256>& CrcTable() {
  static const std::array<uint32_t, 256> table = [] {
    std::array<uint32_t, 256> t{};
    for (uint32_t i = 0; i < 256; ++i) {
      uint32_t c = i;
      for (int k = 0; k < 8; ++k) c = (c & 1) ? (c >> 1) ^ 0x82F63B78u : c >> 1;
      t[i] = c;
    }
    return t;
  }();
  return table;
}

void PutVarint(std::string* out, uint64_t v) {
  while (v >= 0x80) {
    out->push_back(static_cast<char>((v & 0x7f) | 0x80));
    v >>= 7;
  }
  out->push_back(static_cast<char>(v));
}

void PutU32LE(std::string* out, uint32_t v) {
  for (int i = 0; i < 4; ++i) out->push_back(static_cast<char>(v >> (8 * i)));
}

void PutU64LE(std::string* out, uint64_t v) {
  for (int i = 0; i < 8; ++i) out->push_back(static_cast<char>(v >> (8 * i)));
}

absl::Status DataLoss(const std::string& where, absl::string_view what) {
  return absl::DataLossError(absl::StrCat(where, ": ", what));
}

size_t CommonPrefix(absl::string_view a, absl::string_view b) {
  size_t n = std::min(a.size(), b.size()), i = 0;
  while (i < n && a[i] == b[i]) ++i;
  return i;
}

// Index of `file` in `files`, appending it when new.
uint64_t FileIndex(std::vector<DataFileId>* files, const DataFileId& file) {
  for (size_t i = 0; i < files->size(); ++i)
    if ((*files)[i] == file) return i;
  files->push_back(file);
  return files->size() - 1;
}

absl::Status ReadFileIndex(ByteCursor& in, const std::vector<DataFileId>& files,
                           DataFileId* out) {
  uint64_t index = 0;
  RETURN_IF_ERROR(in.Varint(&index));
  if (index >= files.size()) {
    return in.Error(absl::StrCat("data file id ", index, " outside [0, ",
                                 files.size(), ")"));
  }
  *out = files[index];
  return absl::OkStatus();
}

absl::Status CheckRange(ByteCursor& in, uint64_t offset, uint64_t length) {
  if (offset + length < offset) {
    return in.Error(
        absl::StrCat("offset ", offset, " + length ", length, " overflows"));
  }
  return absl::OkStatus();
}

absl::Status ReadStats(ByteCursor& in, size_t n,
                       const std::function<NodeStatistics&(size_t)>& at) {
  for (size_t i = 0; i < n; ++i) RETURN_IF_ERROR(in.Varint(&at(i).num_keys));
  for (size_t i = 0; i < n; ++i)
    RETURN_IF_ERROR(in.Varint(&at(i).num_tree_bytes));
  for (size_t i = 0; i < n; ++i)
    RETURN_IF_ERROR(in.Varint(&at(i).num_indirect_value_bytes));
  return absl::OkStatus();
}

// Decodes the key columns shared by leaf and interior nodes.
absl::Status ReadKeys(ByteCursor& in, size_t n, bool interior,
                      std::vector<std::string>* keys,
                      std::vector<uint64_t>* subtree_prefix) {
  std::vector<uint64_t> prefix(n, 0), suffix(n, 0);
  for (size_t i = 1; i < n; ++i)
    RETURN_IF_ERROR(in.VarintAtMost(kMaxKeyLength, &prefix[i], "key prefix"));
  for (size_t i = 0; i < n; ++i)
    RETURN_IF_ERROR(in.VarintAtMost(kMaxKeyLength, &suffix[i], "key suffix"));
  if (interior) {
    subtree_prefix->assign(n, 0);
    for (size_t i = 0; i < n; ++i) {
      RETURN_IF_ERROR(in.VarintAtMost(kMaxKeyLength, &(*subtree_prefix)[i],
                                      "subtree common prefix"));
    }
  }
  keys->resize(n);
  for (size_t i = 0; i < n; ++i) {
    const size_t prev_len = i == 0 ? 0 : (*keys)[i - 1].size();
    if (prefix[i] > prev_len) {
      return in.Error(absl::StrCat("key ", i, ": prefix length ", prefix[i],
                                   " exceeds previous key length ", prev_len));
    }
    if (prefix[i] + suffix[i] > kMaxKeyLength) {
      return in.Error(
          absl::StrCat("key ", i, ": length exceeds ", kMaxKeyLength));
    }
    absl::string_view s;
    RETURN_IF_ERROR(in.Bytes(suffix[i], &s));
    std::string key =
        i == 0 ? std::string() : (*keys)[i - 1].substr(0, prefix[i]);
    key.append(s.data(), s.size());
    if (i > 0 && !((*keys)[i - 1] < key)) {
      return in.Error(
          absl::StrCat("key ", i, ": keys not strictly increasing"));
    }
    if (interior && (*subtree_prefix)[i] > key.size()) {
      return in.Error(
          absl::StrCat("key ", i, ": subtree common prefix exceeds the key"));
    }
    (*keys)[i] = std::move(key);
  }
  return absl::OkStatus();
}

void WriteKeys(std::string* out, const std::vector<absl::string_view>& keys,
               const std::vector<uint64_t>* subtree_prefix) {
  std::vector<size_t> prefix(keys.size(), 0);
  for (size_t i = 1; i < keys.size(); ++i)
    prefix[i] = CommonPrefix(keys[i - 1], keys[i]);
  for (size_t i = 1; i < keys.size(); ++i) PutVarint(out, prefix[i]);
  for (size_t i = 0; i < keys.size(); ++i)
    PutVarint(out, keys[i].size() - prefix[i]);
  if (subtree_prefix != nullptr)
    for (uint64_t p : *subtree_prefix) PutVarint(out, p);
  for (size_t i = 0; i < keys.size(); ++i)
    out->append(keys[i].substr(prefix[i]).data(), keys[i].size() - prefix[i]);
}

}  // namespace

uint32_t Crc32c(absl::string_view data, uint32_t crc) {
  const auto& table = CrcTable();
  crc = ~crc;
  for (unsigned char c : data) crc = table[(crc ^ c) & 0xff] ^ (crc >> 8);
  return ~crc;
}

absl::Status ByteCursor::Error(absl::string_view what) const {
  return absl::DataLossError(
      absl::StrCat(where_, ": ", what, " at byte ", pos_));
}

absl::Status ByteCursor::Byte(uint8_t* out) {
  if (remaining() < 1) return Error("unexpected end of data");
  *out = static_cast<uint8_t>(data_[pos_++]);
  return absl::OkStatus();
}

absl::Status ByteCursor::Varint(uint64_t* out) {
  uint64_t v = 0;
  for (int i = 0; i < 10; ++i) {
    if (remaining() < 1) return Error("unexpected end of data in a varint");
    const uint8_t b = static_cast<uint8_t>(data_[pos_++]);
    if (i == 9 && b > 1) return Error("varint overflows 64 bits");
    v |= static_cast<uint64_t>(b & 0x7f) << (7 * i);
    if ((b & 0x80) == 0) {
      *out = v;
      return absl::OkStatus();
    }
  }
  return Error("varint longer than 10 bytes");
}

absl::Status ByteCursor::VarintAtMost(uint64_t max, uint64_t* out,
                                      absl::string_view what) {
  RETURN_IF_ERROR(Varint(out));
  if (*out > max) {
    return Error(absl::StrCat(what, " ", *out, " exceeds ", max));
  }
  return absl::OkStatus();
}

absl::Status ByteCursor::U32LE(uint32_t* out) {
  if (remaining() < 4) return Error("unexpected end of data");
  uint32_t v = 0;
  for (int i = 0; i < 4; ++i)
    v |= static_cast<uint32_t>(static_cast<uint8_t>(data_[pos_ + i]))
         << (8 * i);
  pos_ += 4;
  *out = v;
  return absl::OkStatus();
}

absl::Status ByteCursor::U64LE(uint64_t* out) {
  if (remaining() < 8) return Error("unexpected end of data");
  uint64_t v = 0;
  for (int i = 0; i < 8; ++i)
    v |= static_cast<uint64_t>(static_cast<uint8_t>(data_[pos_ + i]))
         << (8 * i);
  pos_ += 8;
  *out = v;
  return absl::OkStatus();
}

absl::Status ByteCursor::Bytes(uint64_t n, absl::string_view* out) {
  if (n > remaining()) {
    return Error(absl::StrCat("unexpected end of data (", n, " bytes wanted, ",
                              remaining(), " left)"));
  }
  *out = data_.substr(pos_, n);
  pos_ += n;
  return absl::OkStatus();
}

absl::StatusOr<std::string> DecodeEnvelope(absl::string_view encoded,
                                           uint32_t magic,
                                           const std::string& where,
                                           uint64_t max_body_bytes) {
  if (encoded.size() < 16) {
    return DataLoss(where, absl::StrCat("truncated: ", encoded.size(),
                                        " bytes, less than the 16-byte "
                                        "minimum encoding"));
  }
  uint32_t got = 0;
  for (int i = 0; i < 4; ++i)
    got = (got << 8) | static_cast<uint8_t>(encoded[i]);
  if (got != magic) {
    return DataLoss(
        where, absl::StrFormat("magic 0x%08x, expected 0x%08x", got, magic));
  }
  ByteCursor in(encoded.substr(0, encoded.size() - 4), where);
  absl::string_view skip;
  RETURN_IF_ERROR(in.Bytes(4, &skip));
  uint64_t length = 0, version = 0, compression = 0;
  RETURN_IF_ERROR(in.U64LE(&length));
  if (length != encoded.size()) {
    return DataLoss(where, absl::StrCat("length in header ", length,
                                        " but the encoding has ",
                                        encoded.size(), " bytes (truncated?)"));
  }
  RETURN_IF_ERROR(in.Varint(&version));
  if (version != 0) {
    return DataLoss(where, absl::StrCat("format version ", version,
                                        ", only version 0 is supported"));
  }
  RETURN_IF_ERROR(in.Varint(&compression));
  uint32_t stored_crc = 0;
  ByteCursor tail(encoded.substr(encoded.size() - 4), where);
  RETURN_IF_ERROR(tail.U32LE(&stored_crc));
  const uint32_t crc = Crc32c(encoded.substr(0, encoded.size() - 4));
  if (crc != stored_crc) {
    return DataLoss(where, absl::StrFormat("CRC-32C mismatch: stored 0x%08x, "
                                           "computed 0x%08x",
                                           stored_crc, crc));
  }
  absl::string_view body;
  RETURN_IF_ERROR(in.Bytes(in.remaining(), &body));
  if (compression == 0) {
    if (body.size() > max_body_bytes) {
      return DataLoss(where, absl::StrCat("body of ", body.size(),
                                          " bytes exceeds ", max_body_bytes));
    }
    return std::string(body);
  }
  if (compression != 1) {
    return DataLoss(where, absl::StrCat("unsupported compression ", compression,
                                        " (0 none, 1 zstd)"));
  }
  std::unique_ptr<ZSTD_DCtx, size_t (*)(ZSTD_DCtx*)> ctx(ZSTD_createDCtx(),
                                                         ZSTD_freeDCtx);
  std::string out;
  ZSTD_inBuffer src{body.data(), body.size(), 0};
  size_t ret = 0;
  char buf[1 << 16];
  for (;;) {
    ZSTD_outBuffer dst{buf, sizeof(buf), 0};
    ret = ZSTD_decompressStream(ctx.get(), &dst, &src);
    if (ZSTD_isError(ret)) {
      return DataLoss(where,
                      absl::StrCat("zstd body: ", ZSTD_getErrorName(ret)));
    }
    out.append(buf, dst.pos);
    if (out.size() > max_body_bytes) {
      return DataLoss(where, absl::StrCat("decoded body exceeds ",
                                          max_body_bytes, " bytes"));
    }
    // All input consumed and the decoder had no more to give.
    if (src.pos == src.size && dst.pos < dst.size) break;
  }
  if (ret != 0) return DataLoss(where, "zstd body: truncated frame");
  return out;
}

std::string EncodeEnvelope(uint32_t magic, absl::string_view body, bool zstd,
                           int zstd_level) {
  std::string out;
  for (int i = 3; i >= 0; --i)
    out.push_back(static_cast<char>(magic >> (8 * i)));
  PutU64LE(&out, 0);  // length, filled below
  PutVarint(&out, 0);
  PutVarint(&out, zstd ? 1 : 0);
  if (zstd) {
    std::string z(ZSTD_compressBound(body.size()), '\0');
    const size_t n =
        ZSTD_compress(z.data(), z.size(), body.data(), body.size(), zstd_level);
    z.resize(ZSTD_isError(n) ? 0 : n);
    out += z;
  } else {
    out.append(body.data(), body.size());
  }
  const uint64_t length = out.size() + 4;
  for (int i = 0; i < 8; ++i) out[4 + i] = static_cast<char>(length >> (8 * i));
  PutU32LE(&out, Crc32c(out));
  return out;
}

absl::Status DecodeDataFileTable(ByteCursor& in,
                                 const std::string& transitive_path,
                                 std::vector<DataFileId>* files) {
  uint64_t n = 0;
  RETURN_IF_ERROR(in.VarintAtMost(kMaxNodeArity, &n, "num_files"));
  // Each file needs at least two length bytes: bound n by what is left.
  if (n > in.remaining()) {
    return in.Error(absl::StrCat("num_files ", n, " exceeds the bytes left"));
  }
  const uint64_t max_path =
      kMaxPathLength -
      std::min<uint64_t>(kMaxPathLength, transitive_path.size());
  std::vector<uint64_t> prefix(n, 0), suffix(n, 0), base(n, 0);
  for (uint64_t i = 1; i < n; ++i)
    RETURN_IF_ERROR(
        in.VarintAtMost(kMaxPathLength, &prefix[i], "path_prefix_length"));
  for (uint64_t i = 0; i < n; ++i)
    RETURN_IF_ERROR(
        in.VarintAtMost(kMaxPathLength, &suffix[i], "path_suffix_length"));
  for (uint64_t i = 0; i < n; ++i)
    RETURN_IF_ERROR(
        in.VarintAtMost(kMaxPathLength, &base[i], "base_path_length"));
  files->clear();
  files->reserve(n);
  std::string prev;  // previous path without the transitive part
  uint64_t total = 0;
  for (uint64_t i = 0; i < n; ++i) {
    if (prefix[i] > prev.size()) {
      return in.Error(absl::StrCat("path_prefix_length[", i, "] = ", prefix[i],
                                   " exceeds the previous path length ",
                                   prev.size()));
    }
    const uint64_t len = prefix[i] + suffix[i];
    if (len > max_path) {
      return in.Error(
          absl::StrCat("path_length[", i, "] = ", len, " exceeds ", max_path));
    }
    if (base[i] > len) {
      return in.Error(absl::StrCat("base_path_length[", i, "] = ", base[i],
                                   " exceeds path_length ", len));
    }
    const uint64_t prev_base = i == 0 ? 0 : base[i - 1];
    if (prefix[i] > std::min(prev_base, base[i]) && base[i] != prev_base) {
      return in.Error(absl::StrCat("path_prefix_length[", i, "] = ", prefix[i],
                                   " runs past a base path that differs from "
                                   "the previous one"));
    }
    total += len;
    if (total > kMaxTablePathBytes) {
      return in.Error("data-file table paths exceed 16 MiB");
    }
    absl::string_view s;
    RETURN_IF_ERROR(in.Bytes(suffix[i], &s));
    std::string path = prev.substr(0, prefix[i]);
    path.append(s.data(), s.size());
    files->push_back(DataFileId{transitive_path + path.substr(0, base[i]),
                                path.substr(base[i])});
    prev = std::move(path);
  }
  return absl::OkStatus();
}

std::string EncodeDataFileTable(const std::vector<DataFileId>& files) {
  std::string out;
  PutVarint(&out, files.size());
  std::vector<size_t> prefix(files.size(), 0);
  for (size_t i = 1; i < files.size(); ++i) {
    const DataFileId &a = files[i - 1], &b = files[i];
    size_t p = CommonPrefix(a.base_path, b.base_path);
    if (a.base_path.size() == b.base_path.size() && p == b.base_path.size())
      p += CommonPrefix(a.relative_path, b.relative_path);
    prefix[i] = p;
    PutVarint(&out, p);
  }
  for (size_t i = 0; i < files.size(); ++i)
    PutVarint(&out, files[i].path().size() - prefix[i]);
  for (const DataFileId& f : files) PutVarint(&out, f.base_path.size());
  for (size_t i = 0; i < files.size(); ++i)
    out += files[i].path().substr(prefix[i]);
  return out;
}

absl::StatusOr<OcdbtManifest> DecodeManifest(absl::string_view encoded,
                                             const std::string& where) {
  ASSIGN_OR_RETURN(std::string body,
                   DecodeEnvelope(encoded, kManifestMagic, where));
  ByteCursor in(body, where);
  OcdbtManifest m;
  absl::string_view uuid;
  RETURN_IF_ERROR(in.Bytes(16, &uuid));
  std::memcpy(m.config.uuid.data(), uuid.data(), 16);
  // Older OCDBT builds wrote no manifest_kind byte: a first byte > 1 is then
  // already max_inline_value_bytes.
  if (in.remaining() > 0 && static_cast<uint8_t>(body[in.pos()]) <= 1) {
    RETURN_IF_ERROR(in.Byte(&m.config.manifest_kind));
  }
  RETURN_IF_ERROR(in.VarintAtMost(UINT32_MAX, &m.config.max_inline_value_bytes,
                                  "max_inline_value_bytes"));
  RETURN_IF_ERROR(in.VarintAtMost(UINT32_MAX, &m.config.max_decoded_node_bytes,
                                  "max_decoded_node_bytes"));
  RETURN_IF_ERROR(in.Byte(&m.config.version_tree_arity_log2));
  if (m.config.version_tree_arity_log2 < 1 ||
      m.config.version_tree_arity_log2 > 16) {
    return in.Error(absl::StrCat("version_tree_arity_log2 ",
                                 m.config.version_tree_arity_log2,
                                 " outside [1, 16]"));
  }
  RETURN_IF_ERROR(in.Varint(&m.config.compression));
  if (m.config.compression == 1) {
    uint32_t level = 0;
    RETURN_IF_ERROR(in.U32LE(&level));
    m.config.zstd_level = static_cast<int32_t>(level);
  } else if (m.config.compression != 0) {
    return in.Error(
        absl::StrCat("unsupported config compression ", m.config.compression));
  }
  if (m.config.manifest_kind == 1) return m;  // config only

  std::vector<DataFileId> files;
  RETURN_IF_ERROR(DecodeDataFileTable(in, "", &files));
  uint64_t n = 0;
  RETURN_IF_ERROR(
      in.VarintAtMost(uint64_t{1} << m.config.version_tree_arity_log2, &n,
                      "number of inline versions"));
  if (n == 0) return in.Error("manifest holds no version");
  m.versions.resize(n);
  for (auto& v : m.versions) RETURN_IF_ERROR(in.Varint(&v.generation));
  for (auto& v : m.versions) RETURN_IF_ERROR(in.Byte(&v.root_height));
  for (auto& v : m.versions) {
    if (files.empty()) {
      uint64_t index = 0;
      RETURN_IF_ERROR(in.Varint(&index));
      v.root_missing = true;
    } else {
      RETURN_IF_ERROR(ReadFileIndex(in, files, &v.root.file));
    }
  }
  for (auto& v : m.versions) RETURN_IF_ERROR(in.Varint(&v.root.offset));
  for (auto& v : m.versions) {
    RETURN_IF_ERROR(in.Varint(&v.root.length));
    if (v.root.offset == UINT64_MAX && v.root.length == UINT64_MAX) {
      v.root_missing = true;
    } else {
      RETURN_IF_ERROR(CheckRange(in, v.root.offset, v.root.length));
    }
  }
  RETURN_IF_ERROR(ReadStats(
      in, n, [&](size_t i) -> NodeStatistics& { return m.versions[i].stats; }));
  for (auto& v : m.versions) RETURN_IF_ERROR(in.U64LE(&v.commit_time));
  for (size_t i = 1; i < n; ++i) {
    if (m.versions[i].generation <= m.versions[i - 1].generation) {
      return in.Error("inline versions not in increasing generation order");
    }
  }
  // Version-tree node references follow; the newest version is inline, so
  // they are not needed.
  return m;
}

std::string EncodeManifest(const OcdbtManifest& m, bool config_only) {
  std::string body(reinterpret_cast<const char*>(m.config.uuid.data()), 16);
  body.push_back(static_cast<char>(config_only ? 1 : 0));
  PutVarint(&body, m.config.max_inline_value_bytes);
  PutVarint(&body, m.config.max_decoded_node_bytes);
  body.push_back(static_cast<char>(m.config.version_tree_arity_log2));
  PutVarint(&body, m.config.compression);
  if (m.config.compression == 1)
    PutU32LE(&body, static_cast<uint32_t>(m.config.zstd_level));
  if (!config_only) {
    std::vector<DataFileId> files;
    std::vector<uint64_t> index;
    for (const VersionRef& v : m.versions)
      index.push_back(FileIndex(&files, v.root.file));
    body += EncodeDataFileTable(files);
    PutVarint(&body, m.versions.size());
    for (const VersionRef& v : m.versions) PutVarint(&body, v.generation);
    for (const VersionRef& v : m.versions)
      body.push_back(static_cast<char>(v.root_height));
    for (uint64_t i : index) PutVarint(&body, i);
    for (const VersionRef& v : m.versions) PutVarint(&body, v.root.offset);
    for (const VersionRef& v : m.versions) PutVarint(&body, v.root.length);
    for (const VersionRef& v : m.versions) PutVarint(&body, v.stats.num_keys);
    for (const VersionRef& v : m.versions)
      PutVarint(&body, v.stats.num_tree_bytes);
    for (const VersionRef& v : m.versions)
      PutVarint(&body, v.stats.num_indirect_value_bytes);
    for (const VersionRef& v : m.versions) PutU64LE(&body, v.commit_time);
    PutVarint(&body, 0);  // no version-tree nodes
  }
  return EncodeEnvelope(kManifestMagic, body, m.config.compression == 1,
                        m.config.zstd_level);
}

absl::StatusOr<BtreeNode> DecodeBtreeNode(absl::string_view encoded,
                                          const std::string& transitive_path,
                                          const std::string& where,
                                          uint64_t max_body_bytes) {
  ASSIGN_OR_RETURN(std::string body, DecodeEnvelope(encoded, kBtreeNodeMagic,
                                                    where, max_body_bytes));
  ByteCursor in(body, where);
  BtreeNode node;
  RETURN_IF_ERROR(in.Byte(&node.height));
  std::vector<DataFileId> files;
  RETURN_IF_ERROR(DecodeDataFileTable(in, transitive_path, &files));
  uint64_t n = 0;
  RETURN_IF_ERROR(in.VarintAtMost(kMaxNodeArity, &n, "num_entries"));
  if (n == 0) return in.Error("empty b-tree node");
  if (n > in.remaining()) {
    return in.Error(absl::StrCat("num_entries ", n, " exceeds the bytes left"));
  }
  std::vector<std::string> keys;
  std::vector<uint64_t> subtree_prefix;
  RETURN_IF_ERROR(ReadKeys(in, n, node.height > 0, &keys, &subtree_prefix));
  if (node.height == 0) {
    node.leaves.resize(n);
    std::vector<uint64_t> length(n, 0);
    for (auto& l : length) RETURN_IF_ERROR(in.Varint(&l));
    for (size_t i = 0; i < n; ++i) {
      uint8_t kind = 0;
      RETURN_IF_ERROR(in.Byte(&kind));
      if (kind > 1) {
        return in.Error(
            absl::StrCat("value_kind[", i, "] = ", kind, " outside [0, 1]"));
      }
      node.leaves[i].key = std::move(keys[i]);
      node.leaves[i].value.is_inline = kind == 0;
      node.leaves[i].value.location.length = length[i];
    }
    for (auto& l : node.leaves) {
      if (!l.value.is_inline)
        RETURN_IF_ERROR(ReadFileIndex(in, files, &l.value.location.file));
    }
    for (auto& l : node.leaves) {
      if (l.value.is_inline) continue;
      RETURN_IF_ERROR(in.Varint(&l.value.location.offset));
      RETURN_IF_ERROR(
          CheckRange(in, l.value.location.offset, l.value.location.length));
    }
    for (auto& l : node.leaves) {
      if (!l.value.is_inline) continue;
      absl::string_view v;
      RETURN_IF_ERROR(in.Bytes(l.value.location.length, &v));
      l.value.inline_value.assign(v.data(), v.size());
      l.value.location.length = 0;
    }
  } else {
    node.children.resize(n);
    for (size_t i = 0; i < n; ++i) {
      node.children[i].key = std::move(keys[i]);
      node.children[i].subtree_common_prefix_length = subtree_prefix[i];
    }
    for (auto& c : node.children)
      RETURN_IF_ERROR(ReadFileIndex(in, files, &c.location.file));
    for (auto& c : node.children)
      RETURN_IF_ERROR(in.Varint(&c.location.offset));
    for (auto& c : node.children) {
      RETURN_IF_ERROR(in.Varint(&c.location.length));
      RETURN_IF_ERROR(CheckRange(in, c.location.offset, c.location.length));
    }
    RETURN_IF_ERROR(ReadStats(in, n, [&](size_t i) -> NodeStatistics& {
      return node.children[i].stats;
    }));
  }
  if (in.remaining() != 0) {
    return in.Error(absl::StrCat(in.remaining(), " trailing bytes"));
  }
  return node;
}

std::string EncodeBtreeNode(const BtreeNode& node, bool zstd, int zstd_level) {
  std::string body(1, static_cast<char>(node.height));
  std::vector<DataFileId> files;
  std::vector<uint64_t> index;
  std::vector<absl::string_view> keys;
  if (node.height == 0) {
    for (const auto& l : node.leaves) {
      keys.push_back(l.key);
      if (!l.value.is_inline)
        index.push_back(FileIndex(&files, l.value.location.file));
    }
  } else {
    for (const auto& c : node.children) {
      keys.push_back(c.key);
      index.push_back(FileIndex(&files, c.location.file));
    }
  }
  body += EncodeDataFileTable(files);
  PutVarint(&body, keys.size());
  if (node.height == 0) {
    WriteKeys(&body, keys, nullptr);
    for (const auto& l : node.leaves) {
      PutVarint(&body, l.value.is_inline ? l.value.inline_value.size()
                                         : l.value.location.length);
    }
    for (const auto& l : node.leaves)
      body.push_back(static_cast<char>(l.value.is_inline ? 0 : 1));
    for (uint64_t i : index) PutVarint(&body, i);
    for (const auto& l : node.leaves)
      if (!l.value.is_inline) PutVarint(&body, l.value.location.offset);
    for (const auto& l : node.leaves)
      if (l.value.is_inline) body += l.value.inline_value;
  } else {
    std::vector<uint64_t> scp;
    for (const auto& c : node.children)
      scp.push_back(c.subtree_common_prefix_length);
    WriteKeys(&body, keys, &scp);
    for (uint64_t i : index) PutVarint(&body, i);
    for (const auto& c : node.children) PutVarint(&body, c.location.offset);
    for (const auto& c : node.children) PutVarint(&body, c.location.length);
    for (const auto& c : node.children) PutVarint(&body, c.stats.num_keys);
    for (const auto& c : node.children)
      PutVarint(&body, c.stats.num_tree_bytes);
    for (const auto& c : node.children)
      PutVarint(&body, c.stats.num_indirect_value_bytes);
  }
  return EncodeEnvelope(kBtreeNodeMagic, body, zstd, zstd_level);
}

}  // namespace mtmarl::data::vault

// File: worker/data/vault/ocdbt.h
//
// A small reader and writer of tensorstore's OCDBT key-value database, the
// storage under a Flashbax vault (docs/datasets.md, "Flashbax vaults"). Only
// the latest version is read; version-tree nodes are never followed.
//
//   * the common envelope of manifests and B+tree nodes (big-endian magic,
//     little-endian total length, format version 0, compression none/zstd,
//     CRC-32C over everything before it);
//   * the manifest: config, data-file table and the inline versions, single
//     (`manifest.ocdbt`) or numbered (`manifest.ocdbt` holds only the config,
//     `manifest.<16 hex>` the newest state);
//   * B+tree nodes (leaf and interior) with inline and out-of-line values.
//
// Every decode error is DATA_LOSS naming the file (and key) it came from;
// decoders bound every length by the bytes present, so they are safe on
// untrusted input (fuzzed: tests/reliability/fuzz/vault_fuzz.cc).
//
// Thread-safety: the free functions are stateless. OcdbtReader is immutable
// after Open and thread-safe; OcdbtWriter is single-threaded.
#ifndef MTMARL_WORKER_DATA_VAULT_OCDBT_H_
#define MTMARL_WORKER_DATA_VAULT_OCDBT_H_

#include <array>
#include <cstdint>
#include <cstdio>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"

namespace mtmarl::data::vault {

inline constexpr uint32_t kManifestMagic = 0x0cdb3a2a;
inline constexpr uint32_t kBtreeNodeMagic = 0x0cdb20de;
inline constexpr uint32_t kVersionTreeNodeMagic = 0x0cdb1234;
// Limits of the format (tensorstore's): paths and keys are 16-bit lengths,
// at most 2^20 entries per node or data-file table.
inline constexpr uint64_t kMaxPathLength = 65535;
inline constexpr uint64_t kMaxKeyLength = 65535;
inline constexpr uint64_t kMaxNodeArity = 1 << 20;

// CRC-32C (Castagnoli, reflected polynomial 0x82F63B78), continuing `crc`.
uint32_t Crc32c(absl::string_view data, uint32_t crc = 0);

// Bounds-checked little-endian / LEB128 reader over one decoded buffer.
// Errors are DATA_LOSS "<where>: <what> at byte <k>". Does not own the
// bytes: `data` must outlive the cursor.
class ByteCursor {
 public:
  ByteCursor(absl::string_view data, std::string where)
      : data_(data), where_(std::move(where)) {}
  absl::Status Byte(uint8_t* out);
  absl::Status Varint(uint64_t* out);  // at most 10 bytes, no overflow
  // A varint that must be <= max (e.g. 16-bit path lengths).
  absl::Status VarintAtMost(uint64_t max, uint64_t* out,
                            absl::string_view what);
  absl::Status U32LE(uint32_t* out);
  absl::Status U64LE(uint64_t* out);
  absl::Status Bytes(uint64_t n, absl::string_view* out);
  size_t pos() const { return pos_; }
  size_t remaining() const { return data_.size() - pos_; }
  const std::string& where() const { return where_; }
  absl::Status Error(absl::string_view what) const;

 private:
  absl::string_view data_;
  std::string where_;
  size_t pos_ = 0;
};

// Checks the envelope of an encoded manifest or node and returns its body
// (zstd-decompressed when compression is 1; at most `max_body_bytes`).
absl::StatusOr<std::string> DecodeEnvelope(absl::string_view encoded,
                                           uint32_t magic,
                                           const std::string& where,
                                           uint64_t max_body_bytes = 64 << 20);
// Wraps `body` (compressed with zstd at `zstd_level` when `zstd`).
std::string EncodeEnvelope(uint32_t magic, absl::string_view body, bool zstd,
                           int zstd_level = 0);

// One data file: its location relative to the database root is
// base_path + relative_path (base_path already includes the transitive path
// of the node that named it).
struct DataFileId {
  std::string base_path;
  std::string relative_path;
  std::string path() const { return base_path + relative_path; }
  bool operator==(const DataFileId& o) const {
    return base_path == o.base_path && relative_path == o.relative_path;
  }
};

// Reads a data-file table at `in`; `transitive_path` is prepended to every
// base path.
absl::Status DecodeDataFileTable(ByteCursor& in,
                                 const std::string& transitive_path,
                                 std::vector<DataFileId>* files);
// Encodes `files` (in the given order) with shared prefixes.
std::string EncodeDataFileTable(const std::vector<DataFileId>& files);

// A byte range of a data file.
struct Location {
  DataFileId file;
  uint64_t offset = 0;
  uint64_t length = 0;
};

struct NodeStatistics {
  uint64_t num_keys = 0;
  uint64_t num_tree_bytes = 0;
  uint64_t num_indirect_value_bytes = 0;
};

struct OcdbtConfig {
  std::array<uint8_t, 16> uuid{};
  uint8_t manifest_kind = 0;  // 0 single, 1 numbered
  uint64_t max_inline_value_bytes = 100;
  uint64_t max_decoded_node_bytes = 8 << 20;
  uint8_t version_tree_arity_log2 = 4;
  uint64_t compression = 1;  // 0 none, 1 zstd
  int32_t zstd_level = 0;
};

struct VersionRef {
  uint64_t generation = 0;
  uint8_t root_height = 0;
  Location root;  // length 0 / missing = empty database
  bool root_missing = false;
  NodeStatistics stats;
  uint64_t commit_time = 0;  // ns since the epoch
};

struct OcdbtManifest {
  OcdbtConfig config;
  std::vector<VersionRef> versions;  // empty for a config-only manifest
};

absl::StatusOr<OcdbtManifest> DecodeManifest(absl::string_view encoded,
                                             const std::string& where);
// Encodes `m`; a numbered config-only manifest when `config_only`.
std::string EncodeManifest(const OcdbtManifest& m, bool config_only = false);

// A value: inline bytes or a range of a data file.
struct ValueRef {
  bool is_inline = true;
  std::string inline_value;
  Location location;
};

struct BtreeNode {
  uint8_t height = 0;
  // Keys relative to the prefix the node inherits from its parent.
  struct Leaf {
    std::string key;
    ValueRef value;
  };
  struct Child {
    std::string key;  // first (inclusive minimum) key of the child
    uint64_t subtree_common_prefix_length = 0;
    Location location;
    NodeStatistics stats;
  };
  std::vector<Leaf> leaves;     // height 0
  std::vector<Child> children;  // height > 0
};

// Decodes one node; `transitive_path` is the base path of the file that
// holds it ("" for the root named by the manifest).
absl::StatusOr<BtreeNode> DecodeBtreeNode(absl::string_view encoded,
                                          const std::string& transitive_path,
                                          const std::string& where,
                                          uint64_t max_body_bytes = 64 << 20);
// Encodes a node (keys must be strictly increasing).
std::string EncodeBtreeNode(const BtreeNode& node, bool zstd,
                            int zstd_level = 0);

// An opened database: the newest version's full key -> value map, built by
// a depth-first walk that checks every node's envelope. Values are read on
// demand (inline, or pread from the data file).
class OcdbtReader {
 public:
  // `root` is the database directory (the vault's uid folder).
  static absl::StatusOr<std::unique_ptr<OcdbtReader>> Open(
      const std::string& root);

  const std::map<std::string, ValueRef>& entries() const { return entries_; }
  const OcdbtManifest& manifest() const { return manifest_; }
  // The manifest file actually decoded ("manifest.ocdbt" or numbered).
  const std::string& manifest_file() const { return manifest_file_; }
  // NOT_FOUND if `key` is absent; DATA_LOSS (naming the key and the file)
  // if its data file is missing or too short.
  absl::StatusOr<std::string> Get(const std::string& key) const;
  absl::StatusOr<std::string> Read(const ValueRef& value,
                                   const std::string& key) const;

 private:
  OcdbtReader() = default;
  absl::Status Walk(const Location& at, uint8_t height,
                    const std::string& prefix, int depth);
  absl::StatusOr<std::string> ReadRange(const Location& at,
                                        const std::string& what) const;

  std::string root_;
  std::string manifest_file_;
  OcdbtManifest manifest_;
  std::map<std::string, ValueRef> entries_;
  size_t nodes_visited_ = 0;
};

// Writes a new database: values larger than `max_inline_value_bytes` go to
// one data file `d/<32 hex>` as they are added; Finish writes the B+tree
// (leaves of at most `max_leaf_entries` keys under one interior root when
// there are more) to a second data file, then the manifest. Not
// thread-safe.
class OcdbtWriter {
 public:
  struct Options {
    bool zstd_nodes = true;  // tensorstore's default
    bool numbered_manifest = false;
    uint64_t max_inline_value_bytes = 100;
    size_t max_leaf_entries = 4096;
  };
  // `root` must not contain a database yet; it is created if needed.
  static absl::StatusOr<std::unique_ptr<OcdbtWriter>> Create(
      const std::string& root, Options options);
  ~OcdbtWriter();

  absl::Status Put(const std::string& key, absl::string_view value);
  absl::Status Finish();

 private:
  OcdbtWriter() = default;
  struct File {
    DataFileId id;
    std::FILE* out = nullptr;
    uint64_t size = 0;
  };
  absl::StatusOr<Location> Append(File& file, absl::string_view bytes);
  absl::Status Open(File& file);
  absl::Status Close(File& file);

  std::string root_;
  Options options_;
  File values_, nodes_;
  std::map<std::string, ValueRef> entries_;
};

}  // namespace mtmarl::data::vault

#endif  // MTMARL_WORKER_DATA_VAULT_OCDBT_H_

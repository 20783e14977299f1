// OcdbtReader and OcdbtWriter (ocdbt.h): a database directory on the local
// file system, read through the codecs of ocdbt.cc.
#include <fcntl.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <chrono>
#include <cstring>
#include <filesystem>
#include <random>
#include <utility>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/strings/str_split.h"
#include "common/file_util.h"
#include "common/status_macros.h"
#include "worker/data/vault/ocdbt.h"

namespace mtmarl::data::vault {
namespace {

// Bounds on what a walk may expand to, so that a hostile tree (children
// sharing one node) cannot exhaust memory.
constexpr size_t kMaxWalkNodes = 1 << 20;
constexpr size_t kMaxWalkEntries = 16 << 20;

// Data-file paths come from untrusted bytes: they must stay inside `root`.
absl::Status SafeRelativePath(const std::string& path,
                              const std::string& where) {
  if (path.empty() || path[0] == '/') {
    return absl::DataLossError(
        absl::StrCat(where, ": data file path '", path, "' is not relative"));
  }
  for (absl::string_view part : absl::StrSplit(path, '/')) {
    if (part == "..") {
      return absl::DataLossError(absl::StrCat(where, ": data file path '", path,
                                              "' leaves the database"));
    }
  }
  return absl::OkStatus();
}

std::string RandomHex(int bytes) {
  std::random_device rd;
  std::string out;
  for (int i = 0; i < bytes; ++i)
    absl::StrAppendFormat(&out, "%02x", static_cast<unsigned>(rd() & 0xff));
  return out;
}

}  // namespace

// ---------------------------------------------------------------- reader

absl::StatusOr<std::unique_ptr<OcdbtReader>> OcdbtReader::Open(
    const std::string& root) {
  auto r = std::unique_ptr<OcdbtReader>(new OcdbtReader());
  r->root_ = root;
  r->manifest_file_ = "manifest.ocdbt";
  auto bytes = ReadFile(root + "/manifest.ocdbt");
  if (!bytes.ok()) {
    return absl::NotFoundError(
        absl::StrCat(root, ": no manifest.ocdbt, so not an OCDBT database (",
                     bytes.status().message(), ")"));
  }
  ASSIGN_OR_RETURN(r->manifest_,
                   DecodeManifest(*bytes, root + "/manifest.ocdbt"));
  if (r->manifest_.config.manifest_kind == 1) {
    // Numbered: the newest state is manifest.<16 hex generation>.
    std::string newest;
    std::error_code ec;
    for (const auto& e : std::filesystem::directory_iterator(root, ec)) {
      const std::string name = e.path().filename().string();
      if (name.size() == 25 && name.rfind("manifest.", 0) == 0 &&
          name.find_first_not_of("0123456789abcdef", 9) == std::string::npos &&
          name > newest) {
        newest = name;
      }
    }
    if (newest.empty()) {
      return absl::DataLossError(
          absl::StrCat(root,
                       "/manifest.ocdbt: numbered manifest kind but no "
                       "manifest.<16 hex> file"));
    }
    r->manifest_file_ = newest;
    ASSIGN_OR_RETURN(std::string numbered, ReadFile(root + "/" + newest));
    ASSIGN_OR_RETURN(OcdbtManifest m,
                     DecodeManifest(numbered, root + "/" + newest));
    if (m.versions.empty()) {
      return absl::DataLossError(
          absl::StrCat(root, "/", newest, ": holds no version"));
    }
    r->manifest_.versions = std::move(m.versions);
  }
  const VersionRef& latest = r->manifest_.versions.back();
  if (!latest.root_missing && latest.root.length > 0) {
    RETURN_IF_ERROR(r->Walk(latest.root, latest.root_height, "", 0));
  }
  return r;
}

absl::StatusOr<std::string> OcdbtReader::ReadRange(
    const Location& at, const std::string& what) const {
  const std::string rel = at.file.path();
  RETURN_IF_ERROR(SafeRelativePath(rel, root_ + ": " + what));
  const std::string path = root_ + "/" + rel;
  const int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
  if (fd < 0) {
    return absl::DataLossError(absl::StrCat(root_, ": ", what, ": data file ",
                                            rel, " missing (",
                                            std::strerror(errno), ")"));
  }
  std::string out;
  const off_t end = ::lseek(fd, 0, SEEK_END);
  if (end < 0 || static_cast<uint64_t>(end) < at.offset + at.length) {
    ::close(fd);
    return absl::DataLossError(
        absl::StrCat(root_, ": ", what, ": data file ", rel, " has ", end,
                     " bytes, the reference needs [", at.offset, ", ",
                     at.offset + at.length, ") (truncated)"));
  }
  out.resize(at.length);
  size_t done = 0;
  while (done < at.length) {
    const ssize_t n = ::pread(fd, out.data() + done, at.length - done,
                              static_cast<off_t>(at.offset + done));
    if (n <= 0) {
      ::close(fd);
      return absl::DataLossError(
          absl::StrCat(root_, ": ", what, ": short read of ", rel));
    }
    done += static_cast<size_t>(n);
  }
  ::close(fd);
  return out;
}

absl::Status OcdbtReader::Walk(const Location& at, uint8_t height,
                               const std::string& prefix, int depth) {
  const std::string what =
      absl::StrCat("b-tree node under key prefix '", prefix, "' (",
                   at.file.path(), " @", at.offset, ")");
  if (entries_.size() > kMaxWalkEntries) {
    return absl::DataLossError(absl::StrCat(root_, ": too many keys"));
  }
  ASSIGN_OR_RETURN(std::string bytes, ReadRange(at, what));
  const uint64_t limit =
      std::max<uint64_t>(manifest_.config.max_decoded_node_bytes, 1 << 20);
  ASSIGN_OR_RETURN(BtreeNode node,
                   DecodeBtreeNode(bytes, at.file.base_path,
                                   absl::StrCat(root_, ": ", what), limit));
  if (node.height != height) {
    return absl::DataLossError(absl::StrCat(
        root_, ": ", what, ": height ", node.height, ", expected ", height));
  }
  for (auto& l : node.leaves) {
    entries_[prefix + l.key] = std::move(l.value);
  }
  for (const auto& c : node.children) {
    if (++nodes_visited_ > kMaxWalkNodes) {
      return absl::DataLossError(
          absl::StrCat(root_, ": too many b-tree nodes"));
    }
    RETURN_IF_ERROR(Walk(
        c.location, static_cast<uint8_t>(height - 1),
        prefix + c.key.substr(0, c.subtree_common_prefix_length), depth + 1));
  }
  return absl::OkStatus();
}

absl::StatusOr<std::string> OcdbtReader::Read(const ValueRef& value,
                                              const std::string& key) const {
  if (value.is_inline) return value.inline_value;
  return ReadRange(value.location, absl::StrCat("key '", key, "'"));
}

absl::StatusOr<std::string> OcdbtReader::Get(const std::string& key) const {
  auto it = entries_.find(key);
  if (it == entries_.end()) {
    return absl::NotFoundError(absl::StrCat(root_, ": no key '", key, "'"));
  }
  return Read(it->second, key);
}

// ---------------------------------------------------------------- writer

absl::StatusOr<std::unique_ptr<OcdbtWriter>> OcdbtWriter::Create(
    const std::string& root, Options options) {
  if (std::filesystem::exists(root + "/manifest.ocdbt")) {
    return absl::AlreadyExistsError(
        absl::StrCat(root, ": already holds an OCDBT database"));
  }
  RETURN_IF_ERROR(MakeDirs(root + "/d"));
  auto w = std::unique_ptr<OcdbtWriter>(new OcdbtWriter());
  w->root_ = root;
  w->options_ = options;
  w->values_.id = DataFileId{"", "d/" + RandomHex(16)};
  w->nodes_.id = DataFileId{"", "d/" + RandomHex(16)};
  RETURN_IF_ERROR(w->Open(w->values_));
  RETURN_IF_ERROR(w->Open(w->nodes_));
  return w;
}

OcdbtWriter::~OcdbtWriter() {
  for (File* f : {&values_, &nodes_})
    if (f->out != nullptr) std::fclose(f->out);
}

absl::Status OcdbtWriter::Open(File& file) {
  const std::string path = root_ + "/" + file.id.path();
  file.out = std::fopen(path.c_str(), "wb");
  if (file.out == nullptr) {
    return absl::InternalError(
        absl::StrCat("cannot create ", path, ": ", std::strerror(errno)));
  }
  return absl::OkStatus();
}

absl::Status OcdbtWriter::Close(File& file) {
  std::FILE* out = file.out;
  file.out = nullptr;
  if (std::fflush(out) != 0 || ::fsync(::fileno(out)) != 0) {
    std::fclose(out);
    return absl::InternalError(absl::StrCat("cannot flush ", root_, "/",
                                            file.id.path(), ": ",
                                            std::strerror(errno)));
  }
  if (std::fclose(out) != 0) {
    return absl::InternalError(
        absl::StrCat("cannot close ", root_, "/", file.id.path()));
  }
  return absl::OkStatus();
}

absl::StatusOr<Location> OcdbtWriter::Append(File& file,
                                             absl::string_view bytes) {
  if (file.out == nullptr) {
    return absl::FailedPreconditionError("writer finished");
  }
  if (!bytes.empty() &&
      std::fwrite(bytes.data(), 1, bytes.size(), file.out) != bytes.size()) {
    return absl::InternalError(absl::StrCat("write to ", root_, "/",
                                            file.id.path(),
                                            " failed: ", std::strerror(errno)));
  }
  Location at{file.id, file.size, bytes.size()};
  file.size += bytes.size();
  return at;
}

absl::Status OcdbtWriter::Put(const std::string& key, absl::string_view value) {
  if (key.size() > kMaxKeyLength) {
    return absl::InvalidArgumentError(absl::StrCat("key too long: ", key));
  }
  if (entries_.count(key) != 0) {
    return absl::InvalidArgumentError(absl::StrCat("duplicate key ", key));
  }
  ValueRef v;
  if (value.size() > options_.max_inline_value_bytes) {
    v.is_inline = false;
    ASSIGN_OR_RETURN(v.location, Append(values_, value));
  } else {
    v.inline_value.assign(value.data(), value.size());
  }
  entries_.emplace(key, std::move(v));
  return absl::OkStatus();
}

absl::Status OcdbtWriter::Finish() {
  if (entries_.empty()) {
    return absl::InvalidArgumentError("an OCDBT database needs a key");
  }
  const size_t per_leaf = std::max<size_t>(1, options_.max_leaf_entries);
  BtreeNode root;
  root.height = 1;
  NodeStatistics total;
  BtreeNode leaf;
  NodeStatistics leaf_stats;
  auto flush_leaf = [&]() -> absl::Status {
    const std::string enc = EncodeBtreeNode(leaf, options_.zstd_nodes);
    ASSIGN_OR_RETURN(Location at, Append(nodes_, enc));
    leaf_stats.num_tree_bytes = enc.size();
    BtreeNode::Child c;
    c.key = leaf.leaves.front().key;
    c.location = at;
    c.stats = leaf_stats;
    root.children.push_back(std::move(c));
    total.num_keys += leaf_stats.num_keys;
    total.num_tree_bytes += leaf_stats.num_tree_bytes;
    total.num_indirect_value_bytes += leaf_stats.num_indirect_value_bytes;
    leaf = BtreeNode();
    leaf_stats = NodeStatistics();
    return absl::OkStatus();
  };
  for (auto& [key, value] : entries_) {
    ++leaf_stats.num_keys;
    if (!value.is_inline)
      leaf_stats.num_indirect_value_bytes += value.location.length;
    leaf.leaves.push_back(BtreeNode::Leaf{key, value});
    if (leaf.leaves.size() == per_leaf) RETURN_IF_ERROR(flush_leaf());
  }
  if (!leaf.leaves.empty()) RETURN_IF_ERROR(flush_leaf());

  VersionRef version;
  version.generation = 1;
  if (root.children.size() == 1) {
    version.root_height = 0;
    version.root = root.children[0].location;
    version.stats = root.children[0].stats;
  } else {
    const std::string enc = EncodeBtreeNode(root, options_.zstd_nodes);
    ASSIGN_OR_RETURN(version.root, Append(nodes_, enc));
    version.root_height = 1;
    version.stats = total;
    version.stats.num_tree_bytes += enc.size();
  }
  version.commit_time = static_cast<uint64_t>(
      std::chrono::duration_cast<std::chrono::nanoseconds>(
          std::chrono::system_clock::now().time_since_epoch())
          .count());
  RETURN_IF_ERROR(Close(values_));
  RETURN_IF_ERROR(Close(nodes_));

  OcdbtManifest m;
  const std::string uuid = RandomHex(16);
  for (int i = 0; i < 16; ++i)
    m.config.uuid[i] = static_cast<uint8_t>(
        std::stoi(uuid.substr(2 * static_cast<size_t>(i), 2), nullptr, 16));
  m.config.max_inline_value_bytes = options_.max_inline_value_bytes;
  m.config.compression = options_.zstd_nodes ? 1 : 0;
  m.versions.push_back(version);
  if (options_.numbered_manifest) {
    m.config.manifest_kind = 1;
    RETURN_IF_ERROR(WriteFileAtomic(root_ + "/manifest.0000000000000001",
                                    EncodeManifest(m, false)));
    return WriteFileAtomic(root_ + "/manifest.ocdbt", EncodeManifest(m, true));
  }
  return WriteFileAtomic(root_ + "/manifest.ocdbt", EncodeManifest(m, false));
}

}  // namespace mtmarl::data::vault

#include "worker/process/cache.h"

#include <sys/stat.h>

#include "absl/strings/match.h"
#include "absl/strings/str_cat.h"
#include "common/dir_archive.h"
#include "common/file_util.h"
#include "rpc/artifacts.h"

namespace mtmarl::worker {
namespace {

bool Exists(const std::string& path) {
  struct stat st;
  return ::stat(path.c_str(), &st) == 0;
}

std::string Hex(const std::string& digest) {
  return absl::StartsWith(digest, "sha256:") ? digest.substr(7) : digest;
}

}  // namespace

absl::StatusOr<std::string> ArtifactCache::Fetch(const std::string& digest) {
  const std::string path = dir_ + "/blobs/" + Hex(digest);
  if (Exists(path)) return path;
  absl::Status s = MakeDirs(dir_ + "/blobs");
  if (!s.ok()) return s;
  s = rpc::DownloadFile(*conn_, digest, path);
  if (!s.ok()) {
    if (absl::StrContains(s.message(), digest)) return s;
    return absl::Status(s.code(), "cannot fetch artifact " + digest + ": " +
                                      std::string(s.message()));
  }
  return path;
}

absl::StatusOr<std::string> ArtifactCache::FetchDir(const std::string& digest) {
  const std::string dir = dir_ + "/unpacked/" + Hex(digest);
  if (Exists(dir)) return dir;
  auto blob = Fetch(digest);
  if (!blob.ok()) return blob.status();
  absl::Status s = MakeDirs(dir_ + "/unpacked");
  if (!s.ok()) return s;
  s = UnpackTar(*blob, dir);
  if (!s.ok())
    return absl::Status(s.code(),
                        "artifact " + digest + ": " + std::string(s.message()));
  return dir;
}

}  // namespace mtmarl::worker

#include "server/artifacts/blob_store.h"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <cstdio>
#include <cstring>

#include "absl/strings/str_cat.h"
#include "common/file_util.h"
#include "common/sha256.h"
#include "common/status_macros.h"

namespace mtmarl::artifacts {
namespace {

absl::Status CheckDigest(const std::string& digest) {
  if (!IsValidDigest(digest)) {
    return absl::InvalidArgumentError(absl::StrCat(
        "invalid digest '", digest, "': expected sha256:<64 lower-case hex>"));
  }
  return absl::OkStatus();
}

absl::Status Errno(const std::string& what) {
  return absl::InternalError(absl::StrCat(what, ": ", std::strerror(errno)));
}

}  // namespace

absl::StatusOr<std::unique_ptr<LocalBlobStore>> LocalBlobStore::Open(
    const std::string& root) {
  RETURN_IF_ERROR(MakeDirs(root + "/blobs"));
  RETURN_IF_ERROR(MakeDirs(root + "/uploads"));
  return std::unique_ptr<LocalBlobStore>(new LocalBlobStore(root));
}

std::string LocalBlobStore::BlobPath(const std::string& digest) const {
  const std::string hex = digest.substr(7);
  return absl::StrCat(root_, "/blobs/", hex.substr(0, 2), "/", hex);
}

std::string LocalBlobStore::PartialPath(const std::string& digest) const {
  return absl::StrCat(root_, "/uploads/", digest.substr(7), ".part");
}

absl::StatusOr<int64_t> LocalBlobStore::Size(const std::string& digest) {
  RETURN_IF_ERROR(CheckDigest(digest));
  struct stat st;
  if (stat(BlobPath(digest).c_str(), &st) != 0) {
    return absl::NotFoundError(
        absl::StrCat("artifact ", digest, " is not stored"));
  }
  return static_cast<int64_t>(st.st_size);
}

absl::StatusOr<int64_t> LocalBlobStore::PartialSize(const std::string& digest) {
  RETURN_IF_ERROR(CheckDigest(digest));
  struct stat st;
  if (stat(PartialPath(digest).c_str(), &st) != 0) return 0;
  return static_cast<int64_t>(st.st_size);
}

absl::Status LocalBlobStore::BeginUpload(const std::string& digest) {
  RETURN_IF_ERROR(CheckDigest(digest));
  std::lock_guard<std::mutex> lock(mu_);
  if (!uploading_.insert(digest).second) {
    return absl::AbortedError(absl::StrCat(
        "another upload of ", digest, " is in progress; retry after it ends"));
  }
  return absl::OkStatus();
}

void LocalBlobStore::EndUpload(const std::string& digest) {
  std::lock_guard<std::mutex> lock(mu_);
  uploading_.erase(digest);
}

absl::Status LocalBlobStore::Append(const std::string& digest, int64_t offset,
                                    absl::string_view data) {
  ASSIGN_OR_RETURN(int64_t have, PartialSize(digest));
  if (offset != have) {
    return absl::OutOfRangeError(absl::StrCat(
        "write_offset ", offset, " for ", digest, " but the server holds ",
        have, " bytes; resume from ", have, " (QueryUpload)"));
  }
  const std::string path = PartialPath(digest);
  int fd = open(path.c_str(), O_WRONLY | O_CREAT | O_APPEND, 0644);
  if (fd < 0) return Errno("opening " + path);
  size_t done = 0;
  while (done < data.size()) {
    ssize_t n = write(fd, data.data() + done, data.size() - done);
    if (n < 0) {
      if (errno == EINTR) continue;
      absl::Status s = Errno("writing " + path);
      close(fd);
      return s;
    }
    done += static_cast<size_t>(n);
  }
  if (close(fd) != 0) return Errno("closing " + path);
  return absl::OkStatus();
}

absl::Status LocalBlobStore::Finish(const std::string& digest,
                                    int64_t total_size) {
  const std::string path = PartialPath(digest);
  ASSIGN_OR_RETURN(int64_t have, PartialSize(digest));
  if (have != total_size) {
    return absl::FailedPreconditionError(absl::StrCat(
        "finish of ", digest, " after ", have, " bytes but total_size is ",
        total_size, "; send the missing bytes first"));
  }
  // Hash what is on disk (it may span several resumed streams).
  Sha256Hasher hasher;
  {
    FILE* f = fopen(path.c_str(), "rb");
    if (!f && total_size > 0) return Errno("opening " + path);
    if (f) {
      std::string buf(1 << 20, '\0');
      size_t n;
      while ((n = fread(&buf[0], 1, buf.size(), f)) > 0)
        hasher.Update(absl::string_view(buf.data(), n));
      fclose(f);
    }
  }
  const std::string actual = "sha256:" + hasher.FinishHex();
  if (actual != digest) {
    unlink(path.c_str());
    return absl::DataLossError(absl::StrCat(
        "upload corrupt: the ", total_size, " bytes received hash to ", actual,
        ", not ", digest, "; the partial upload was discarded, upload again"));
  }
  const std::string dest = BlobPath(digest);
  RETURN_IF_ERROR(MakeDirs(dest.substr(0, dest.rfind('/'))));
  if (total_size == 0) {
    RETURN_IF_ERROR(WriteFileAtomic(dest, ""));
    unlink(path.c_str());
    return absl::OkStatus();
  }
  // fsync, rename, fsync the directory: durable once Finish returns.
  return PublishFileAtomic(path, dest);
}

absl::Status LocalBlobStore::Read(const std::string& digest, int64_t offset,
                                  int64_t limit, std::string* out) {
  RETURN_IF_ERROR(CheckDigest(digest));
  const std::string path = BlobPath(digest);
  int fd = open(path.c_str(), O_RDONLY);
  if (fd < 0)
    return absl::NotFoundError(
        absl::StrCat("artifact ", digest, " is not stored"));
  out->resize(static_cast<size_t>(limit));
  ssize_t n = pread(fd, &(*out)[0], static_cast<size_t>(limit), offset);
  close(fd);
  if (n < 0) return Errno("reading " + path);
  out->resize(static_cast<size_t>(n));
  return absl::OkStatus();
}

absl::Status LocalBlobStore::Delete(const std::string& digest) {
  RETURN_IF_ERROR(CheckDigest(digest));
  if (unlink(BlobPath(digest).c_str()) != 0 && errno != ENOENT) {
    return Errno("deleting " + BlobPath(digest));
  }
  unlink(PartialPath(digest).c_str());
  return absl::OkStatus();
}

}  // namespace mtmarl::artifacts

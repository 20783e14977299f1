#include "rpc/artifacts.h"

#include <fcntl.h>
#include <sys/file.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <cerrno>
#include <cstring>
#include <fstream>
#include <functional>

#include "absl/strings/str_cat.h"
#include "common/sha256.h"
#include "common/status_macros.h"
#include "rpc/retry.h"

namespace mtmarl::rpc {
namespace {

constexpr int64_t kChunkBytes = 1 << 20;

// Reads `n` bytes at `offset` of the source into `out`.
using ReadFn =
    std::function<absl::Status(int64_t offset, int64_t n, std::string* out)>;

double TransferDeadline(const Client& client, int64_t size) {
  // At least 1 MB/s beyond the unary deadline for large blobs.
  return std::max(kTransferDeadlineS, client.config().deadline_s + size / 1e6);
}

void SetLease(const v1::Lease* lease, v1::UploadChunk* chunk) {
  if (lease == nullptr) return;
  chunk->set_job_id(lease->job_id());
  chunk->set_attempt(lease->attempt());
  chunk->set_lease_token(lease->token());
}

absl::StatusOr<std::string> UploadFrom(const Client& client,
                                       const std::string& digest, int64_t size,
                                       const ReadFn& read,
                                       const std::string& kind,
                                       const v1::Lease* lease,
                                       const std::string& what) {
  for (int round = 0; round < kUploadRounds; ++round) {
    v1::QueryUploadRequest q;
    q.set_digest(digest);
    v1::QueryUploadResponse qr;
    RETURN_IF_ERROR(
        client.Call(&v1::ArtifactService::Stub::QueryUpload, q, &qr, what));
    int64_t offset = qr.complete() ? size : qr.committed_size();
    if (offset > size) offset = 0;
    auto ctx = client.Context(TransferDeadline(client, size - offset));
    v1::UploadResponse resp;
    auto writer = client.artifacts().Upload(ctx.get(), &resp);
    absl::Status read_error;
    bool first = true;
    // A blob the coordinator holds whole gets one empty finishing chunk:
    // the index then records its kind and producer.
    do {
      const int64_t n = std::min(kChunkBytes, size - offset);
      v1::UploadChunk chunk;
      chunk.set_digest(digest);
      chunk.set_total_size(size);
      chunk.set_write_offset(offset);
      chunk.set_kind(kind);
      if (n > 0) {
        read_error = read(offset, n, chunk.mutable_data());
        if (!read_error.ok()) break;
      }
      if (first) SetLease(lease, &chunk);
      first = false;
      offset += n;
      chunk.set_finish(offset >= size);
      if (!writer->Write(chunk)) break;
    } while (offset < size);
    if (!read_error.ok()) {
      ctx->TryCancel();
      (void)writer->Finish();
      return read_error;
    }
    writer->WritesDone();
    const grpc::Status s = writer->Finish();
    if (s.ok() && resp.complete()) return digest;
    if (!s.ok() && s.error_code() != grpc::StatusCode::UNAVAILABLE &&
        s.error_code() != grpc::StatusCode::ABORTED) {
      return client.Convert(s, what);
    }
  }
  return absl::UnavailableError(
      absl::StrCat(what, " did not complete after ", kUploadRounds, " tries"));
}

absl::Status NameDigest(const std::string& digest, absl::Status s) {
  if (s.ok() || IsConnectionError(s)) return s;
  return absl::Status(s.code(), absl::StrCat("cannot fetch artifact ", digest,
                                             ": ", s.message()));
}

// Streams `digest` from `offset` on into `sink`; chunks must arrive in order.
// `total` receives the blob's size when the server states it (-1 if not).
absl::Status Stream(const Client& client, const std::string& digest,
                    int64_t offset,
                    const std::function<absl::Status(const std::string&)>& sink,
                    int64_t* total) {
  *total = -1;
  v1::DownloadRequest req;
  req.set_digest(digest);
  req.set_read_offset(offset);
  auto ctx = client.Context(kTransferDeadlineS);
  auto reader = client.artifacts().Download(ctx.get(), req);
  v1::DownloadChunk chunk;
  int64_t got = offset;
  absl::Status sunk;
  while (reader->Read(&chunk)) {
    if (chunk.total_size() > 0) *total = chunk.total_size();
    if (chunk.offset() != got) {
      sunk = absl::DataLossError(
          absl::StrCat("artifact ", digest, ": chunk at offset ",
                       chunk.offset(), ", expected ", got));
    } else {
      sunk = sink(chunk.data());
    }
    if (!sunk.ok()) {
      ctx->TryCancel();
      (void)reader->Finish();
      return sunk;
    }
    got += static_cast<int64_t>(chunk.data().size());
  }
  const grpc::Status st = reader->Finish();
  if (!st.ok())
    return NameDigest(digest, client.Convert(st, "download of " + digest));
  if (*total >= 0 && got != *total) {
    return absl::DataLossError(absl::StrCat("artifact ", digest, ": got ", got,
                                            " of ", *total, " bytes"));
  }
  return absl::OkStatus();
}

absl::Status WriteAll(int fd, const std::string& data,
                      const std::string& path) {
  size_t done = 0;
  while (done < data.size()) {
    const ssize_t n = ::write(fd, data.data() + done, data.size() - done);
    if (n < 0 && errno == EINTR) continue;
    if (n < 0) {
      return absl::InternalError(
          absl::StrCat("writing ", path, ": ", std::strerror(errno)));
    }
    done += static_cast<size_t>(n);
  }
  return absl::OkStatus();
}

// An open, locked temp file for a download to `path`: `<path>.part`
// (resumable), or a private one when another writer holds that.
struct PartFile {
  std::string path;
  int fd = -1;
  bool resumable = false;
  ~PartFile() {
    if (fd >= 0) ::close(fd);  // also drops the lock
  }
};

absl::Status OpenPart(const std::string& path, PartFile* part) {
  part->path = path + ".part";
  part->fd = ::open(part->path.c_str(), O_RDWR | O_CREAT | O_CLOEXEC, 0644);
  if (part->fd >= 0 && ::flock(part->fd, LOCK_EX | LOCK_NB) == 0) {
    part->resumable = true;
    return absl::OkStatus();
  }
  if (part->fd >= 0) ::close(part->fd);
  static std::atomic<int> counter{0};
  part->path = absl::StrCat(path, ".part-", ::getpid(), "-", counter++);
  part->fd =
      ::open(part->path.c_str(), O_RDWR | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
  if (part->fd < 0) {
    return absl::InternalError(
        absl::StrCat("cannot write ", part->path, ": ", std::strerror(errno)));
  }
  return absl::OkStatus();
}

}  // namespace

absl::StatusOr<std::string> UploadBytes(const Client& client,
                                        const std::string& data,
                                        const std::string& kind,
                                        const v1::Lease* lease) {
  const std::string digest = ArtifactDigest(data);
  return UploadFrom(
      client, digest, static_cast<int64_t>(data.size()),
      [&](int64_t off, int64_t n, std::string* out) {
        out->assign(data, static_cast<size_t>(off), static_cast<size_t>(n));
        return absl::OkStatus();
      },
      kind, lease, "upload of " + digest);
}

absl::StatusOr<std::string> UploadFile(const Client& client,
                                       const std::string& path,
                                       const std::string& kind,
                                       const v1::Lease* lease) {
  int64_t size = 0;
  ASSIGN_OR_RETURN(const std::string digest, FileArtifactDigest(path, &size));
  std::ifstream in(path, std::ios::binary);
  if (!in) return absl::NotFoundError("cannot open " + path);
  return UploadFrom(
      client, digest, size,
      [&](int64_t off, int64_t n, std::string* out) -> absl::Status {
        out->resize(static_cast<size_t>(n));
        in.clear();
        in.seekg(off);
        in.read(&(*out)[0], n);
        if (in.gcount() != n)
          return absl::DataLossError(path + " changed during its upload");
        return absl::OkStatus();
      },
      kind, lease, "upload of " + path);
}

absl::Status DownloadFile(const Client& client, const std::string& digest,
                          const std::string& path) {
  PartFile part;
  RETURN_IF_ERROR(OpenPart(path, &part));
  struct stat st;
  int64_t offset = ::fstat(part.fd, &st) == 0 ? st.st_size : 0;
  // A resumed download whose old bytes do not fit (stale or torn) is done
  // again from the start, once.
  for (int pass = 0;; ++pass) {
    if (::lseek(part.fd, offset, SEEK_SET) < 0 ||
        (offset == 0 && ::ftruncate(part.fd, 0) != 0)) {
      return absl::InternalError("cannot rewind " + part.path);
    }
    int64_t total = -1;
    absl::Status s = Stream(
        client, digest, offset,
        [&](const std::string& data) {
          return WriteAll(part.fd, data, part.path);
        },
        &total);
    std::string actual;
    if (s.ok()) {
      ::fsync(part.fd);
      auto hashed = FileArtifactDigest(part.path);
      s = hashed.status();
      if (hashed.ok()) actual = *hashed;
      if (s.ok() && actual != digest) {
        s = absl::DataLossError(
            absl::StrCat("artifact ", digest, ": content hashes to ", actual));
      }
    }
    if (s.ok()) break;
    const bool stale = absl::IsDataLoss(s) || absl::IsOutOfRange(s);
    if (offset > 0 && stale && pass == 0) {
      offset = 0;
      continue;
    }
    // Keep what arrived for a resume when the coordinator was only away.
    if (!(part.resumable && IsTransient(s))) ::unlink(part.path.c_str());
    return s;
  }
  if (::rename(part.path.c_str(), path.c_str()) != 0) {
    ::unlink(part.path.c_str());
    return absl::InternalError("cannot move the download to " + path);
  }
  return absl::OkStatus();
}

absl::StatusOr<std::string> DownloadBytes(const Client& client,
                                          const std::string& digest) {
  std::string data;
  int64_t total = -1;
  RETURN_IF_ERROR(Stream(
      client, digest, 0,
      [&](const std::string& chunk) {
        data += chunk;
        return absl::OkStatus();
      },
      &total));
  const std::string actual = ArtifactDigest(data);
  if (actual != digest) {
    return absl::DataLossError(
        absl::StrCat("artifact ", digest, ": content hashes to ", actual));
  }
  return data;
}

}  // namespace mtmarl::rpc

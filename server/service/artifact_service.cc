// File: server/service/artifact_service.cc
//
// ArtifactService (see artifact_service.h): resumable, content-addressed
// uploads and ranged downloads of blobs, and their index rows.

#include "server/service/artifact_service.h"

#include <algorithm>

#include "common/sha256.h"
#include "common/status_macros.h"
#include "server/artifacts/blob_store.h"
#include "server/store/store.h"

namespace mtmarl::service {

namespace {

// Largest data of one upload chunk: 1 MiB, with some slack.
constexpr int64_t kMaxChunkBytes = (1 << 20) + 1024;

}  // namespace

ArtifactService::ArtifactService(ServiceContext* context) : context_(context) {}

grpc::Status ArtifactService::Upload(
    grpc::ServerContext* ctx, grpc::ServerReader<v1::UploadChunk>* reader,
    v1::UploadResponse* out) {
  return context_->Handle("Upload", ctx, Role::kWorker, [&]() -> absl::Status {
    v1::UploadChunk chunk;
    if (!reader->Read(&chunk))
      return absl::InvalidArgumentError("empty upload stream");
    const std::string digest = chunk.digest();
    if (!IsValidDigest(digest)) {
      return absl::InvalidArgumentError(
          absl::StrCat("invalid digest '", digest,
                       "': expected sha256:<64 lower-case hex>"));
    }
    out->set_digest(digest);
    // Already stored: nothing to transfer (content addressing).
    if (auto size = context_->blobs()->Size(digest); size.ok()) {
      RETURN_IF_ERROR(context_->store()->RecordArtifact(
          digest, *size, chunk.kind(), chunk.job_id()));
      while (reader->Read(&chunk)) {
      }
      out->set_committed_size(*size);
      out->set_complete(true);
      return absl::OkStatus();
    }
    RETURN_IF_ERROR(context_->blobs()->BeginUpload(digest));
    struct Release {
      artifacts::BlobStore* b;
      std::string d;
      ~Release() { b->EndUpload(d); }
    } release{context_->blobs(), digest};
    const int64_t total = chunk.total_size();
    const std::string kind = chunk.kind();
    const std::string job = chunk.job_id();
    if (total < 0) return absl::InvalidArgumentError("total_size must be >= 0");
    while (true) {
      if (chunk.digest() != digest) {
        return absl::InvalidArgumentError(
            "all chunks of an upload must carry the same digest");
      }
      if (static_cast<int64_t>(chunk.data().size()) > kMaxChunkBytes) {
        return absl::InvalidArgumentError(
            absl::StrCat("chunk of ", chunk.data().size(),
                         " bytes; send at most 1 MiB per message"));
      }
      if (chunk.write_offset() + static_cast<int64_t>(chunk.data().size()) >
          total) {
        return absl::OutOfRangeError(absl::StrCat(
            "chunk at ", chunk.write_offset(), " + ", chunk.data().size(),
            " bytes exceeds total_size ", total));
      }
      if (!chunk.data().empty()) {
        RETURN_IF_ERROR(context_->blobs()->Append(digest, chunk.write_offset(),
                                                  chunk.data()));
      }
      if (chunk.finish()) {
        RETURN_IF_ERROR(context_->blobs()->Finish(digest, total));
        RETURN_IF_ERROR(
            context_->store()->RecordArtifact(digest, total, kind, job));
        out->set_committed_size(total);
        out->set_complete(true);
        return absl::OkStatus();
      }
      if (!reader->Read(&chunk)) break;
    }
    // Stream ended without finish: keep the partial data for a resume.
    ASSIGN_OR_RETURN(int64_t have, context_->blobs()->PartialSize(digest));
    out->set_committed_size(have);
    out->set_complete(false);
    return absl::OkStatus();
  });
}

grpc::Status ArtifactService::QueryUpload(grpc::ServerContext* ctx,
                                          const v1::QueryUploadRequest* req,
                                          v1::QueryUploadResponse* out) {
  return context_->Handle(
      "QueryUpload", ctx, Role::kWorker, [&]() -> absl::Status {
        if (auto size = context_->blobs()->Size(req->digest()); size.ok()) {
          out->set_committed_size(*size);
          out->set_complete(true);
          return absl::OkStatus();
        }
        ASSIGN_OR_RETURN(int64_t have,
                         context_->blobs()->PartialSize(req->digest()));
        out->set_committed_size(have);
        return absl::OkStatus();
      });
}

grpc::Status ArtifactService::Download(
    grpc::ServerContext* ctx, const v1::DownloadRequest* req,
    grpc::ServerWriter<v1::DownloadChunk>* writer) {
  return context_->Handle(
      "Download", ctx, Role::kWorker, [&]() -> absl::Status {
        ASSIGN_OR_RETURN(int64_t size, context_->blobs()->Size(req->digest()));
        if (req->read_offset() < 0 || req->read_offset() > size) {
          return absl::OutOfRangeError(
              absl::StrCat("read_offset ", req->read_offset(),
                           " outside the blob (", size, " bytes)"));
        }
        int64_t end =
            req->read_limit() > 0
                ? std::min(size, req->read_offset() + req->read_limit())
                : size;
        int64_t offset = req->read_offset();
        bool first = true;
        std::string buf;
        do {
          const int64_t n = std::min<int64_t>(1 << 20, end - offset);
          RETURN_IF_ERROR(
              context_->blobs()->Read(req->digest(), offset, n, &buf));
          v1::DownloadChunk chunk;
          chunk.set_offset(offset);
          chunk.set_data(buf);
          if (first) chunk.set_total_size(size);
          first = false;
          if (!writer->Write(chunk))
            return absl::CancelledError("client went away");
          offset += static_cast<int64_t>(buf.size());
          if (buf.empty()) break;
        } while (offset < end);
        return absl::OkStatus();
      });
}

grpc::Status ArtifactService::StatArtifact(grpc::ServerContext* ctx,
                                           const v1::StatArtifactRequest* req,
                                           v1::StatArtifactResponse* out) {
  return context_->Handle(
      "StatArtifact", ctx, Role::kWorker, [&]() -> absl::Status {
        ASSIGN_OR_RETURN(*out, context_->store()->StatArtifact(req->digest()));
        return absl::OkStatus();
      });
}

}  // namespace mtmarl::service

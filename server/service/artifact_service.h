// File: server/service/artifact_service.h
//
// ArtifactService: the mtmarl.v1.ArtifactService gRPC service (resumable,
// content-addressed Upload, QueryUpload, ranged Download, StatArtifact) over
// the shared context's blob store and index. No state of its own.
//
// Thread-safe: RPCs arrive on any gRPC thread.
#ifndef MTMARL_SERVER_SERVICE_ARTIFACT_SERVICE_H_
#define MTMARL_SERVER_SERVICE_ARTIFACT_SERVICE_H_

#include "mtmarl/v1/artifacts.grpc.pb.h"
#include "server/service/service_context.h"

namespace mtmarl::service {

class ArtifactService final : public v1::ArtifactService::Service {
 public:
  // `context` must outlive the service.
  explicit ArtifactService(ServiceContext* context);

  grpc::Status Upload(grpc::ServerContext* ctx,
                      grpc::ServerReader<v1::UploadChunk>* reader,
                      v1::UploadResponse* out) override;
  grpc::Status QueryUpload(grpc::ServerContext* ctx,
                           const v1::QueryUploadRequest* req,
                           v1::QueryUploadResponse* out) override;
  grpc::Status Download(grpc::ServerContext* ctx,
                        const v1::DownloadRequest* req,
                        grpc::ServerWriter<v1::DownloadChunk>* writer) override;
  grpc::Status StatArtifact(grpc::ServerContext* ctx,
                            const v1::StatArtifactRequest* req,
                            v1::StatArtifactResponse* out) override;

 private:
  ServiceContext* const context_;
};

}  // namespace mtmarl::service

#endif  // MTMARL_SERVER_SERVICE_ARTIFACT_SERVICE_H_

#include "server/client/coord_client.h"

#include <sys/stat.h>
#include <unistd.h>

#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <fstream>

#include "absl/strings/str_cat.h"
#include "absl/strings/strip.h"
#include "common/file_util.h"
#include "common/status_macros.h"
#include "server/sweep/digest.h"

namespace mtmarl::coord {

absl::StatusOr<std::unique_ptr<CoordClient>> CoordClient::Create(
    ClientConfig config) {
  if (config.address.empty()) {
    const char* env = std::getenv("MTMARL_COORD_ADDR");
    config.address = env && *env ? env : "127.0.0.1:7070";
  }
  if (config.token.empty() && !config.token_file.empty()) {
    auto text = ReadFile(config.token_file);
    if (!text.ok()) return Annotate(text.status(), "reading --token-file");
    config.token = std::string(absl::StripTrailingAsciiWhitespace(*text));
  }
  if (config.token.empty()) {
    const char* env = std::getenv("MTMARL_COORD_TOKEN");
    if (env && *env) config.token = env;
  }
  std::shared_ptr<grpc::ChannelCredentials> creds;
  grpc::ChannelArguments args;
  args.SetMaxReceiveMessageSize(config.max_receive_bytes);
  if (config.tls || !config.ca_file.empty()) {
    grpc::SslCredentialsOptions opts;
    if (!config.ca_file.empty()) {
      ASSIGN_OR_RETURN(opts.pem_root_certs, ReadFile(config.ca_file));
    }
    if (!config.client_cert_file.empty()) {
      ASSIGN_OR_RETURN(opts.pem_cert_chain, ReadFile(config.client_cert_file));
      ASSIGN_OR_RETURN(opts.pem_private_key, ReadFile(config.client_key_file));
    }
    creds = grpc::SslCredentials(opts);
    if (!config.server_name_override.empty()) {
      args.SetSslTargetNameOverride(config.server_name_override);
    }
  } else {
    creds = grpc::InsecureChannelCredentials();
  }
  std::unique_ptr<CoordClient> client(new CoordClient(std::move(config)));
  client->channel_ =
      grpc::CreateCustomChannel(client->config_.address, creds, args);
  client->coordinator_ = v1::Coordinator::NewStub(client->channel_);
  client->worker_ = v1::WorkerService::NewStub(client->channel_);
  client->artifacts_ = v1::ArtifactService::NewStub(client->channel_);
  return client;
}

std::unique_ptr<grpc::ClientContext> CoordClient::NewContext(
    int64_t deadline_ms) const {
  auto ctx = std::make_unique<grpc::ClientContext>();
  const int64_t ms = deadline_ms > 0 ? deadline_ms : config_.deadline_ms;
  ctx->set_deadline(std::chrono::system_clock::now() +
                    std::chrono::milliseconds(ms));
  if (!config_.token.empty())
    ctx->AddMetadata("authorization", "Bearer " + config_.token);
  return ctx;
}

absl::Status CoordClient::ToStatus(const grpc::Status& s,
                                   const std::string& method) const {
  if (s.ok()) return absl::OkStatus();
  const auto code = static_cast<absl::StatusCode>(s.error_code());
  const std::string& addr = config_.address;
  switch (s.error_code()) {
    case grpc::StatusCode::UNAVAILABLE:
      return absl::UnavailableError(
          absl::StrCat("coordinator at ", addr, " is down or unreachable (",
                       method, ": ", s.error_message(), ")"));
    case grpc::StatusCode::DEADLINE_EXCEEDED:
      return absl::DeadlineExceededError(
          absl::StrCat("coordinator at ", addr, " did not answer ", method,
                       " in time (", s.error_message(), ")"));
    case grpc::StatusCode::UNAUTHENTICATED:
      return absl::UnauthenticatedError(absl::StrCat(
          "coordinator at ", addr, " rejected the credentials for ", method,
          ": ", s.error_message(),
          " (set MTMARL_COORD_TOKEN or --token-file)"));
    case grpc::StatusCode::PERMISSION_DENIED:
      return absl::PermissionDeniedError(absl::StrCat("coordinator at ", addr,
                                                      " denied ", method, ": ",
                                                      s.error_message()));
    case grpc::StatusCode::UNIMPLEMENTED:
      return absl::UnimplementedError(absl::StrCat(
          "coordinator at ", addr, " does not implement ", method,
          " (version mismatch? mtctl server-info): ", s.error_message()));
    case grpc::StatusCode::RESOURCE_EXHAUSTED:
      return absl::ResourceExhaustedError(
          absl::StrCat(method, " rejected by ", addr, ": ", s.error_message(),
                       " (request too large or server overloaded)"));
    default:
      return absl::Status(code, absl::StrCat(method, ": ", s.error_message()));
  }
}

absl::StatusOr<v1::ServerInfo> CoordClient::GetServerInfo() {
  v1::ServerInfo out;
  RETURN_IF_ERROR(Call(&v1::Coordinator::Stub::GetServerInfo, *coordinator_,
                       v1::GetServerInfoRequest(), &out, "GetServerInfo",
                       5000));
  return out;
}

absl::StatusOr<v1::SubmitResponse> CoordClient::Submit(
    const v1::SubmitRequest& request) {
  v1::SubmitResponse out;
  RETURN_IF_ERROR(Call(&v1::Coordinator::Stub::Submit, *coordinator_, request,
                       &out, "Submit",
                       std::max<int64_t>(config_.deadline_ms, 120000)));
  return out;
}

absl::StatusOr<v1::SynchronizeResponse> CoordClient::Synchronize(
    const v1::SynchronizeRequest& request) {
  v1::SynchronizeResponse out;
  RETURN_IF_ERROR(Call(&v1::WorkerService::Stub::Synchronize, *worker_, request,
                       &out, "Synchronize",
                       config_.deadline_ms + request.max_wait_ms()));
  return out;
}

absl::StatusOr<v1::ReportResultResponse> CoordClient::ReportResult(
    const v1::ReportResultRequest& request) {
  v1::ReportResultResponse out;
  RETURN_IF_ERROR(Call(&v1::WorkerService::Stub::ReportResult, *worker_,
                       request, &out, "ReportResult"));
  return out;
}

absl::StatusOr<std::string> CoordClient::UploadFrom(
    const std::string& digest, int64_t size,
    const std::function<absl::Status(int64_t, int64_t, std::string*)>& read,
    const std::string& kind, const v1::Lease* lease) {
  v1::QueryUploadRequest q;
  q.set_digest(digest);
  v1::QueryUploadResponse qr;
  RETURN_IF_ERROR(Call(&v1::ArtifactService::Stub::QueryUpload, *artifacts_, q,
                       &qr, "QueryUpload"));
  if (qr.complete()) {
    // Still announce it so the index records kind/producer (no data sent).
    auto ctx = NewContext(config_.deadline_ms);
    v1::UploadResponse resp;
    auto writer = artifacts_->Upload(ctx.get(), &resp);
    v1::UploadChunk c;
    c.set_digest(digest);
    c.set_total_size(size);
    c.set_kind(kind);
    c.set_finish(true);
    if (lease) {
      c.set_job_id(lease->job_id());
      c.set_attempt(lease->attempt());
      c.set_lease_token(lease->token());
    }
    writer->Write(c);
    writer->WritesDone();
    RETURN_IF_ERROR(ToStatus(writer->Finish(), "Upload"));
    return digest;
  }
  int64_t offset = qr.committed_size();
  if (offset > size) offset = 0;
  // Large blobs may need longer than the default deadline.
  auto ctx = NewContext(config_.deadline_ms + size / 1000);
  v1::UploadResponse resp;
  auto writer = artifacts_->Upload(ctx.get(), &resp);
  std::string buf;
  do {
    const int64_t n = std::min<int64_t>(1 << 20, size - offset);
    RETURN_IF_ERROR(read(offset, n, &buf));
    v1::UploadChunk c;
    c.set_digest(digest);
    c.set_total_size(size);
    c.set_write_offset(offset);
    c.set_data(buf);
    c.set_kind(kind);
    if (lease) {
      c.set_job_id(lease->job_id());
      c.set_attempt(lease->attempt());
      c.set_lease_token(lease->token());
    }
    offset += n;
    c.set_finish(offset >= size);
    if (!writer->Write(c)) break;
  } while (offset < size);
  writer->WritesDone();
  RETURN_IF_ERROR(ToStatus(writer->Finish(), "Upload"));
  if (!resp.complete()) {
    return absl::UnavailableError(absl::StrCat(
        "upload of ", digest, " stopped at ", resp.committed_size(), " of ",
        size, " bytes; call again to resume"));
  }
  return digest;
}

absl::StatusOr<std::string> CoordClient::UploadBytes(const std::string& data,
                                                     const std::string& kind,
                                                     const v1::Lease* lease) {
  const std::string digest = sweep::ArtifactDigest(data);
  return UploadFrom(
      digest, static_cast<int64_t>(data.size()),
      [&](int64_t off, int64_t n, std::string* out) {
        out->assign(data, static_cast<size_t>(off), static_cast<size_t>(n));
        return absl::OkStatus();
      },
      kind, lease);
}

absl::StatusOr<std::string> CoordClient::UploadFile(const std::string& path,
                                                    const std::string& kind,
                                                    const v1::Lease* lease) {
  std::ifstream in(path, std::ios::binary);
  if (!in) return absl::NotFoundError(absl::StrCat("cannot open ", path));
  sweep::Sha256Hasher hasher;
  std::string buf(1 << 20, '\0');
  int64_t size = 0;
  while (in) {
    in.read(&buf[0], static_cast<std::streamsize>(buf.size()));
    const auto n = in.gcount();
    if (n <= 0) break;
    hasher.Update(absl::string_view(buf.data(), static_cast<size_t>(n)));
    size += n;
  }
  const std::string digest = "sha256:" + hasher.FinishHex();
  std::ifstream f(path, std::ios::binary);
  return UploadFrom(
      digest, size,
      [&](int64_t off, int64_t n, std::string* out) -> absl::Status {
        out->resize(static_cast<size_t>(n));
        f.clear();
        f.seekg(off);
        f.read(&(*out)[0], n);
        if (f.gcount() != n)
          return absl::DataLossError(
              absl::StrCat(path, " changed during upload"));
        return absl::OkStatus();
      },
      kind, lease);
}

absl::StatusOr<std::string> CoordClient::DownloadBytes(
    const std::string& digest) {
  auto ctx = NewContext(std::max<int64_t>(config_.deadline_ms, 600000));
  v1::DownloadRequest req;
  req.set_digest(digest);
  auto reader = artifacts_->Download(ctx.get(), req);
  std::string data;
  v1::DownloadChunk chunk;
  while (reader->Read(&chunk)) data += chunk.data();
  RETURN_IF_ERROR(ToStatus(reader->Finish(), "Download"));
  if (sweep::ArtifactDigest(data) != digest) {
    return absl::DataLossError(
        absl::StrCat("downloaded bytes of ", digest, " do not match it"));
  }
  return data;
}

absl::Status CoordClient::DownloadFile(const std::string& digest,
                                       const std::string& path) {
  const std::string part = path + ".part";
  struct stat st;
  int64_t offset =
      stat(part.c_str(), &st) == 0 ? static_cast<int64_t>(st.st_size) : 0;
  {
    auto ctx = NewContext(std::max<int64_t>(config_.deadline_ms, 600000));
    v1::DownloadRequest req;
    req.set_digest(digest);
    req.set_read_offset(offset);
    auto reader = artifacts_->Download(ctx.get(), req);
    FILE* f = fopen(part.c_str(), offset > 0 ? "ab" : "wb");
    if (!f)
      return absl::InternalError(
          absl::StrCat("cannot write ", part, ": ", strerror(errno)));
    v1::DownloadChunk chunk;
    while (reader->Read(&chunk)) {
      if (fwrite(chunk.data().data(), 1, chunk.data().size(), f) !=
          chunk.data().size()) {
        fclose(f);
        return absl::InternalError(
            absl::StrCat("writing ", part, ": ", strerror(errno)));
      }
    }
    fflush(f);
    fsync(fileno(f));
    fclose(f);
    absl::Status s = ToStatus(reader->Finish(), "Download");
    if (!s.ok()) {
      if (s.code() == absl::StatusCode::kOutOfRange) unlink(part.c_str());
      return s;
    }
  }
  // Verify the whole file.
  std::ifstream in(part, std::ios::binary);
  sweep::Sha256Hasher hasher;
  std::string buf(1 << 20, '\0');
  while (in) {
    in.read(&buf[0], static_cast<std::streamsize>(buf.size()));
    if (in.gcount() <= 0) break;
    hasher.Update(
        absl::string_view(buf.data(), static_cast<size_t>(in.gcount())));
  }
  if ("sha256:" + hasher.FinishHex() != digest) {
    unlink(part.c_str());
    return absl::DataLossError(absl::StrCat(
        "downloaded ", path, " does not hash to ", digest, "; removed, retry"));
  }
  if (rename(part.c_str(), path.c_str()) != 0) {
    return absl::InternalError(
        absl::StrCat("renaming ", part, ": ", strerror(errno)));
  }
  return absl::OkStatus();
}

}  // namespace mtmarl::coord

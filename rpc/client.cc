#include "rpc/client.h"

#include <grpc/support/log.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <mutex>

#include "absl/strings/match.h"
#include "absl/strings/str_cat.h"
#include "common/file_util.h"
#include "common/status_macros.h"
#include "proto/grpc_status.h"

namespace mtmarl::rpc {
namespace {

constexpr char kConnectionErrorPayload[] = "mtmarl.rpc/connection";

// gRPC's own log lines (e.g. "Handshake failed ... wrong version number")
// would precede mtctl's one-line error; they are kept here instead and the
// last error is folded into that line. MTCTL_GRPC_LOG=1 prints them too.
std::mutex grpc_log_mu;
std::string* last_grpc_error = new std::string;  // never freed: process-wide

void CaptureGrpcLog(gpr_log_func_args* args) {
  if (args->severity == GPR_LOG_SEVERITY_ERROR) {
    std::lock_guard<std::mutex> lock(grpc_log_mu);
    *last_grpc_error = args->message;
  }
  const char* echo = std::getenv("MTCTL_GRPC_LOG");
  if (echo != nullptr && std::string(echo) == "1") {
    std::fprintf(stderr, "grpc: %s:%d: %s\n", args->file, args->line,
                 args->message);
  }
}

std::string LastGrpcError() {
  std::lock_guard<std::mutex> lock(grpc_log_mu);
  return *last_grpc_error;
}

absl::StatusOr<std::string> ReadPem(const std::string& path, const char* flag) {
  auto pem = ReadFile(path);
  if (!pem.ok()) {
    return absl::NotFoundError(absl::StrCat("cannot read ", flag, " ", path,
                                            ": ", pem.status().message()));
  }
  return pem;
}

std::chrono::system_clock::time_point DeadlineIn(double seconds) {
  return std::chrono::system_clock::now() +
         std::chrono::milliseconds(static_cast<int64_t>(seconds * 1000));
}

}  // namespace

grpc::ChannelArguments ChannelArgumentsFor(const Config& config) {
  grpc::ChannelArguments args;
  args.SetMaxReceiveMessageSize(config.max_message_bytes);
  args.SetMaxSendMessageSize(config.max_message_bytes);
  // Reconnect within about a second of a coordinator restart (gRPC's own
  // channel backoff would otherwise grow to minutes; a refused connection
  // to a stopped coordinator is cheap).
  // (GRPC_ARG_MIN_RECONNECT_BACKOFF_MS stays at its default: it is the
  // minimum connect timeout, and a short one cuts handshakes off on a busy
  // machine.)
  args.SetInt(GRPC_ARG_INITIAL_RECONNECT_BACKOFF_MS, 100);
  args.SetInt(GRPC_ARG_MAX_RECONNECT_BACKOFF_MS, 500);
  // A failed connection asks the resolver to resolve again, and gRPC spaces
  // resolutions at least 30 s apart by default: the channel then kept
  // failing calls with the old "Connection refused" for many seconds after
  // the coordinator was back.
  args.SetInt(GRPC_ARG_DNS_MIN_TIME_BETWEEN_RESOLUTIONS_MS, 250);
  if (!config.server_name_override.empty())
    args.SetSslTargetNameOverride(config.server_name_override);
  return args;
}

absl::StatusOr<std::shared_ptr<Client>> Client::Create(Config config) {
  if (config.address.empty())
    return absl::InvalidArgumentError("empty coordinator address");
  static std::once_flag log_hook;
  std::call_once(log_hook, [] { gpr_set_log_function(&CaptureGrpcLog); });
  std::shared_ptr<grpc::ChannelCredentials> creds;
  if (config.tls || !config.tls_ca_file.empty()) {
    grpc::SslCredentialsOptions ssl;
    if (!config.tls_ca_file.empty()) {
      ASSIGN_OR_RETURN(ssl.pem_root_certs,
                       ReadPem(config.tls_ca_file, "--tls-ca"));
    }
    if (!config.client_cert_file.empty()) {
      ASSIGN_OR_RETURN(ssl.pem_cert_chain, ReadPem(config.client_cert_file,
                                                   "the client certificate"));
      ASSIGN_OR_RETURN(ssl.pem_private_key,
                       ReadPem(config.client_key_file, "the client key"));
    }
    creds = grpc::SslCredentials(ssl);
  } else {
    creds = grpc::InsecureChannelCredentials();
  }
  auto client = std::shared_ptr<Client>(new Client(std::move(config)));
  client->channel_ = grpc::CreateCustomChannel(
      client->config_.address, creds, ChannelArgumentsFor(client->config_));
  client->coordinator_ = v1::Coordinator::NewStub(client->channel_);
  client->worker_ = v1::WorkerService::NewStub(client->channel_);
  client->artifacts_ = v1::ArtifactService::NewStub(client->channel_);
  return client;
}

std::unique_ptr<grpc::ClientContext> Client::Context(double deadline_s) const {
  auto ctx = std::make_unique<grpc::ClientContext>();
  ctx->set_deadline(
      DeadlineIn(deadline_s > 0 ? deadline_s : config_.deadline_s));
  if (!config_.token.empty())
    ctx->AddMetadata("authorization", "Bearer " + config_.token);
  return ctx;
}

absl::Status Client::Convert(const grpc::Status& status,
                             const std::string& what) const {
  if (status.ok()) return absl::OkStatus();
  const std::string msg = status.error_message();
  const std::string& tls_ca = config_.tls_ca_file;
  absl::Status out;
  switch (status.error_code()) {
    case grpc::StatusCode::UNAVAILABLE: {
      const std::string grpc_error = LastGrpcError();
      if (!tls_ca.empty() &&
          absl::StrContains(grpc_error, "Handshake failed")) {
        out = absl::UnavailableError(absl::StrCat(
            "TLS handshake with the coordinator at ", address(),
            " failed: is it serving TLS with a certificate signed by --tls-ca ",
            tls_ca, "? (drop --tls-ca for a plaintext coordinator) [",
            grpc_error.substr(grpc_error.find("Handshake failed")), "]"));
      } else if (absl::StrContains(msg, "not in peer certificate")) {
        out = absl::UnavailableError(absl::StrCat(
            "the coordinator's TLS certificate does not name ", address(),
            ": connect by a name the certificate holds, or reissue it with "
            "that host as a subjectAltName [",
            msg, "]"));
      } else if (tls_ca.empty() && !config_.tls &&
                 (absl::StrContains(msg, "Socket closed") ||
                  absl::StrContains(msg, "Connection reset"))) {
        out = absl::UnavailableError(
            "the coordinator at " + address() +
            " closed the connection: if it serves TLS, pass --tls-ca CA.pem");
      } else {
        out = absl::UnavailableError(
            absl::StrCat("cannot reach the coordinator at ", address(),
                         " (is it running? `mtctl up` starts a local one)",
                         msg.empty() ? "" : " [" + msg + "]"));
      }
      break;
    }
    case grpc::StatusCode::DEADLINE_EXCEEDED:
      out =
          absl::DeadlineExceededError("the coordinator at " + address() +
                                      " did not answer in time (" + what + ")");
      break;
    case grpc::StatusCode::UNAUTHENTICATED:
      out = absl::UnauthenticatedError(
          "the coordinator at " + address() + " rejected the request: " +
          (msg.empty() ? "no or wrong token" : msg) +
          " (pass --token-file or set MTCTL_TOKEN)");
      break;
    case grpc::StatusCode::PERMISSION_DENIED:
      out = absl::PermissionDeniedError("the coordinator at " + address() +
                                        " denied " + what + ": " + msg);
      break;
    default:
      if (msg.empty()) {
        return absl::Status(static_cast<absl::StatusCode>(status.error_code()),
                            what + " failed");
      }
      return FromGrpcStatus(status);
  }
  return MakeConnectionError(std::move(out));
}

absl::StatusOr<v1::ServerInfo> Client::GetServerInfo() const {
  v1::ServerInfo out;
  RETURN_IF_ERROR(Call(&v1::Coordinator::Stub::GetServerInfo,
                       v1::GetServerInfoRequest(), &out, "GetServerInfo", 5));
  return out;
}

absl::StatusOr<v1::SubmitResponse> Client::Submit(
    const v1::SubmitRequest& request) const {
  v1::SubmitResponse out;
  RETURN_IF_ERROR(Call(&v1::Coordinator::Stub::Submit, request, &out, "submit",
                       std::max(config_.deadline_s, kSubmitDeadlineS)));
  return out;
}

absl::StatusOr<v1::SynchronizeResponse> Client::Synchronize(
    const v1::SynchronizeRequest& request) const {
  v1::SynchronizeResponse out;
  RETURN_IF_ERROR(Call(&v1::WorkerService::Stub::Synchronize, request, &out,
                       "Synchronize",
                       config_.deadline_s + request.max_wait_ms() / 1000.0));
  return out;
}

absl::StatusOr<v1::ReportResultResponse> Client::ReportResult(
    const v1::ReportResultRequest& request) const {
  v1::ReportResultResponse out;
  RETURN_IF_ERROR(Call(&v1::WorkerService::Stub::ReportResult, request, &out,
                       "ReportResult"));
  return out;
}

absl::Status MakeConnectionError(absl::Status status) {
  status.SetPayload(kConnectionErrorPayload, absl::Cord("1"));
  return status;
}

bool IsConnectionError(const absl::Status& status) {
  return status.GetPayload(kConnectionErrorPayload).has_value();
}

}  // namespace mtmarl::rpc

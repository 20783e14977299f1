// File: server/service/service_context.cc
//
// ServiceContext (see service_context.h): the per-RPC wrapper's non-template
// parts and the read-only data dir probe.

#include "server/service/service_context.h"

#include <fcntl.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>

#include "common/logging.h"
#include "server/artifacts/blob_store.h"
#include "server/service/metrics.h"
#include "server/store/store.h"

namespace mtmarl::service {

namespace {

// Read-only data dir (docs/reliability.md): the RPCs that write, and whose
// refusal is UNAVAILABLE (worker RPCs: a worker treats FAILED_PRECONDITION as
// a lost lease and would drop its work) or FAILED_PRECONDITION (admin RPCs).
bool IsWorkerWriteRpc(absl::string_view m) {
  return m == "Synchronize" || m == "ReportMetrics" ||
         m == "CommitCheckpoint" || m == "ReportResult" || m == "AppendLogs" ||
         m == "Upload";
}
bool IsAdminWriteRpc(absl::string_view m) {
  return m == "Submit" || m == "Cancel" || m == "Pause" || m == "Resume" ||
         m == "Retry" || m == "CollectGarbage";
}

// Why `dir` takes no writes now ("" if it does): creates and removes a probe
// file (access(W_OK) is not enough: ext4 turned read-only by an error still
// reports its mount read-write).
std::string ProbeReadOnly(const std::string& dir) {
  const std::string probe = absl::StrCat(dir, "/.write-probe-", getpid());
  const int fd = open(probe.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0600);
  if (fd >= 0) {
    close(fd);
    unlink(probe.c_str());
    return "";
  }
  const int err = errno;
  if (err == EROFS || err == EACCES || err == EPERM) return strerror(err);
  return "";
}

}  // namespace

int64_t SystemNowMs() {
  return std::chrono::duration_cast<std::chrono::milliseconds>(
             std::chrono::system_clock::now().time_since_epoch())
      .count();
}

std::string ReadOnlyMessage(const std::string& dir, const std::string& why) {
  return absl::StrCat(
      "the coordinator's data dir ", dir, " is read-only (", why,
      "): it serves reads only; to accept writes make ", dir,
      " writable (remount it read-write / repair the file system, or fix its "
      "permissions) and restart mtcoord");
}

ServiceContext::ServiceContext(const ServerConfig& config,
                               CoordMetrics* metrics)
    : config_(config),
      auth_(config.admin_token, config.worker_token),
      metrics_(metrics),
      started_ms_(SystemNowMs()) {}

ServiceContext::~ServiceContext() = default;

void ServiceContext::SetBackends(std::unique_ptr<store::Store> store,
                                 std::unique_ptr<artifacts::BlobStore> blobs) {
  store_owned_ = std::move(store);
  blobs_ = std::move(blobs);
  store_.store(store_owned_.get());
}

void ServiceContext::SetDraining() {
  draining_ = true;
  if (auto* s = store()) s->Shutdown();
}

std::string ServiceContext::ReadOnlyReason() const {
  if (!read_only_why_.empty()) return read_only_why_;
  return ProbeReadOnly(config_.data_dir);
}

grpc::Status ServiceContext::Admit(grpc::ServerContext* ctx, Role role) const {
  grpc::Status result = auth_.Check(ctx, role);
  if (result.ok() && store() == nullptr) {
    result = grpc::Status(
        grpc::StatusCode::UNAVAILABLE,
        "coordinator is starting (migrating its index); retry shortly");
  }
  return result;
}

grpc::Status ServiceContext::Finish(const char* method,
                                    grpc::ServerContext* ctx,
                                    std::chrono::steady_clock::time_point t0,
                                    grpc::Status result) {
  if (result.error_code() == grpc::StatusCode::INTERNAL) {
    result = ExplainReadOnly(method, result);
  }
  const double secs =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - t0)
          .count();
  if (metrics_) metrics_->ObserveRpc(method, result.error_code(), secs);
  if (!result.ok() &&
      result.error_code() != grpc::StatusCode::FAILED_PRECONDITION &&
      result.error_code() != grpc::StatusCode::NOT_FOUND &&
      result.error_code() != grpc::StatusCode::INVALID_ARGUMENT) {
    MT_LOG(WARNING) << method << " from " << ctx->peer() << ": "
                    << result.error_message().substr(0, 300);
  }
  return result;
}

grpc::Status ServiceContext::ExplainReadOnly(const char* method,
                                             const grpc::Status& failed) const {
  const bool worker = IsWorkerWriteRpc(method);
  if (!worker && !IsAdminWriteRpc(method)) return failed;
  const std::string why = ReadOnlyReason();
  if (why.empty()) return failed;
  return grpc::Status(
      worker ? grpc::StatusCode::UNAVAILABLE
             : grpc::StatusCode::FAILED_PRECONDITION,
      absl::StrCat(method, " refused: ", ReadOnlyMessage(config_.data_dir, why),
                   worker ? "; retry later" : "", " [",
                   failed.error_message().substr(0, 200), "]"));
}

}  // namespace mtmarl::service

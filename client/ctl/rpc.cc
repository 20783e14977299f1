#include "client/ctl/rpc.h"

#include <grpc/support/log.h>
#include <openssl/evp.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <mutex>
#include <vector>

#include "absl/strings/match.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/strip.h"
#include "common/file_util.h"
#include "mtmarl/v1/artifacts.grpc.pb.h"

namespace mtmarl::ctl {
namespace {

constexpr char kConnectionErrorPayload[] = "mtmarl.ctl/connection";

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

std::string Env(const char* name) {
  const char* v = std::getenv(name);
  return v == nullptr ? "" : v;
}

std::string Trimmed(const std::string& s) {
  return std::string(absl::StripAsciiWhitespace(s));
}

std::string LastClusterFile() {
  const std::string home = Env("HOME");
  return (home.empty() ? std::string("/tmp") : home) + "/.mtmarl/last-cluster";
}

class Sha256 {
 public:
  Sha256() : ctx_(EVP_MD_CTX_new()) {
    EVP_DigestInit_ex(ctx_, EVP_sha256(), nullptr);
  }
  ~Sha256() { EVP_MD_CTX_free(ctx_); }
  void Update(const char* data, size_t n) { EVP_DigestUpdate(ctx_, data, n); }
  std::string Finish() {
    unsigned char md[32];
    unsigned int len = 0;
    EVP_DigestFinal_ex(ctx_, md, &len);
    static const char* hex = "0123456789abcdef";
    std::string out = "sha256:";
    for (unsigned i = 0; i < len; ++i) {
      out += hex[md[i] >> 4];
      out += hex[md[i] & 15];
    }
    return out;
  }

 private:
  EVP_MD_CTX* ctx_;
};

}  // namespace

absl::StatusOr<std::string> ResolveCoordinatorAddress(
    const std::string& flag, const std::string& data_dir) {
  if (!flag.empty()) return flag;
  const std::string env = Env("MTCTL_COORDINATOR");
  if (!env.empty()) return env;
  std::string dir = !data_dir.empty() ? data_dir : Env("MTCTL_DATA_DIR");
  const bool explicit_dir = !dir.empty();
  if (dir.empty()) dir = LastClusterDir();
  if (!dir.empty()) {
    auto text = ReadFile(dir + "/coordinator.addr");
    if (text.ok() && !Trimmed(*text).empty()) return Trimmed(*text);
    if (explicit_dir) {
      return absl::NotFoundError("no running local cluster in " + dir +
                                 " (start one with `mtctl up --data-dir " +
                                 dir + "`)");
    }
  }
  return absl::NotFoundError(
      "no coordinator given: pass --coordinator HOST:PORT, set "
      "MTCTL_COORDINATOR, or start a "
      "local cluster with `mtctl up`");
}

absl::StatusOr<std::string> ResolveToken(const std::string& token_file) {
  std::string file = token_file;
  if (file.empty()) {
    const std::string env = Env("MTCTL_TOKEN");
    if (!env.empty()) return Trimmed(env);
    file = Env("MTCTL_TOKEN_FILE");
  }
  if (file.empty()) return std::string();
  auto text = ReadFile(file);
  if (!text.ok()) {
    return absl::NotFoundError("cannot read the token file " + file + ": " +
                               std::string(text.status().message()));
  }
  return Trimmed(*text);
}

void RememberLastCluster(const std::string& data_dir) {
  const std::string file = LastClusterFile();
  (void)MakeDirs(file.substr(0, file.rfind('/')));
  char buf[4096];
  std::string abs = data_dir;
  if (::realpath(data_dir.c_str(), buf) != nullptr) abs = buf;
  (void)WriteFileAtomic(file, abs + "\n");
}

void ForgetLastCluster(const std::string& data_dir) {
  char buf[4096];
  std::string abs = data_dir;
  if (::realpath(data_dir.c_str(), buf) != nullptr) abs = buf;
  if (LastClusterDir() == abs) ::unlink(LastClusterFile().c_str());
}

std::string LastClusterDir() {
  auto text = ReadFile(LastClusterFile());
  return text.ok() ? Trimmed(*text) : "";
}

absl::StatusOr<std::shared_ptr<Connection>> Connection::Create(
    const ConnectionOptions& options) {
  if (options.address.empty())
    return absl::InvalidArgumentError("empty coordinator address");
  static std::once_flag log_hook;
  std::call_once(log_hook, [] { gpr_set_log_function(&CaptureGrpcLog); });
  auto conn = std::shared_ptr<Connection>(new Connection());
  conn->options_ = options;
  std::shared_ptr<grpc::ChannelCredentials> creds;
  if (!options.tls_ca_file.empty()) {
    auto pem = ReadFile(options.tls_ca_file);
    if (!pem.ok()) {
      return absl::NotFoundError("cannot read --tls-ca " + options.tls_ca_file +
                                 ": " + std::string(pem.status().message()));
    }
    grpc::SslCredentialsOptions ssl;
    ssl.pem_root_certs = *pem;
    creds = grpc::SslCredentials(ssl);
  } else {
    creds = grpc::InsecureChannelCredentials();
  }
  grpc::ChannelArguments args;
  args.SetMaxReceiveMessageSize(64 << 20);
  args.SetMaxSendMessageSize(64 << 20);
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
  conn->channel_ = grpc::CreateCustomChannel(options.address, creds, args);
  return conn;
}

std::unique_ptr<grpc::ClientContext> Connection::Context(
    double timeout_s) const {
  auto ctx = std::make_unique<grpc::ClientContext>();
  const double t = timeout_s > 0 ? timeout_s : options_.timeout_s;
  ctx->set_deadline(std::chrono::system_clock::now() +
                    std::chrono::milliseconds(static_cast<int64_t>(t * 1000)));
  if (!options_.token.empty())
    ctx->AddMetadata("authorization", "Bearer " + options_.token);
  return ctx;
}

absl::Status Connection::Convert(const grpc::Status& status,
                                 const std::string& what) const {
  if (status.ok()) return absl::OkStatus();
  const auto code = static_cast<absl::StatusCode>(status.error_code());
  std::string msg = status.error_message();
  absl::Status out;
  switch (status.error_code()) {
    case grpc::StatusCode::UNAVAILABLE: {
      const std::string grpc_error = LastGrpcError();
      if (!options_.tls_ca_file.empty() &&
          absl::StrContains(grpc_error, "Handshake failed")) {
        out = absl::UnavailableError(absl::StrCat(
            "TLS handshake with the coordinator at ", address(),
            " failed: is it serving TLS with a certificate signed by --tls-ca ",
            options_.tls_ca_file,
            "? (drop --tls-ca for a plaintext coordinator) [",
            grpc_error.substr(grpc_error.find("Handshake failed")), "]"));
      } else if (absl::StrContains(msg, "not in peer certificate")) {
        out = absl::UnavailableError(absl::StrCat(
            "the coordinator's TLS certificate does not name ", address(),
            ": connect by a name the certificate holds, or reissue it with "
            "that host as a subjectAltName [",
            msg, "]"));
      } else if (options_.tls_ca_file.empty() &&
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
      return absl::Status(code, msg.empty() ? what + " failed" : msg);
  }
  out.SetPayload(kConnectionErrorPayload, absl::Cord("1"));
  return out;
}

absl::Status MakeConnectionError(absl::Status status) {
  status.SetPayload(kConnectionErrorPayload, absl::Cord("1"));
  return status;
}

bool IsConnectionError(const absl::Status& status) {
  return status.GetPayload(kConnectionErrorPayload).has_value();
}

absl::StatusOr<std::string> FileDigest(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) return absl::NotFoundError("cannot open " + path);
  Sha256 h;
  std::vector<char> buf(1 << 20);
  while (in) {
    in.read(buf.data(), buf.size());
    h.Update(buf.data(), static_cast<size_t>(in.gcount()));
  }
  return h.Finish();
}

absl::Status DownloadArtifact(const Connection& conn, const std::string& digest,
                              const std::string& path) {
  auto stub = mtmarl::v1::ArtifactService::NewStub(conn.channel());
  const std::string tmp = path + ".part-" + std::to_string(::getpid());
  std::ofstream out(tmp, std::ios::binary | std::ios::trunc);
  if (!out) return absl::InternalError("cannot write " + tmp);
  Sha256 h;
  int64_t total = -1, got = 0;
  mtmarl::v1::DownloadRequest req;
  req.set_digest(digest);
  auto ctx = conn.Context(600);
  auto reader = stub->Download(ctx.get(), req);
  mtmarl::v1::DownloadChunk chunk;
  while (reader->Read(&chunk)) {
    if (chunk.total_size() > 0) total = chunk.total_size();
    if (chunk.offset() != got) {
      ::unlink(tmp.c_str());
      return absl::DataLossError("artifact " + digest + ": chunk at offset " +
                                 std::to_string(chunk.offset()) +
                                 ", expected " + std::to_string(got));
    }
    out.write(chunk.data().data(), chunk.data().size());
    h.Update(chunk.data().data(), chunk.data().size());
    got += static_cast<int64_t>(chunk.data().size());
  }
  const grpc::Status st = reader->Finish();
  out.close();
  if (!st.ok()) {
    ::unlink(tmp.c_str());
    absl::Status s = conn.Convert(st, "download of " + digest);
    if (IsConnectionError(s)) return s;
    return absl::Status(s.code(), "cannot fetch artifact " + digest + ": " +
                                      std::string(s.message()));
  }
  if (total >= 0 && got != total) {
    ::unlink(tmp.c_str());
    return absl::DataLossError("artifact " + digest + ": got " +
                               std::to_string(got) + " of " +
                               std::to_string(total) + " bytes");
  }
  const std::string actual = h.Finish();
  if (actual != digest) {
    ::unlink(tmp.c_str());
    return absl::DataLossError("artifact " + digest + ": content hashes to " +
                               actual);
  }
  if (::rename(tmp.c_str(), path.c_str()) != 0) {
    ::unlink(tmp.c_str());
    return absl::InternalError("cannot move the download to " + path);
  }
  return absl::OkStatus();
}

absl::StatusOr<std::string> UploadArtifact(
    const Connection& conn, const std::string& path, const std::string& kind,
    const std::string& job_id, int attempt, const std::string& lease_token) {
  auto digest = FileDigest(path);
  if (!digest.ok()) return digest.status();
  struct stat st;
  if (::stat(path.c_str(), &st) != 0)
    return absl::NotFoundError("cannot stat " + path);
  const int64_t size = st.st_size;
  auto stub = mtmarl::v1::ArtifactService::NewStub(conn.channel());
  for (int round = 0; round < 5; ++round) {
    mtmarl::v1::QueryUploadRequest qreq;
    qreq.set_digest(*digest);
    mtmarl::v1::QueryUploadResponse qresp;
    auto qctx = conn.Context();
    grpc::Status qs = stub->QueryUpload(qctx.get(), qreq, &qresp);
    if (!qs.ok()) return conn.Convert(qs, "upload of " + path);
    if (qresp.complete()) return *digest;
    int64_t offset = qresp.committed_size();
    std::ifstream in(path, std::ios::binary);
    in.seekg(offset);
    mtmarl::v1::UploadResponse resp;
    auto ctx = conn.Context(600);
    auto writer = stub->Upload(ctx.get(), &resp);
    std::vector<char> buf(1 << 20);
    bool ok = true;
    bool first = true;
    while (ok) {
      in.read(buf.data(), buf.size());
      const int64_t n = in.gcount();
      mtmarl::v1::UploadChunk chunk;
      chunk.set_digest(*digest);
      chunk.set_total_size(size);
      chunk.set_write_offset(offset);
      chunk.set_data(buf.data(), n);
      chunk.set_kind(kind);
      if (first) {
        chunk.set_job_id(job_id);
        chunk.set_attempt(attempt);
        chunk.set_lease_token(lease_token);
        first = false;
      }
      offset += n;
      const bool last = offset >= size;
      chunk.set_finish(last);
      ok = writer->Write(chunk);
      if (last) break;
    }
    writer->WritesDone();
    grpc::Status s = writer->Finish();
    if (s.ok() && resp.complete()) return *digest;
    if (!s.ok() && s.error_code() != grpc::StatusCode::UNAVAILABLE &&
        s.error_code() != grpc::StatusCode::ABORTED) {
      return conn.Convert(s, "upload of " + path);
    }
  }
  return absl::UnavailableError("upload of " + path +
                                " did not complete after 5 tries");
}

}  // namespace mtmarl::ctl

#include "server/service/auth.h"

#include <sys/stat.h>

#include <cstdlib>
#include <cstring>

#include "absl/strings/match.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/strip.h"
#include "common/file_util.h"

namespace mtmarl::service {
namespace {

bool ConstantTimeEquals(const std::string& a, const std::string& b) {
  if (a.size() != b.size()) return false;
  unsigned char diff = 0;
  for (size_t i = 0; i < a.size(); ++i)
    diff |= static_cast<unsigned char>(a[i] ^ b[i]);
  return diff == 0;
}

}  // namespace

grpc::Status Authorizer::Check(const grpc::ServerContext* ctx,
                               Role needed) const {
  if (!enabled()) return grpc::Status::OK;
  return Check(ctx->client_metadata(), needed);
}

grpc::Status Authorizer::Check(
    const std::multimap<grpc::string_ref, grpc::string_ref>& md,
    Role needed) const {
  if (!enabled()) return grpc::Status::OK;
  auto it = md.find("authorization");
  if (it == md.end()) {
    return grpc::Status(
        grpc::StatusCode::UNAUTHENTICATED,
        "this coordinator requires a bearer token: pass --token-file or set "
        "MTCTL_TOKEN");
  }
  std::string value(it->second.data(), it->second.size());
  // RFC 7235 section 2.1: the scheme is case-insensitive ("bearer" too).
  const std::string prefix = "bearer ";
  if (!absl::StartsWithIgnoreCase(value, prefix)) {
    return grpc::Status(grpc::StatusCode::UNAUTHENTICATED,
                        "authorization metadata must be 'Bearer <token>'");
  }
  const std::string token = value.substr(prefix.size());
  if (ConstantTimeEquals(token, admin_)) return grpc::Status::OK;
  if (!worker_.empty() && ConstantTimeEquals(token, worker_)) {
    if (needed == Role::kWorker) return grpc::Status::OK;
    return grpc::Status(
        grpc::StatusCode::PERMISSION_DENIED,
        "the worker token may not call this RPC; use the admin token");
  }
  return grpc::Status(grpc::StatusCode::UNAUTHENTICATED,
                      "invalid bearer token");
}

namespace {

class ReflectionAuthInterceptor final : public grpc::experimental::Interceptor {
 public:
  explicit ReflectionAuthInterceptor(const Authorizer* auth) : auth_(auth) {}
  void Intercept(grpc::experimental::InterceptorBatchMethods* m) override {
    using Hook = grpc::experimental::InterceptionHookPoints;
    if (m->QueryInterceptionHookPoint(Hook::POST_RECV_INITIAL_METADATA)) {
      denied_ = auth_->Check(*m->GetRecvInitialMetadata(), Role::kWorker);
    }
    if (!denied_.ok()) {
      if (m->QueryInterceptionHookPoint(Hook::PRE_SEND_MESSAGE)) {
        grpc::Slice empty;
        *m->GetSerializedSendMessage() = grpc::ByteBuffer(&empty, 1);
      }
      if (m->QueryInterceptionHookPoint(Hook::PRE_SEND_STATUS)) {
        m->ModifySendStatus(denied_);
      }
    }
    m->Proceed();
  }

 private:
  const Authorizer* auth_;
  grpc::Status denied_;
};

class ReflectionAuthFactory final
    : public grpc::experimental::ServerInterceptorFactoryInterface {
 public:
  explicit ReflectionAuthFactory(const Authorizer* auth) : auth_(auth) {}
  grpc::experimental::Interceptor* CreateServerInterceptor(
      grpc::experimental::ServerRpcInfo* info) override {
    static constexpr char kPrefix[] = "/grpc.reflection.";
    if (std::strncmp(info->method(), kPrefix, sizeof(kPrefix) - 1) != 0) {
      return nullptr;
    }
    return new ReflectionAuthInterceptor(auth_);
  }

 private:
  const Authorizer* auth_;
};

}  // namespace

std::unique_ptr<grpc::experimental::ServerInterceptorFactoryInterface>
MakeReflectionAuthInterceptorFactory(const Authorizer* auth) {
  return std::make_unique<ReflectionAuthFactory>(auth);
}

absl::StatusOr<std::string> LoadToken(const std::string& file,
                                      const char* env_var) {
  if (!file.empty()) {
    struct stat st;
    if (stat(file.c_str(), &st) != 0) {
      return absl::NotFoundError(
          absl::StrCat("token file ", file, " does not exist"));
    }
    if (st.st_mode & 077) {
      return absl::PermissionDeniedError(
          absl::StrCat("token file ", file,
                       " is readable by other users; run: chmod 600 ", file));
    }
    auto text = ReadFile(file);
    if (!text.ok()) return text.status();
    std::string token(absl::StripTrailingAsciiWhitespace(*text));
    if (token.size() < 16) {
      return absl::InvalidArgumentError(
          absl::StrCat("token in ", file,
                       " is shorter than 16 characters; generate one with "
                       "`openssl rand -hex 32`"));
    }
    return token;
  }
  const char* env = env_var ? std::getenv(env_var) : nullptr;
  if (env && *env) return std::string(env);
  return std::string();
}

bool IsLoopbackAddress(const std::string& address) {
  if (address.rfind("unix:", 0) == 0) return true;
  std::string host = address;
  if (!host.empty() && host[0] == '[') {
    host = host.substr(1, host.find(']') - 1);
  } else if (auto c = host.rfind(':'); c != std::string::npos) {
    host = host.substr(0, c);
  }
  return host == "localhost" || host == "::1" || host.rfind("127.", 0) == 0;
}

}  // namespace mtmarl::service

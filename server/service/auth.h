// File: server/service/auth.h
//
// Bearer-token authorisation for the coordinator's RPCs. Two roles: the admin
// token (mtctl: everything) and an optional worker token (worker protocol,
// artifacts, read-only queries). Tokens are compared in constant time.
// Immutable after construction; thread-safe.
#ifndef MTMARL_SERVER_SERVICE_AUTH_H_
#define MTMARL_SERVER_SERVICE_AUTH_H_

#include <map>
#include <memory>
#include <string>

#include "absl/status/statusor.h"
#include "grpcpp/server_context.h"
#include "grpcpp/support/server_interceptor.h"

namespace mtmarl::service {

enum class Role { kWorker = 1, kAdmin = 2 };

class Authorizer {
 public:
  // Empty admin token = authentication off (only allowed on loopback; the
  // server enforces that).
  Authorizer(std::string admin_token, std::string worker_token)
      : admin_(std::move(admin_token)), worker_(std::move(worker_token)) {}
  bool enabled() const { return !admin_.empty(); }
  // OK, UNAUTHENTICATED (no/unknown token) or PERMISSION_DENIED (a worker
  // token on an admin RPC).
  grpc::Status Check(const grpc::ServerContext* ctx, Role needed) const;
  // The same on a call's initial metadata.
  grpc::Status Check(
      const std::multimap<grpc::string_ref, grpc::string_ref>& metadata,
      Role needed) const;

 private:
  std::string admin_;
  std::string worker_;
};

// A server interceptor factory that puts gRPC's built-in reflection service
// (grpc.reflection.*, registered by the reflection plugin and not reachable
// by ServiceContext::Handle's per-RPC check) behind the same bearer token
// (worker role). A call without a valid token ends with UNAUTHENTICATED and
// every message the reflection service writes on it is replaced by an empty
// one, so nothing of the schema leaves. Calls of other services pass untouched
// (no interceptor is created for them). `auth` must outlive the server.
std::unique_ptr<grpc::experimental::ServerInterceptorFactoryInterface>
MakeReflectionAuthInterceptorFactory(const Authorizer* auth);

// Reads a token: from `file` if given (trailing whitespace stripped), else from
// the environment variable `env_var`. Empty when neither is set. A file that is
// readable by group/others is refused (chmod 600).
absl::StatusOr<std::string> LoadToken(const std::string& file,
                                      const char* env_var);

// True for 127.0.0.0/8, localhost, [::1] and unix: addresses.
bool IsLoopbackAddress(const std::string& address);

}  // namespace mtmarl::service

#endif  // MTMARL_SERVER_SERVICE_AUTH_H_

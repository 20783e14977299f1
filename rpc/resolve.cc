#include "rpc/resolve.h"

#include <unistd.h>

#include <climits>
#include <cstdlib>

#include "absl/strings/strip.h"
#include "common/file_util.h"

namespace mtmarl::rpc {
namespace {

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

std::string Absolute(const std::string& path) {
  char buf[PATH_MAX];
  return ::realpath(path.c_str(), buf) != nullptr ? std::string(buf) : path;
}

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
  (void)WriteFileAtomic(file, Absolute(data_dir) + "\n");
}

void ForgetLastCluster(const std::string& data_dir) {
  if (LastClusterDir() == Absolute(data_dir))
    ::unlink(LastClusterFile().c_str());
}

std::string LastClusterDir() {
  auto text = ReadFile(LastClusterFile());
  return text.ok() ? Trimmed(*text) : "";
}

}  // namespace mtmarl::rpc

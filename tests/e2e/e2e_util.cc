#include "tests/e2e/e2e_util.h"

#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cstdlib>
#include <thread>

#include "common/file_util.h"
#include "common/test_dirs.h"

namespace mtmarl::e2e {

std::string Bin(const std::string& name) {
  const char* dir = std::getenv("MTMARL_BINARY_DIR");
  return std::string(dir != nullptr ? dir : ".") + "/bin/" + name;
}

std::string MakeIsolatedHome(const std::string& prefix) {
  auto dir = MakeTempDir(prefix);
  if (!dir.ok()) return "";
  ::setenv("HOME", dir->c_str(), 1);
  ::unsetenv("MTCTL_COORDINATOR");
  ::unsetenv("MTCTL_DATA_DIR");
  return *dir;
}

std::string SourceDir() { return ::mtmarl::testing::SourceDir(); }

RunResult RunProgram(const std::vector<std::string>& argv, double timeout_s) {
  RunResult r;
  auto tmp = MakeTempDir("e2e-run");
  if (!tmp.ok()) return r;
  const std::string out = *tmp + "/out", err = *tmp + "/err";
  const pid_t pid = ::fork();
  if (pid == 0) {
    FILE* o = std::fopen(out.c_str(), "w");
    FILE* e = std::fopen(err.c_str(), "w");
    ::dup2(fileno(o), 1);
    ::dup2(fileno(e), 2);
    std::vector<char*> args;
    for (const auto& a : argv) args.push_back(const_cast<char*>(a.c_str()));
    args.push_back(nullptr);
    ::execv(args[0], args.data());
    ::_exit(127);
  }
  const auto deadline =
      std::chrono::steady_clock::now() +
      std::chrono::milliseconds(static_cast<int64_t>(timeout_s * 1000));
  int status = 0;
  while (true) {
    const pid_t w = ::waitpid(pid, &status, WNOHANG);
    if (w == pid) break;
    if (std::chrono::steady_clock::now() > deadline) {
      ::kill(pid, SIGKILL);
      ::waitpid(pid, &status, 0);
      r.exit_code = -9;
      break;
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  if (r.exit_code != -9)
    r.exit_code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  r.out = ReadFile(out).value_or("");
  r.err = ReadFile(err).value_or("");
  (void)RemoveAll(*tmp);
  return r;
}

RunResult Ctl(const std::string& data_dir, const std::vector<std::string>& args,
              double timeout_s) {
  std::vector<std::string> argv = {Bin("mtctl"), "--data-dir", data_dir};
  argv.insert(argv.end(), args.begin(), args.end());
  return RunProgram(argv, timeout_s);
}

nlohmann::json CtlJson(const std::string& data_dir,
                       const std::vector<std::string>& args, RunResult* raw) {
  std::vector<std::string> a = {"--format", "json"};
  a.insert(a.end(), args.begin(), args.end());
  RunResult r = Ctl(data_dir, a);
  if (raw != nullptr) *raw = r;
  nlohmann::json j = nlohmann::json::parse(r.out, nullptr, false);
  return j.is_discarded() ? nlohmann::json() : j;
}

bool WaitFor(const std::function<bool()>& pred, double timeout_s) {
  const auto deadline =
      std::chrono::steady_clock::now() +
      std::chrono::milliseconds(static_cast<int64_t>(timeout_s * 1000));
  while (std::chrono::steady_clock::now() < deadline) {
    if (pred()) return true;
    std::this_thread::sleep_for(std::chrono::milliseconds(250));
  }
  return pred();
}

std::string Sha256OfFile(const std::string& path) {
  RunResult r = RunProgram({"/usr/bin/sha256sum", path}, 60);
  if (r.exit_code != 0 || r.out.size() < 64) return "";
  return "sha256:" + r.out.substr(0, 64);
}

}  // namespace mtmarl::e2e

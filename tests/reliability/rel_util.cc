#include "tests/reliability/rel_util.h"

#include <fcntl.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <fstream>
#include <sstream>
#include <thread>

#include "common/file_util.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"

namespace mtmarl::rel {

Child::~Child() {
  if (!reaped_) {
    ::kill(pid_, SIGKILL);
    ::waitpid(pid_, &status_, 0);
  }
}

bool Child::Start(const std::vector<std::string>& argv,
                  const std::string& log) {
  if (!reaped_) return false;
  log_ = log;
  const pid_t pid = ::fork();
  if (pid < 0) return false;
  if (pid == 0) {
    const int fd = ::open(log.c_str(), O_WRONLY | O_CREAT | O_APPEND, 0644);
    const int in = ::open("/dev/null", O_RDONLY);
    if (fd >= 0) {
      ::dup2(fd, 1);
      ::dup2(fd, 2);
    }
    if (in >= 0) ::dup2(in, 0);
    ::setpgid(0, 0);
    std::vector<char*> args;
    for (const auto& a : argv) args.push_back(const_cast<char*>(a.c_str()));
    args.push_back(nullptr);
    ::execv(args[0], args.data());
    ::_exit(127);
  }
  pid_ = pid;
  reaped_ = false;
  return true;
}

bool Child::Alive() {
  if (reaped_) return false;
  if (::waitpid(pid_, &status_, WNOHANG) == pid_) {
    reaped_ = true;
    return false;
  }
  return true;
}

bool Child::Signal(int sig) {
  if (!Alive()) return false;
  ::kill(pid_, sig);
  if (sig == SIGKILL) {
    ::waitpid(pid_, &status_, 0);
    reaped_ = true;
  }
  return true;
}

int Child::Wait(double timeout_s) {
  const auto deadline =
      std::chrono::steady_clock::now() +
      std::chrono::milliseconds(static_cast<int64_t>(timeout_s * 1000));
  while (Alive()) {
    if (std::chrono::steady_clock::now() > deadline) {
      Signal(SIGKILL);
      break;
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  if (WIFEXITED(status_)) return WEXITSTATUS(status_);
  if (WIFSIGNALED(status_)) return -WTERMSIG(status_);
  return -1;
}

namespace {
int64_t StatusField(pid_t pid, const std::string& key) {
  std::ifstream in("/proc/" + std::to_string(pid) + "/status");
  std::string line;
  while (std::getline(in, line)) {
    if (line.rfind(key + ":", 0) == 0) {
      std::istringstream s(line.substr(key.size() + 1));
      int64_t v = -1;
      s >> v;
      return v;
    }
  }
  return -1;
}
}  // namespace

int64_t PeakRssKib(pid_t pid) { return StatusField(pid, "VmHWM"); }
int64_t RssKib(pid_t pid) { return StatusField(pid, "VmRSS"); }

std::vector<std::string> FastCoordFlags() {
  return {"--heartbeat-ms",   "500", "--lease-ttl-ms",    "2000",
          "--reaper-ms",      "200", "--backoff-base-ms", "100",
          "--backoff-max-ms", "400", "--long-poll-ms",    "1000"};
}

std::string StartCoord(Child* child, const std::string& data_dir,
                       const std::string& listen, const std::string& log,
                       const std::vector<std::string>& extra) {
  std::vector<std::string> argv = {e2e::Bin("mtcoord"), "--data-dir", data_dir,
                                   "--listen", listen};
  argv.insert(argv.end(), extra.begin(), extra.end());
  const size_t before = ReadFile(log).value_or("").size();
  if (!child->Start(argv, log)) return "";
  std::string addr;
  e2e::WaitFor(
      [&] {
        const std::string text = ReadFile(log).value_or("");
        const std::string key = "mtcoord listening on ";
        const size_t at = text.find(key, before);
        if (at == std::string::npos) return !child->Alive();
        const size_t start = at + key.size();
        const size_t end = text.find('\n', start);
        if (end == std::string::npos) return false;
        addr = text.substr(start, end - start);
        return true;
      },
      30);
  return addr;
}

bool StartWorker(Child* child, const std::string& addr, const std::string& name,
                 const std::string& cache_dir, const std::string& log,
                 const std::string& queue,
                 const std::vector<std::string>& extra) {
  std::vector<std::string> argv = {e2e::Bin("mtworker"),
                                   "--coordinator",
                                   addr,
                                   "--queue",
                                   queue,
                                   "--cache-dir",
                                   cache_dir,
                                   "--name",
                                   name,
                                   "--idle-wait-ms",
                                   "1000",
                                   "--preempt-window",
                                   "5"};
  argv.insert(argv.end(), extra.begin(), extra.end());
  return child->Start(argv, log);
}

nlohmann::json CtlAt(const std::string& addr,
                     const std::vector<std::string>& args,
                     e2e::RunResult* raw) {
  std::vector<std::string> argv = {e2e::Bin("mtctl"), "--coordinator", addr,
                                   "--format", "json"};
  argv.insert(argv.end(), args.begin(), args.end());
  e2e::RunResult r = e2e::RunProgram(argv, 60);
  if (raw != nullptr) *raw = r;
  nlohmann::json j = nlohmann::json::parse(r.out, nullptr, false);
  return j.is_discarded() ? nlohmann::json() : j;
}

std::map<std::string, std::string> JobStates(const std::string& addr,
                                             const std::string& sweep) {
  std::vector<std::string> args = {"jobs"};
  if (!sweep.empty()) args.insert(args.end(), {"--sweep", sweep});
  nlohmann::json jobs = CtlAt(addr, args);
  std::map<std::string, std::string> out;
  if (!jobs.is_array()) return out;
  for (const auto& j : jobs) out[j["job"]] = j["state"];
  return out;
}

int ExpectExactlyOnce(const std::string& addr, const std::string& sweep,
                      const std::set<std::string>& kinds) {
  int lost = 0;
  nlohmann::json jobs = CtlAt(addr, {"jobs", "--sweep", sweep});
  EXPECT_TRUE(jobs.is_array()) << jobs.dump();
  if (!jobs.is_array()) return lost;
  for (const auto& j : jobs) {
    if (!kinds.count(j["kind"])) continue;
    const std::string id = j["job"];
    EXPECT_EQ(j["state"], "SUCCEEDED") << id;
    nlohmann::json detail = CtlAt(addr, {"job", id});
    EXPECT_TRUE(detail.is_object()) << id;
    if (!detail.is_object()) continue;
    int ok = 0;
    for (const auto& a : detail["attempts"]) {
      const std::string outcome = a["outcome"];
      if (outcome == "EXITED_OK") ++ok;
      if (outcome == "LOST") ++lost;
      EXPECT_THAT(outcome, ::testing::AnyOf("EXITED_OK", "LOST", "PREEMPTED"))
          << id << " attempt " << a["attempt"];
    }
    EXPECT_EQ(ok, 1) << id << ": " << detail["attempts"].dump();
    if (j["kind"] == "collect") {
      EXPECT_EQ(detail["outputs"].size(), 1u) << id;
      if (detail["outputs"].size() == 1)
        EXPECT_EQ(detail["outputs"][0]["name"], "dataset");
    }
  }
  return lost;
}

std::string Tail(const std::string& path, size_t n) {
  std::string text = ReadFile(path).value_or("");
  return text.size() > n ? text.substr(text.size() - n) : text;
}

}  // namespace mtmarl::rel

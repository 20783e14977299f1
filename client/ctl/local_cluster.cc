#include "client/ctl/local_cluster.h"

#include <arpa/inet.h>
#include <dirent.h>
#include <fcntl.h>
#include <netinet/in.h>
#include <signal.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <chrono>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <mutex>
#include <sstream>
#include <thread>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_join.h"
#include "absl/strings/strip.h"
#include "common/file_util.h"
#include "common/status_macros.h"
#include "nlohmann/json.hpp"

namespace mtmarl::ctl {
namespace {

std::string BaseName(const std::string& path) {
  const size_t slash = path.rfind('/');
  return slash == std::string::npos ? path : path.substr(slash + 1);
}

bool FileExists(const std::string& path) {
  struct stat st;
  return ::stat(path.c_str(), &st) == 0;
}

void SleepSeconds(double s) {
  std::this_thread::sleep_for(std::chrono::duration<double>(s));
}

std::string PidPath(const std::string& dir, const std::string& name) {
  return dir + "/pids/" + name + ".pid";
}

// Reaps `pid` if it is our child and has exited (so it does not linger as a
// zombie that looks alive).
void ReapIfChild(int pid) {
  int status = 0;
  ::waitpid(pid, &status, WNOHANG);
}

absl::Status WriteClusterFile(const ClusterInfo& info) {
  nlohmann::json j;
  j["address"] = info.address;
  if (!info.console_url.empty()) j["console"] = info.console_url;
  j["data_dir"] = info.data_dir;
  j["processes"] = nlohmann::json::array();
  for (const auto& p : info.processes) {
    j["processes"].push_back(
        {{"name", p.name}, {"pid", p.pid}, {"argv", p.argv}, {"log", p.log}});
  }
  return WriteFileAtomic(info.data_dir + "/cluster.json", j.dump(2) + "\n");
}

std::string ProgramOf(const ProcessInfo& p) {
  return p.argv.empty() ? std::string() : BaseName(p.argv[0]);
}

}  // namespace

std::string SelfDir() {
  char buf[4096];
  const ssize_t n = ::readlink("/proc/self/exe", buf, sizeof(buf) - 1);
  if (n <= 0) return ".";
  buf[n] = '\0';
  std::string path(buf);
  const size_t slash = path.rfind('/');
  return slash == std::string::npos ? "." : path.substr(0, slash);
}

std::string FileTail(const std::string& path, size_t max_bytes) {
  auto text = ReadFile(path);
  if (!text.ok()) return "";
  if (text->size() <= max_bytes) return *text;
  return text->substr(text->size() - max_bytes);
}

absl::StatusOr<int> PickFreePort() {
  const int fd = ::socket(AF_INET, SOCK_STREAM, 0);
  if (fd < 0)
    return absl::InternalError(absl::StrCat("socket: ", std::strerror(errno)));
  sockaddr_in addr{};
  addr.sin_family = AF_INET;
  addr.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  addr.sin_port = 0;
  if (::bind(fd, reinterpret_cast<sockaddr*>(&addr), sizeof(addr)) != 0) {
    const int e = errno;
    ::close(fd);
    return absl::InternalError(
        absl::StrCat("bind 127.0.0.1:0: ", std::strerror(e)));
  }
  socklen_t len = sizeof(addr);
  ::getsockname(fd, reinterpret_cast<sockaddr*>(&addr), &len);
  const int port = ntohs(addr.sin_port);
  ::close(fd);
  return port;
}

absl::StatusOr<int> SpawnDaemon(const std::vector<std::string>& argv,
                                const std::string& log_path) {
  if (argv.empty())
    return absl::InvalidArgumentError("SpawnDaemon: empty argv");
  if (::access(argv[0].c_str(), X_OK) != 0) {
    return absl::NotFoundError(
        argv[0] + " is not an executable program (build it first)");
  }
  int pipefd[2];
  if (::pipe2(pipefd, O_CLOEXEC) != 0) {
    return absl::InternalError(absl::StrCat("pipe: ", std::strerror(errno)));
  }
  const int log_fd =
      ::open(log_path.c_str(), O_WRONLY | O_CREAT | O_APPEND | O_CLOEXEC, 0644);
  if (log_fd < 0) {
    const int e = errno;
    ::close(pipefd[0]);
    ::close(pipefd[1]);
    return absl::InternalError(
        absl::StrCat("cannot open log ", log_path, ": ", std::strerror(e)));
  }
  std::vector<char*> cargv;
  for (const auto& a : argv) cargv.push_back(const_cast<char*>(a.c_str()));
  cargv.push_back(nullptr);
  const pid_t pid = ::fork();
  if (pid < 0) {
    const int e = errno;
    ::close(pipefd[0]);
    ::close(pipefd[1]);
    ::close(log_fd);
    return absl::InternalError(absl::StrCat("fork: ", std::strerror(e)));
  }
  if (pid == 0) {
    // Child: new session, no controlling terminal, output to the log.
    ::setsid();
    const int null_fd = ::open("/dev/null", O_RDONLY);
    if (null_fd >= 0) ::dup2(null_fd, 0);
    ::dup2(log_fd, 1);
    ::dup2(log_fd, 2);
    ::signal(SIGPIPE, SIG_DFL);
    ::execv(cargv[0], cargv.data());
    const int e = errno;
    (void)!::write(pipefd[1], &e, sizeof(e));
    ::_exit(127);
  }
  ::close(pipefd[1]);
  ::close(log_fd);
  int child_errno = 0;
  const ssize_t n = ::read(pipefd[0], &child_errno, sizeof(child_errno));
  ::close(pipefd[0]);
  if (n == sizeof(child_errno)) {
    ::waitpid(pid, nullptr, 0);
    return absl::InternalError(absl::StrCat("cannot execute ", argv[0], ": ",
                                            std::strerror(child_errno)));
  }
  return static_cast<int>(pid);
}

bool ProcessAlive(int pid, const std::string& program) {
  if (pid <= 0) return false;
  ReapIfChild(pid);
  if (::kill(pid, 0) != 0 && errno == ESRCH) return false;
  std::ifstream stat("/proc/" + std::to_string(pid) + "/stat");
  if (stat) {
    std::string line;
    std::getline(stat, line);
    const size_t close = line.rfind(')');
    if (close != std::string::npos && close + 2 < line.size()) {
      const char state = line[close + 2];
      if (state == 'Z' || state == 'X') return false;
    }
  }
  if (program.empty()) return true;
  std::ifstream cmd("/proc/" + std::to_string(pid) + "/cmdline",
                    std::ios::binary);
  if (!cmd) return false;
  // argv[0], or argv[1] when the program is a script run by an interpreter.
  std::string arg;
  for (int i = 0; i < 2 && std::getline(cmd, arg, '\0'); ++i) {
    if (BaseName(arg) == program) return true;
  }
  return false;
}

absl::Status StopProcess(int pid, const std::string& program, double grace_s) {
  if (!ProcessAlive(pid, program)) return absl::OkStatus();
  ::kill(pid, SIGTERM);
  const auto deadline =
      std::chrono::steady_clock::now() + std::chrono::duration<double>(grace_s);
  while (std::chrono::steady_clock::now() < deadline) {
    if (!ProcessAlive(pid, program)) return absl::OkStatus();
    SleepSeconds(0.05);
  }
  ::kill(pid, SIGKILL);
  for (int i = 0; i < 100; ++i) {
    if (!ProcessAlive(pid, program)) return absl::OkStatus();
    SleepSeconds(0.05);
  }
  return absl::InternalError(absl::StrCat("process ", pid, " (", program,
                                          ") survived SIGKILL for 5 s"));
}

absl::StatusOr<ClusterInfo> ReadLocalCluster(const std::string& data_dir) {
  auto text = ReadFile(data_dir + "/cluster.json");
  if (!text.ok()) {
    return absl::NotFoundError("no local cluster was started in " + data_dir +
                               " (start one with `mtctl up --data-dir " +
                               data_dir + "`)");
  }
  ClusterInfo info;
  info.data_dir = data_dir;
  try {
    const nlohmann::json j = nlohmann::json::parse(*text);
    info.address = j.at("address").get<std::string>();
    info.console_url = j.value("console", "");
    for (const auto& p : j.at("processes")) {
      ProcessInfo pi;
      pi.name = p.at("name").get<std::string>();
      pi.pid = p.at("pid").get<int>();
      pi.argv = p.at("argv").get<std::vector<std::string>>();
      pi.log = p.value("log", "");
      pi.alive = ProcessAlive(pi.pid, ProgramOf(pi));
      info.processes.push_back(std::move(pi));
    }
  } catch (const std::exception& e) {
    return absl::DataLossError(
        data_dir + "/cluster.json is corrupt: " + e.what() +
        " (stop stray processes by hand and delete the file)");
  }
  return info;
}

std::vector<int> FindWorkersOf(const std::string& address) {
  std::vector<int> pids;
  if (address.empty()) return pids;
  DIR* proc = ::opendir("/proc");
  if (proc == nullptr) return pids;
  const uid_t me = ::getuid();
  while (const dirent* e = ::readdir(proc)) {
    char* end = nullptr;
    const long pid = std::strtol(e->d_name, &end, 10);
    if (pid <= 0 || *end != '\0' || pid == ::getpid()) continue;
    struct stat st;
    if (::stat(absl::StrCat("/proc/", pid).c_str(), &st) != 0 ||
        st.st_uid != me) {
      continue;
    }
    std::ifstream cmd(absl::StrCat("/proc/", pid, "/cmdline"),
                      std::ios::binary);
    std::vector<std::string> argv;
    for (std::string arg; std::getline(cmd, arg, '\0');) argv.push_back(arg);
    // argv[0], or argv[1] for a script run by an interpreter.
    size_t first = 0;
    while (first < argv.size() && first < 2 &&
           BaseName(argv[first]) != "mtworker") {
      ++first;
    }
    if (first >= argv.size() || first >= 2) continue;
    for (size_t i = first + 1; i < argv.size(); ++i) {
      if ((argv[i] == "--coordinator" && i + 1 < argv.size() &&
           argv[i + 1] == address) ||
          argv[i] == "--coordinator=" + address) {
        if (ProcessAlive(static_cast<int>(pid), "mtworker"))
          pids.push_back(static_cast<int>(pid));
        break;
      }
    }
  }
  ::closedir(proc);
  return pids;
}

absl::Status StopLocalCluster(const std::string& data_dir, double grace_s,
                              std::vector<int>* also_stopped) {
  auto info = ReadLocalCluster(data_dir);
  if (!info.ok()) {
    if (absl::IsNotFound(info.status())) return absl::OkStatus();
    return info.status();
  }
  std::vector<std::string> errors;
  std::mutex mu;
  auto stop_all = [&](const std::vector<std::pair<int, std::string>>& procs) {
    std::vector<std::thread> stoppers;
    for (const auto& [pid, program] : procs) {
      stoppers.emplace_back([&, pid = pid, program = program] {
        absl::Status s = StopProcess(pid, program, grace_s);
        if (!s.ok()) {
          std::lock_guard<std::mutex> lock(mu);
          errors.push_back(std::string(s.message()));
        }
      });
    }
    for (auto& t : stoppers) t.join();
  };
  // Workers first (they report PREEMPTED to the coordinator), in parallel;
  // then those started by hand against this coordinator.
  std::vector<std::pair<int, std::string>> own;
  for (const auto& p : info->processes) {
    if (p.name != "mtcoord") own.emplace_back(p.pid, ProgramOf(p));
  }
  stop_all(own);
  const bool coordinator_alive = std::any_of(
      info->processes.begin(), info->processes.end(),
      [](const ProcessInfo& p) { return p.name == "mtcoord" && p.alive; });
  if (coordinator_alive) {
    std::vector<std::pair<int, std::string>> foreign;
    for (int pid : FindWorkersOf(info->address)) {
      foreign.emplace_back(pid, "mtworker");
      if (also_stopped != nullptr) also_stopped->push_back(pid);
    }
    stop_all(foreign);
  }
  for (const auto& p : info->processes) {
    if (p.name != "mtcoord") continue;
    absl::Status s = StopProcess(p.pid, ProgramOf(p), grace_s);
    if (!s.ok()) errors.push_back(std::string(s.message()));
  }
  if (!errors.empty()) return absl::InternalError(absl::StrJoin(errors, "; "));
  for (const auto& p : info->processes)
    ::unlink(PidPath(data_dir, p.name).c_str());
  ::unlink((data_dir + "/coordinator.addr").c_str());
  ::unlink((data_dir + "/cluster.json").c_str());
  return absl::OkStatus();
}

namespace {

// Starts again, with their recorded arguments and logs, the workers of `info`
// that are not alive; rewrites their pid files and cluster.json.
absl::Status RestartDeadWorkers(ClusterInfo* info) {
  for (auto& p : info->processes) {
    if (p.name == "mtcoord" || p.alive) continue;
    auto pid = SpawnDaemon(p.argv, p.log);
    if (!pid.ok()) return pid.status();
    p.pid = *pid;
    p.alive = true;
    RETURN_IF_ERROR(WriteFileAtomic(PidPath(info->data_dir, p.name),
                                    absl::StrCat(p.pid, "\n")));
    info->restarted.push_back(p.name);
  }
  if (info->restarted.empty()) return absl::OkStatus();
  return WriteClusterFile(*info);
}

}  // namespace

absl::StatusOr<ClusterInfo> StartLocalCluster(const LocalClusterConfig& config,
                                              const ReadyProbe& probe) {
  if (config.data_dir.empty())
    return absl::InvalidArgumentError("--data-dir is empty");
  if (config.cpu_workers < 0 || config.gpu_workers < 0) {
    return absl::InvalidArgumentError("worker counts must be >= 0");
  }
  const std::string dir = config.data_dir;
  // Reuse a cluster whose coordinator lives (restarting dead workers only:
  // a new coordinator on a new port would cut the live workers off); clear
  // a dead one's leftovers.
  if (FileExists(dir + "/cluster.json")) {
    auto existing = ReadLocalCluster(dir);
    if (existing.ok()) {
      auto coord = std::find_if(
          existing->processes.begin(), existing->processes.end(),
          [](const ProcessInfo& p) { return p.name == "mtcoord"; });
      if (coord != existing->processes.end() && coord->alive &&
          probe(existing->address).ok()) {
        RETURN_IF_ERROR(RestartDeadWorkers(&*existing));
        existing->already_running = true;
        return existing;
      }
    }
    absl::Status s = StopLocalCluster(dir, 5);
    if (!s.ok()) return s;
  }
  for (const char* sub : {"", "/pids", "/logs", "/coord", "/workers"}) {
    absl::Status s = MakeDirs(dir + sub);
    if (!s.ok()) return s;
  }
  const std::string bin = config.bin_dir.empty() ? SelfDir() : config.bin_dir;
  const std::string coord_bin = bin + "/mtcoord";
  const std::string worker_bin = bin + "/mtworker";
  if (::access(coord_bin.c_str(), X_OK) != 0) {
    return absl::NotFoundError(
        coord_bin + " not found: build it (ninja mtcoord) or pass --bin-dir");
  }
  if (config.cpu_workers + config.gpu_workers > 0 &&
      ::access(worker_bin.c_str(), X_OK) != 0) {
    return absl::NotFoundError(
        worker_bin +
        " not found: build it (ninja mtworker), pass --bin-dir, or start "
        "with --cpu-workers 0 --gpu-workers 0");
  }

  ClusterInfo info;
  info.data_dir = dir;
  auto cleanup = [&](absl::Status error) {
    (void)WriteClusterFile(info);
    (void)StopLocalCluster(dir, 5);
    return error;
  };

  // The coordinator: a free port, retried if another process grabs it first.
  absl::Status last_error = absl::UnknownError("coordinator did not start");
  for (int attempt = 0; attempt < 3 && info.address.empty(); ++attempt) {
    auto port = PickFreePort();
    if (!port.ok()) return port.status();
    const std::string address = absl::StrCat("127.0.0.1:", *port);
    ProcessInfo p;
    p.name = "mtcoord";
    p.argv = {coord_bin, "--data-dir", dir + "/coord", "--listen", address};
    // The web console on a second free loopback port, unless the caller
    // chose one.
    std::string console_url;
    if (std::find(config.coordinator_args.begin(),
                  config.coordinator_args.end(),
                  "--http-listen") == config.coordinator_args.end()) {
      auto console_port = PickFreePort();
      if (!console_port.ok()) return console_port.status();
      p.argv.push_back("--http-listen");
      p.argv.push_back(absl::StrCat("127.0.0.1:", *console_port));
      console_url = absl::StrCat("http://127.0.0.1:", *console_port, "/");
    }
    p.argv.insert(p.argv.end(), config.coordinator_args.begin(),
                  config.coordinator_args.end());
    p.log = dir + "/logs/mtcoord.log";
    auto pid = SpawnDaemon(p.argv, p.log);
    if (!pid.ok()) return pid.status();
    p.pid = *pid;
    const auto deadline = std::chrono::steady_clock::now() +
                          std::chrono::duration<double>(config.ready_timeout_s);
    bool ready = false;
    while (std::chrono::steady_clock::now() < deadline) {
      if (!ProcessAlive(p.pid, "mtcoord")) break;
      absl::Status s = probe(address);
      if (s.ok()) {
        ready = true;
        break;
      }
      last_error = s;
      SleepSeconds(0.1);
    }
    if (ready) {
      info.address = address;
      info.console_url = console_url;
      (void)WriteFileAtomic(PidPath(dir, p.name), absl::StrCat(p.pid, "\n"));
      info.processes.push_back(std::move(p));
      break;
    }
    const bool died = !ProcessAlive(p.pid, "mtcoord");
    (void)StopProcess(p.pid, "mtcoord", 5);
    last_error = absl::UnavailableError(absl::StrCat(
        "the coordinator ",
        died ? "exited"
             : "did not answer within " +
                   std::to_string(static_cast<int>(config.ready_timeout_s)) +
                   " s",
        " (", p.log, "):\n", FileTail(p.log, 1500)));
    if (!died) break;  // a hang is not a port race; do not retry
  }
  if (info.address.empty()) return cleanup(last_error);

  auto start_worker = [&](const std::string& queue, int index) -> absl::Status {
    ProcessInfo p;
    p.name = absl::StrCat("mtworker-", queue, "-", index);
    const std::string wdir = dir + "/workers/" + p.name;
    RETURN_IF_ERROR(MakeDirs(wdir + "/cache"));
    p.argv = {worker_bin,
              "--coordinator",
              info.address,
              "--queue",
              queue,
              "--device",
              queue == "gpu" ? "auto" : "cpu",
              "--cache-dir",
              wdir + "/cache",
              "--name",
              p.name};
    p.argv.insert(p.argv.end(), config.worker_args.begin(),
                  config.worker_args.end());
    p.log = dir + "/logs/" + p.name + ".log";
    auto pid = SpawnDaemon(p.argv, p.log);
    if (!pid.ok()) return pid.status();
    p.pid = *pid;
    (void)WriteFileAtomic(PidPath(dir, p.name), absl::StrCat(p.pid, "\n"));
    info.processes.push_back(std::move(p));
    return absl::OkStatus();
  };
  for (int i = 0; i < config.gpu_workers; ++i) {
    absl::Status s = start_worker("gpu", i);
    if (!s.ok()) return cleanup(s);
  }
  for (int i = 0; i < config.cpu_workers; ++i) {
    absl::Status s = start_worker("cpu", i);
    if (!s.ok()) return cleanup(s);
  }
  RETURN_IF_ERROR(WriteClusterFile(info));
  RETURN_IF_ERROR(
      WriteFileAtomic(dir + "/coordinator.addr", info.address + "\n"));
  // A worker that dies at once (bad flag, missing library) is reported now.
  SleepSeconds(0.3);
  for (auto& p : info.processes) {
    p.alive = ProcessAlive(p.pid, ProgramOf(p));
    if (!p.alive) {
      return cleanup(absl::InternalError(
          absl::StrCat(p.name, " exited right after start (", p.log, "):\n",
                       FileTail(p.log, 1500))));
    }
  }
  return info;
}

}  // namespace mtmarl::ctl

#include "common/dir_archive.h"

#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cstdio>

#include "absl/strings/str_cat.h"
#include "common/file_util.h"

namespace mtmarl {
namespace {

bool Exists(const std::string& path) {
  struct stat st;
  return ::stat(path.c_str(), &st) == 0;
}

}  // namespace

absl::Status RunCommand(const std::vector<std::string>& argv) {
  auto tmp = MakeTempDir("mtmarl-cmd");
  if (!tmp.ok()) return tmp.status();
  const std::string out = *tmp + "/out";
  const pid_t pid = ::fork();
  if (pid < 0) return absl::InternalError("fork failed");
  if (pid == 0) {
    FILE* f = std::fopen(out.c_str(), "w");
    if (f != nullptr) {
      ::dup2(fileno(f), 1);
      ::dup2(fileno(f), 2);
    }
    std::vector<char*> args;
    for (const auto& a : argv) args.push_back(const_cast<char*>(a.c_str()));
    args.push_back(nullptr);
    ::execvp(args[0], args.data());
    ::_exit(127);
  }
  int status = 0;
  ::waitpid(pid, &status, 0);
  auto text = ReadFile(out);
  (void)RemoveAll(*tmp);
  if (WIFEXITED(status) && WEXITSTATUS(status) == 0) return absl::OkStatus();
  std::string tail = text.ok() ? *text : "";
  if (tail.size() > 800) tail = tail.substr(tail.size() - 800);
  return absl::InternalError(
      absl::StrCat(argv[0], " failed (status ", status, "): ", tail));
}

absl::Status PackDir(const std::string& dir, const std::string& tar_path) {
  return RunCommand({"tar", "--sort=name", "--mtime=@0", "--owner=0",
                     "--group=0", "--numeric-owner", "--format=gnu", "-cf",
                     tar_path, "-C", dir, "."});
}

absl::Status UnpackTar(const std::string& tar_path, const std::string& dir) {
  const std::string tmp = dir + ".unpack-" + std::to_string(::getpid());
  (void)RemoveAll(tmp);
  absl::Status s = MakeDirs(tmp);
  if (!s.ok()) return s;
  s = RunCommand({"tar", "-xf", tar_path, "-C", tmp});
  if (!s.ok()) {
    (void)RemoveAll(tmp);
    return s;
  }
  if (::rename(tmp.c_str(), dir.c_str()) != 0) {
    (void)RemoveAll(tmp);
    if (Exists(dir)) return absl::OkStatus();  // another unpack won the race
    return absl::InternalError("cannot move " + tmp + " to " + dir);
  }
  return absl::OkStatus();
}

}  // namespace mtmarl

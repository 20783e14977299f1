#include "common/provenance.h"

#include <unistd.h>

#include <mutex>
#include <thread>

#include "absl/base/config.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_join.h"

namespace mtmarl {
namespace build_info {
// Defined in the generated build_info.cc (common/gen_build_info.cmake).
extern const char kCommit[];
extern const bool kDirty;
extern const char kBuildType[];
extern const char kCompiler[];
}  // namespace build_info

namespace {

std::mutex& Mu() {
  static std::mutex* mu = new std::mutex;
  return *mu;
}

std::map<std::string, std::string>& Libraries() {
  static auto* libs = new std::map<std::string, std::string>{
#ifdef ABSL_LTS_RELEASE_VERSION
      {"abseil", std::to_string(ABSL_LTS_RELEASE_VERSION)},
#endif
      {"nlohmann_json", absl::StrCat(NLOHMANN_JSON_VERSION_MAJOR, ".",
                                     NLOHMANN_JSON_VERSION_MINOR, ".",
                                     NLOHMANN_JSON_VERSION_PATCH)},
  };
  return *libs;
}

std::string HostName() {
  char buf[256] = {0};
  if (::gethostname(buf, sizeof(buf) - 1) != 0) return "unknown";
  return buf;
}

}  // namespace

std::string Provenance::ShortCommit() const {
  std::string s = commit.size() > 12 ? commit.substr(0, 12) : commit;
  if (dirty) s += "-dirty";
  return s;
}

nlohmann::json Provenance::ToJson() const {
  return {{"commit", commit},         {"dirty", dirty},
          {"build_type", build_type}, {"compiler", compiler},
          {"libraries", libraries},   {"host", host},
          {"threads", threads}};
}

Provenance Provenance::FromJson(const nlohmann::json& j) {
  Provenance p;
  if (!j.is_object()) return p;
  p.commit = j.value("commit", "");
  p.dirty = j.value("dirty", false);
  p.build_type = j.value("build_type", "");
  p.compiler = j.value("compiler", "");
  if (j.contains("libraries") && j["libraries"].is_object()) {
    for (const auto& [k, v] : j["libraries"].items())
      if (v.is_string()) p.libraries[k] = v.get<std::string>();
  }
  p.host = j.value("host", "");
  p.threads = j.value("threads", 0);
  return p;
}

std::string Provenance::ToText() const {
  std::vector<std::string> libs;
  for (const auto& [name, version] : libraries)
    libs.push_back(absl::StrCat(name, " ", version));
  return absl::StrCat("commit ", commit, dirty ? " (dirty)" : "", "\n",
                      "build ", build_type, ", ", compiler, "\n",
                      "libraries: ", absl::StrJoin(libs, ", "), "\n", "host ",
                      host, ", ", threads, " hardware threads\n");
}

Provenance BuildProvenance() {
  Provenance p;
  p.commit = build_info::kCommit;
  p.dirty = build_info::kDirty;
  p.build_type = build_info::kBuildType;
  p.compiler = build_info::kCompiler;
  {
    std::lock_guard<std::mutex> lock(Mu());
    p.libraries = Libraries();
  }
  p.host = HostName();
  p.threads = static_cast<int>(std::thread::hardware_concurrency());
  return p;
}

void AddLibraryVersion(const std::string& name, const std::string& version) {
  std::lock_guard<std::mutex> lock(Mu());
  Libraries()[name] = version;
}

std::string VersionText(const std::string& program) {
  std::string text =
      absl::StrCat(program, " (mtmarl)\n", BuildProvenance().ToText());
  text.pop_back();  // CLI11 adds the last newline
  return text;
}

}  // namespace mtmarl

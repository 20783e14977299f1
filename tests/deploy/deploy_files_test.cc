// Offline checks of deploy/: the Kubernetes manifests are well-formed and
// consistent with each other, and every flag that the manifests, systemd units
// and Slurm scripts pass to mtcoord / mtworker is one those programs accept
// (checked against their real --help). The container build files are checked
// without a container engine (none runs here, docs/deploy.md): stages, copied
// files and built targets exist, the runtime stage installs real Debian 12
// runtime packages, and the build context leaves the build dirs out. No
// cluster needed.
#include <array>
#include <cctype>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <map>
#include <regex>
#include <set>
#include <string>
#include <vector>

#include "common/file_util.h"
#include "common/status_matchers.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "yaml-cpp/yaml.h"

namespace mtmarl {
namespace {

std::string Env(const char* name) {
  const char* v = std::getenv(name);
  return v != nullptr ? v : ".";
}
std::string Src(const std::string& rel) {
  return Env("MTMARL_SOURCE_DIR") + "/" + rel;
}

std::string HelpOf(const std::string& program) {
  const std::string cmd =
      Env("MTMARL_BINARY_DIR") + "/bin/" + program + " --help 2>&1";
  FILE* pipe = popen(cmd.c_str(), "r");
  std::string out;
  if (pipe == nullptr) return out;
  std::array<char, 4096> buf;
  size_t n;
  while ((n = fread(buf.data(), 1, buf.size(), pipe)) > 0)
    out.append(buf.data(), n);
  pclose(pipe);
  return out;
}

std::set<std::string> FlagsIn(const std::string& text) {
  std::set<std::string> flags;
  static const std::regex kFlag("(^|[\\s(\"'=])(--[a-z][a-z0-9-]*)");
  for (auto it = std::sregex_iterator(text.begin(), text.end(), kFlag);
       it != std::sregex_iterator(); ++it) {
    flags.insert((*it)[2].str());
  }
  return flags;
}

void ExpectAccepted(const std::string& program,
                    const std::set<std::string>& flags,
                    const std::string& where) {
  const std::string help = HelpOf(program);
  ASSERT_THAT(help, ::testing::HasSubstr("--"))
      << program << " --help printed nothing";
  const std::set<std::string> accepted = FlagsIn(help);
  for (const auto& flag : flags) {
    EXPECT_TRUE(accepted.count(flag))
        << where << " passes " << flag << " to " << program
        << ", which does not accept it";
  }
}

std::vector<YAML::Node> LoadManifests() {
  std::vector<YAML::Node> docs;
  const YAML::Node kustomization =
      YAML::LoadFile(Src("deploy/k8s/kustomization.yaml"));
  for (const auto& r : kustomization["resources"]) {
    for (const auto& doc :
         YAML::LoadAllFromFile(Src("deploy/k8s/" + r.as<std::string>()))) {
      docs.push_back(doc);
    }
  }
  return docs;
}

const YAML::Node* FindKind(const std::vector<YAML::Node>& docs,
                           const std::string& kind, const std::string& name) {
  for (const auto& d : docs) {
    if (d["kind"].as<std::string>() == kind &&
        d["metadata"]["name"].as<std::string>() == name) {
      return &d;
    }
  }
  return nullptr;
}

TEST(DeployFilesTest, KustomizationListsEveryManifestAndEachIsWellFormed) {
  const YAML::Node kustomization =
      YAML::LoadFile(Src("deploy/k8s/kustomization.yaml"));
  std::set<std::string> listed;
  for (const auto& r : kustomization["resources"])
    listed.insert(r.as<std::string>());
  for (const auto& entry :
       std::filesystem::directory_iterator(Src("deploy/k8s"))) {
    const std::string name = entry.path().filename().string();
    if (name == "kustomization.yaml" || entry.path().extension() != ".yaml")
      continue;
    EXPECT_TRUE(listed.count(name)) << name << " is not in kustomization.yaml";
  }
  for (const auto& doc : LoadManifests()) {
    ASSERT_TRUE(doc["apiVersion"] && doc["kind"] && doc["metadata"]["name"]);
  }
}

TEST(DeployFilesTest, ManifestsAreConsistent) {
  const auto docs = LoadManifests();
  const YAML::Node* coord = FindKind(docs, "StatefulSet", "mtcoord");
  ASSERT_NE(coord, nullptr);
  EXPECT_EQ((*coord)["spec"]["replicas"].as<int>(), 1)
      << "one coordinator owns the SQLite index";
  const YAML::Node* svc = FindKind(docs, "Service", "mtcoord");
  ASSERT_NE(svc, nullptr);
  EXPECT_EQ(
      (*svc)["spec"]["selector"]["app.kubernetes.io/name"].as<std::string>(),
      (*coord)["spec"]["template"]["metadata"]["labels"]
              ["app.kubernetes.io/name"]
                  .as<std::string>());
  const YAML::Node* gpu = FindKind(docs, "Deployment", "mtworker-gpu");
  ASSERT_NE(gpu, nullptr);
  const auto gpu_container =
      (*gpu)["spec"]["template"]["spec"]["containers"][0];
  EXPECT_EQ(gpu_container["resources"]["limits"]["nvidia.com/gpu"].as<int>(),
            1);
  const YAML::Node* hpa =
      FindKind(docs, "HorizontalPodAutoscaler", "mtworker-cpu");
  ASSERT_NE(hpa, nullptr);
  const std::string target =
      (*hpa)["spec"]["scaleTargetRef"]["name"].as<std::string>();
  EXPECT_NE(FindKind(docs, "Deployment", target), nullptr)
      << "HPA targets " << target;
  // The HPA scales on a metric the coordinator really exports.
  ASSERT_OK_AND_ASSIGN(std::string metrics_src,
                       ReadFile(Src("server/service/metrics.cc")));
  const std::string metric =
      (*hpa)["spec"]["metrics"][0]["external"]["metric"]["name"]
          .as<std::string>();
  EXPECT_THAT(metrics_src, ::testing::HasSubstr("\"" + metric + "\""));
  // Every pod that mounts the token mounts the same Secret.
  for (const auto& doc : docs) {
    if (!doc["spec"] || !doc["spec"]["template"]) continue;
    for (const auto& vol : doc["spec"]["template"]["spec"]["volumes"]) {
      if (vol["secret"]) {
        EXPECT_EQ(vol["secret"]["secretName"].as<std::string>(),
                  "mtmarl-token");
      }
    }
  }
}

TEST(DeployFilesTest, ManifestFlagsAreAcceptedByThePrograms) {
  for (const auto& doc : LoadManifests()) {
    if (!doc["spec"] || !doc["spec"]["template"]) continue;
    for (const auto& c : doc["spec"]["template"]["spec"]["containers"]) {
      const std::string program =
          std::filesystem::path(c["command"][0].as<std::string>())
              .filename()
              .string();
      std::string args;
      for (const auto& a : c["args"]) args += " " + a.as<std::string>();
      ExpectAccepted(program, FlagsIn(args),
                     doc["metadata"]["name"].as<std::string>());
    }
  }
}

TEST(DeployFilesTest, SystemdAndSlurmFlagsAreAcceptedByThePrograms) {
  const std::map<std::string, std::string> files = {
      {"deploy/systemd/mtcoord.service", "mtcoord"},
      {"deploy/systemd/mtworker@.service", "mtworker"},
      {"deploy/slurm/coordinator.sbatch", "mtcoord"},
      {"deploy/slurm/worker.sh", "mtworker"},
  };
  for (const auto& [file, program] : files) {
    ASSERT_OK_AND_ASSIGN(std::string text, ReadFile(Src(file)));
    // Lines that build the program's command line: ExecStart=, exec, ARGS.
    std::string relevant;
    size_t start = 0;
    while (start < text.size()) {
      size_t end = text.find('\n', start);
      if (end == std::string::npos) end = text.size();
      const std::string line = text.substr(start, end - start);
      if (line.rfind("#", 0) != 0 &&
          (line.find("ExecStart=") != std::string::npos ||
           line.find("ARGS") != std::string::npos ||
           line.find("exec ") != std::string::npos)) {
        relevant += line + "\n";
      }
      start = end + 1;
    }
    const auto flags = FlagsIn(relevant);
    EXPECT_FALSE(flags.empty()) << file << " passes no flags?";
    ExpectAccepted(program, flags, file);
  }
}

// ------------------------------------------------------------ containers

// A Dockerfile as instructions: continuation lines joined, comments dropped.
struct Instruction {
  std::string op;    // upper case: FROM, RUN, COPY, ...
  std::string args;  // the rest of the line
};

std::vector<Instruction> ParseDockerfile(const std::string& text) {
  std::vector<Instruction> out;
  std::string logical;
  size_t start = 0;
  auto flush = [&] {
    const size_t b = logical.find_first_not_of(" \t");
    if (b != std::string::npos) {
      const std::string line = logical.substr(b);
      const size_t sp = line.find_first_of(" \t");
      Instruction ins;
      ins.op = line.substr(0, sp);
      for (char& c : ins.op) c = static_cast<char>(std::toupper(c));
      if (sp != std::string::npos) ins.args = line.substr(sp + 1);
      out.push_back(ins);
    }
    logical.clear();
  };
  while (start <= text.size()) {
    size_t end = text.find('\n', start);
    if (end == std::string::npos) end = text.size();
    std::string line = text.substr(start, end - start);
    start = end + 1;
    const size_t b = line.find_first_not_of(" \t");
    if (b != std::string::npos && line[b] == '#') continue;
    if (!line.empty() && line.back() == '\\') {
      line.pop_back();
      logical += line + " ";
      continue;
    }
    logical += line;
    flush();
  }
  return out;
}

std::vector<std::string> Words(const std::string& s) {
  std::vector<std::string> w;
  std::string cur;
  for (char c : s) {
    if (std::isspace(static_cast<unsigned char>(c))) {
      if (!cur.empty()) w.push_back(cur);
      cur.clear();
    } else {
      cur += c;
    }
  }
  if (!cur.empty()) w.push_back(cur);
  return w;
}

// Every binary the build declares (mtmarl_cc_binary(NAME x ...)).
std::set<std::string> DeclaredBinaries() {
  std::set<std::string> out;
  static const std::regex kBin("mtmarl_cc_binary\\(NAME ([A-Za-z0-9_]+)");
  std::filesystem::recursive_directory_iterator it(Src("")), end;
  for (; it != end; ++it) {
    const std::string name = it->path().filename().string();
    if (it->is_directory() && (name.rfind("build", 0) == 0 ||
                               name.rfind(".", 0) == 0 || name == "shared")) {
      it.disable_recursion_pending();
      continue;
    }
    if (name != "CMakeLists.txt") continue;
    auto text = ReadFile(it->path().string());
    if (!text.ok()) continue;
    for (auto m = std::sregex_iterator(text->begin(), text->end(), kBin);
         m != std::sregex_iterator(); ++m)
      out.insert((*m)[1].str());
  }
  return out;
}

std::string Shell(const std::string& cmd, int* rc = nullptr) {
  FILE* pipe = popen((cmd + " 2>/dev/null").c_str(), "r");
  std::string out;
  if (pipe == nullptr) return out;
  std::array<char, 4096> buf;
  size_t n;
  while ((n = fread(buf.data(), 1, buf.size(), pipe)) > 0)
    out.append(buf.data(), n);
  const int status = pclose(pipe);
  if (rc != nullptr) *rc = status;
  return out;
}

TEST(ContainerFilesTest, StagesCopiedFilesAndTargetsExist) {
  const std::set<std::string> binaries = DeclaredBinaries();
  ASSERT_TRUE(binaries.count("mtcoord") && binaries.count("mtworker"));
  for (const std::string& file : std::vector<std::string>{
           "deploy/container/Dockerfile", "deploy/container/Dockerfile.cuda"}) {
    ASSERT_OK_AND_ASSIGN(std::string text, ReadFile(Src(file)));
    const auto ins = ParseDockerfile(text);
    std::set<std::string> stages, copied;
    int froms = 0;
    bool ran_install_deps = false;
    for (const auto& i : ins) {
      const auto w = Words(i.args);
      if (i.op == "FROM") {
        ++froms;
        ASSERT_FALSE(w.empty()) << file;
        if (file == "deploy/container/Dockerfile") {
          EXPECT_EQ(w[0], "debian:12")
              << file << ": the CPU image is Debian 12";
        }
        if (w.size() >= 3) stages.insert(w[2]);
      } else if (i.op == "COPY" || i.op == "ADD") {
        std::string from;
        std::vector<std::string> paths;
        for (const auto& x : w) {
          if (x.rfind("--from=", 0) == 0)
            from = x.substr(7);
          else if (x.rfind("--", 0) != 0)
            paths.push_back(x);
        }
        ASSERT_GE(paths.size(), 2u) << file << ": " << i.args;
        if (!from.empty()) {
          EXPECT_TRUE(stages.count(from))
              << file << ": COPY --from=" << from << " names no earlier stage";
          continue;
        }
        for (size_t k = 0; k + 1 < paths.size(); ++k) {
          EXPECT_TRUE(std::filesystem::exists(Src(paths[k])))
              << file << " copies " << paths[k] << ", which does not exist";
          copied.insert(paths[k]);
        }
      } else if (i.op == "RUN") {
        if (i.args.find("deploy/install-deps.sh") != std::string::npos) {
          EXPECT_TRUE(copied.count("deploy/install-deps.sh") ||
                      copied.count("."))
              << file << " runs install-deps.sh before copying it";
          ran_install_deps = true;
        }
        // cmake --build ... --target a b c: every target is a real binary.
        const size_t t = i.args.find("--target");
        if (t != std::string::npos) {
          for (const auto& x : Words(i.args.substr(t + 8))) {
            if (x.rfind("&&", 0) == 0 || x.rfind("-", 0) == 0) break;
            EXPECT_TRUE(binaries.count(x))
                << file << " builds target " << x << ", which is no binary";
          }
        }
      } else if (i.op == "ENTRYPOINT") {
        static const std::regex kProg("\"([^\"]+)\"");
        std::smatch m;
        ASSERT_TRUE(std::regex_search(i.args, m, kProg)) << file;
        const std::string prog =
            std::filesystem::path(m[1].str()).filename().string();
        EXPECT_TRUE(binaries.count(prog))
            << file << ": ENTRYPOINT " << prog << " is not built";
      }
    }
    EXPECT_GE(froms, 1) << file;
    if (file == "deploy/container/Dockerfile") {
      EXPECT_GE(froms, 2) << file << " is a multi-stage build";
      EXPECT_TRUE(ran_install_deps)
          << file << ": the build stage installs deploy/install-deps.sh's list";
    }
  }
}

// The CPU image's runtime stage installs runtime packages only (no -dev),
// each a real Debian 12 package (known to this Debian 12 machine's dpkg), and
// the libraries of the dependencies the build links (gRPC, protobuf,
// LibTorch, SQLite, ...) are among them.
TEST(ContainerFilesTest, RuntimeStageInstallsDebianRuntimePackages) {
  int rc = 0;
  Shell("dpkg-query --version", &rc);
  if (rc != 0) GTEST_SKIP() << "no dpkg here";
  ASSERT_OK_AND_ASSIGN(std::string text,
                       ReadFile(Src("deploy/container/Dockerfile")));
  const auto ins = ParseDockerfile(text);
  // The last stage's apt-get install list.
  std::set<std::string> runtime;
  for (const auto& i : ins) {
    if (i.op == "FROM") runtime.clear();
    if (i.op != "RUN") continue;
    const auto w = Words(i.args);
    for (size_t k = 1; k < w.size(); ++k) {
      if (w[k] != "install" || w[k - 1] != "apt-get") continue;
      for (size_t j = k + 1; j < w.size() && w[j] != "&&"; ++j)
        if (w[j][0] != '-') runtime.insert(w[j]);
    }
  }
  ASSERT_FALSE(runtime.empty());
  std::string list;
  for (const auto& p : runtime) {
    EXPECT_EQ(p.find("-dev"), std::string::npos)
        << p << ": the runtime stage needs no -dev package";
    list += " " + p;
  }
  const std::string known = Shell("dpkg-query -W -f='${Package}\\n'" + list);
  for (const auto& p : runtime) {
    EXPECT_THAT(known, ::testing::HasSubstr(p + "\n"))
        << "runtime package " << p << " is not a Debian 12 package here";
  }
  for (const char* lib : {"libgrpc++", "libprotobuf", "libtorch", "libsqlite3",
                          "libyaml-cpp", "libzstd", "libssl"}) {
    EXPECT_THAT(list, ::testing::HasSubstr(lib))
        << "the runtime stage installs no " << lib;
  }
}

// `COPY . .` must not send the build directories (GBs) to the engine.
TEST(ContainerFilesTest, BuildContextIgnoresBuildDirectories) {
  ASSERT_OK_AND_ASSIGN(
      std::string ignore,
      ReadFile(Src("deploy/container/Dockerfile.dockerignore")));
  EXPECT_THAT(ignore, ::testing::HasSubstr("build*"));
  EXPECT_THAT(ignore, ::testing::HasSubstr(".git"));
  ASSERT_OK_AND_ASSIGN(
      std::string cuda_ignore,
      ReadFile(Src("deploy/container/Dockerfile.cuda.dockerignore")));
  EXPECT_EQ(cuda_ignore, ignore);
}

}  // namespace
}  // namespace mtmarl

// Offline checks of deploy/: the Kubernetes manifests are well-formed and
// consistent with each other, and every flag that the manifests, systemd units
// and Slurm scripts pass to mtcoord / mtworker is one those programs accept
// (checked against their real --help). No cluster needed.
#include <array>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <map>
#include <regex>
#include <set>
#include <string>
#include <vector>

#include "envs/common/file_util.h"
#include "envs/common/status_matchers.h"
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

}  // namespace
}  // namespace mtmarl

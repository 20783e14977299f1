#include "common/provenance.h"

#include <cstdio>
#include <cstdlib>
#include <string>

#include "gmock/gmock.h"
#include "gtest/gtest.h"

namespace mtmarl {
namespace {

using ::testing::HasSubstr;
using ::testing::MatchesRegex;

std::string Shell(const std::string& cmd) {
  std::string out;
  FILE* p = ::popen(cmd.c_str(), "r");
  if (p == nullptr) return out;
  char buf[256];
  while (std::fgets(buf, sizeof(buf), p)) out += buf;
  ::pclose(p);
  while (!out.empty() && (out.back() == '\n' || out.back() == ' '))
    out.pop_back();
  return out;
}

TEST(ProvenanceTest, CommitIsTheSourceTreesHead) {
  const Provenance p = BuildProvenance();
  const char* src = std::getenv("MTMARL_SOURCE_DIR");
  ASSERT_NE(src, nullptr) << "run through ctest";
  const std::string head =
      Shell(std::string("git -C '") + src + "' rev-parse HEAD 2>/dev/null");
  if (head.empty()) {
    EXPECT_EQ(p.commit, "unknown");  // not a git checkout
  } else {
    // The build regenerates build_info.cc, so the binary's commit is HEAD
    // as of this build (ctest runs the binary of the last build).
    EXPECT_EQ(p.commit, head);
  }
  EXPECT_FALSE(p.build_type.empty());
  EXPECT_THAT(p.compiler, MatchesRegex("[A-Za-z]+ [0-9.]+"));
  EXPECT_GT(p.threads, 0);
  EXPECT_FALSE(p.host.empty());
  EXPECT_TRUE(p.libraries.count("abseil"));
}

TEST(ProvenanceTest, LibrariesJsonAndText) {
  AddLibraryVersion("LibTorch", "1.13.0");
  AddLibraryVersion("LibTorch", "1.13.1");
  Provenance p = BuildProvenance();
  EXPECT_EQ(p.libraries["LibTorch"], "1.13.1");
  const Provenance back = Provenance::FromJson(p.ToJson());
  EXPECT_EQ(back.commit, p.commit);
  EXPECT_EQ(back.dirty, p.dirty);
  EXPECT_EQ(back.libraries, p.libraries);
  EXPECT_EQ(back.threads, p.threads);
  p.commit = "0123456789abcdef0123456789abcdef01234567";
  p.dirty = true;
  EXPECT_EQ(p.ShortCommit(), "0123456789ab-dirty");
  EXPECT_THAT(
      p.ToText(),
      HasSubstr("commit 0123456789abcdef0123456789abcdef01234567 (dirty)\n"));
  EXPECT_THAT(p.ToText(), HasSubstr("LibTorch 1.13.1"));
  EXPECT_THAT(VersionText("mtctl"), HasSubstr("mtctl (mtmarl)\ncommit "));
  // Old records without provenance read as empty.
  EXPECT_EQ(Provenance::FromJson(nlohmann::json()).commit, "");
}

}  // namespace
}  // namespace mtmarl

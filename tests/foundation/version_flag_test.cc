// Every program answers --version with its provenance (common/
// provenance.h): exit 0, "<program> (mtmarl)", the commit the build was made
// from (the same for every program, and a commit of the source tree), the
// build type, compiler and libraries. The list comes from CMake (the
// programs this build has).
#include <sys/wait.h>

#include <cstdio>
#include <cstdlib>
#include <string>
#include <vector>

#include "absl/strings/str_split.h"
#include "common/provenance.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"

namespace mtmarl {
namespace {

using ::testing::HasSubstr;
using ::testing::MatchesRegex;
using ::testing::StartsWith;

// stdout of a shell command; fails the test on a non-zero exit.
std::string RunShell(const std::string& cmd) {
  std::string out;
  FILE* pipe = ::popen(cmd.c_str(), "r");
  if (pipe == nullptr) return out;
  char buf[512];
  while (std::fgets(buf, sizeof(buf), pipe)) out += buf;
  const int status = ::pclose(pipe);
  EXPECT_TRUE(WIFEXITED(status) && WEXITSTATUS(status) == 0) << cmd << "\n"
                                                             << out;
  return out;
}

// A commit line: 40 hex digits (plus " (dirty)"), or "unknown" outside git.
std::string CommitOf(const std::string& out) {
  const size_t at = out.find("\ncommit ");
  if (at == std::string::npos) return "";
  const size_t end = out.find_first_of(" \n", at + 8);
  return out.substr(at + 8, end - at - 8);
}

TEST(VersionFlagTest, EveryProgramPrintsItsProvenance) {
  const char* bin = std::getenv("MTMARL_BINARY_DIR");
  const char* src = std::getenv("MTMARL_SOURCE_DIR");
  ASSERT_TRUE(bin != nullptr && src != nullptr) << "run through ctest";
  const std::vector<std::string> programs =
      absl::StrSplit(MTMARL_PROGRAMS, ',', absl::SkipEmpty());
  ASSERT_FALSE(programs.empty());
  const Provenance self = BuildProvenance();
  std::string first_commit;
  for (const std::string& p : programs) {
    const std::string out =
        RunShell(std::string(bin) + "/bin/" + p + " --version 2>&1");
    EXPECT_THAT(out, StartsWith(p + " (mtmarl)\ncommit ")) << out;
    EXPECT_THAT(out, HasSubstr("\nbuild " + self.build_type + ", " +
                               self.compiler + "\n"))
        << out;
    EXPECT_THAT(out, HasSubstr("abseil ")) << out;
    // One build, one commit (the test itself may be older in a partial
    // build, so it is not the reference); a real commit of this tree.
    const std::string commit = CommitOf(out);
    if (first_commit.empty()) first_commit = commit;
    EXPECT_EQ(commit, first_commit) << p;
    if (commit != "unknown") {
      EXPECT_THAT(commit, MatchesRegex("[0-9a-f]{40}")) << out;
      EXPECT_EQ(RunShell("git -C '" + std::string(src) + "' cat-file -t " +
                         commit + " 2>&1"),
                "commit\n")
          << commit << " is not a commit of " << src;
    }
  }
}

}  // namespace
}  // namespace mtmarl

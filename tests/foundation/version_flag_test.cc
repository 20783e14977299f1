// Every program answers --version with its provenance (envs/common/
// provenance.h): exit 0, "<program> (mtmarl)", then the commit this build was
// made from (the same as this test's, built in the same build) and the build
// type, compiler and libraries. The list comes from CMake (the programs this
// build has).
#include <sys/wait.h>

#include <cstdio>
#include <cstdlib>
#include <string>
#include <vector>

#include "absl/strings/str_split.h"
#include "envs/common/provenance.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"

namespace mtmarl {
namespace {

using ::testing::HasSubstr;
using ::testing::StartsWith;

TEST(VersionFlagTest, EveryProgramPrintsItsProvenance) {
  const char* bin = std::getenv("MTMARL_BINARY_DIR");
  ASSERT_NE(bin, nullptr) << "run through ctest";
  const std::vector<std::string> programs =
      absl::StrSplit(MTMARL_PROGRAMS, ',', absl::SkipEmpty());
  ASSERT_FALSE(programs.empty());
  const Provenance self = BuildProvenance();
  for (const std::string& p : programs) {
    const std::string cmd = std::string(bin) + "/bin/" + p + " --version 2>&1";
    FILE* pipe = ::popen(cmd.c_str(), "r");
    ASSERT_NE(pipe, nullptr) << cmd;
    std::string out;
    char buf[512];
    while (std::fgets(buf, sizeof(buf), pipe)) out += buf;
    const int status = ::pclose(pipe);
    EXPECT_TRUE(WIFEXITED(status) && WEXITSTATUS(status) == 0) << cmd << "\n"
                                                               << out;
    EXPECT_THAT(out, StartsWith(p + " (mtmarl)\ncommit " + self.commit)) << out;
    EXPECT_THAT(out, HasSubstr("build " + self.build_type + ", " +
                               self.compiler + "\n"))
        << out;
    EXPECT_THAT(out, HasSubstr("abseil ")) << out;
  }
}

}  // namespace
}  // namespace mtmarl

// The build's other shapes configure: the training-core-only build that
// bench/gpu.sh uses on a GPU machine (no gRPC, no SQLite), and builds without
// tests. A CMakeLists that refers to a target those shapes lack (a test, the
// coordinator) fails here instead of on the GPU machine. Configure only; the
// main build already compiles every source.
#include <cstdio>
#include <cstdlib>
#include <string>

#include "common/file_util.h"
#include "gtest/gtest.h"

namespace mtmarl {
namespace {

struct Output {
  int exit_code = -1;
  std::string text;
};

Output RunShell(const std::string& command) {
  Output out;
  FILE* pipe = ::popen((command + " 2>&1").c_str(), "r");
  if (pipe == nullptr) return out;
  char buf[4096];
  size_t n;
  while ((n = std::fread(buf, 1, sizeof(buf), pipe)) > 0)
    out.text.append(buf, n);
  const int status = ::pclose(pipe);
  out.exit_code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  return out;
}

class BuildOptionsTest : public ::testing::Test {
 protected:
  void SetUp() override {
    const char* src = std::getenv("MTMARL_SOURCE_DIR");
    ASSERT_NE(src, nullptr);
    source_ = src;
    auto dir = MakeTempDir("build-options");
    ASSERT_TRUE(dir.ok()) << dir.status();
    dir_ = *dir;
  }
  void TearDown() override { (void)RemoveAll(dir_); }

  // Configures into a fresh dir with `flags`; returns `cmake --build --target
  // help` (every target of that build) or fails the test.
  std::string Configure(const std::string& name, const std::string& flags) {
    const std::string build = dir_ + "/" + name;
    Output conf = RunShell("cmake -S '" + source_ + "' -B '" + build +
                           "' -G Ninja " + flags);
    EXPECT_EQ(conf.exit_code, 0) << conf.text;
    Output help = RunShell("cmake --build '" + build + "' --target help");
    EXPECT_EQ(help.exit_code, 0) << help.text;
    return help.text;
  }

  static bool Has(const std::string& targets, const std::string& name) {
    return targets.find(name + ":") != std::string::npos;
  }

  std::string source_, dir_;
};

TEST_F(BuildOptionsTest,
       TrainingCoreOnlyWithoutTestsHasTheTrainerNotTheService) {
  const std::string targets = Configure(
      "core", "-DMTMARL_TRAINING_CORE_ONLY=ON -DMTMARL_BUILD_TESTS=OFF");
  for (const char* want :
       {"mttrain", "mteval", "mtdata", "mtenv", "train_bench", "eval_bench"})
    EXPECT_TRUE(Has(targets, want)) << want << " missing:\n" << targets;
  for (const char* absent :
       {"mtcoord", "mtworker", "mtctl", "coord_bench", "data_cli_test"})
    EXPECT_FALSE(Has(targets, absent)) << absent << " present";
}

TEST_F(BuildOptionsTest, FullBuildWithoutTestsHasEveryProgramAndNoTests) {
  const std::string targets = Configure("notests", "-DMTMARL_BUILD_TESTS=OFF");
  for (const char* want :
       {"mtcoord", "mtworker", "mtctl", "mttrain", "mteval", "mtenv"})
    EXPECT_TRUE(Has(targets, want)) << want << " missing:\n" << targets;
  EXPECT_FALSE(Has(targets, "slurm_live_test"));
  EXPECT_FALSE(Has(targets, "data_cli_test"));
}

}  // namespace
}  // namespace mtmarl

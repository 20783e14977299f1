// End-to-end tests of `mtdata import-vault` / `export-vault` on a real
// registered task (LBF): flags, exit codes and messages are user contracts.
#include <sys/wait.h>

#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <string>

#include "absl/strings/str_cat.h"
#include "common/file_util.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"

namespace mtmarl::data::vault {
namespace {

using ::testing::HasSubstr;

struct Result {
  int rc = -1;
  std::string out;  // stdout + stderr
};

Result RunMtdata(const std::string& args) {
  const char* bin = std::getenv("MTMARL_BINARY_DIR");
  const std::string exe =
      absl::StrCat(bin != nullptr ? bin : ".", "/bin/mtdata");
  Result r;
  FILE* p = ::popen(absl::StrCat(exe, " ", args, " 2>&1").c_str(), "r");
  if (p == nullptr) return r;
  char buf[4096];
  size_t n;
  while ((n = std::fread(buf, 1, sizeof(buf), p)) > 0) r.out.append(buf, n);
  const int status = ::pclose(p);
  r.rc = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  return r;
}

TEST(VaultCliTest, ExportImportVerifyAndRefusals) {
  auto tmp = MakeTempDir("mtdata_vault_cli");
  ASSERT_TRUE(tmp.ok());
  const std::string ds = *tmp + "/ds",
                    vault = *tmp + "/vaults/lbf/8x8.vlt/Mixed";
  Result c =
      RunMtdata(absl::StrCat("collect lbf/8x8-2p-2f --rollouts 2 ",
                             "--episodes-per-rollout 8 --seed 3 ",
                             "--reference-episodes 8 --quiet --out ", ds));
  ASSERT_EQ(c.rc, 0) << c.out;
  Result e = RunMtdata(absl::StrCat("export-vault ", ds, " --out ", vault,
                                    " --numbered-manifest"));
  ASSERT_EQ(e.rc, 0) << e.out;
  EXPECT_THAT(e.out, HasSubstr("Flashbax vault version 1.2"));
  EXPECT_TRUE(std::filesystem::exists(vault + "/manifest.0000000000000001"));

  Result i = RunMtdata(absl::StrCat("import-vault ", vault,
                                    " --env lbf --task 8x8-2p-2f --out ", *tmp,
                                    "/imported"));
  ASSERT_EQ(i.rc, 0) << i.out;
  EXPECT_THAT(i.out, HasSubstr("from vault version 1.2"));
  EXPECT_THAT(i.out, HasSubstr("manifest sha256 "));
  Result v = RunMtdata(absl::StrCat("verify ", *tmp, "/imported"));
  EXPECT_EQ(v.rc, 0) << v.out;

  // Wrong task: exit 1, both shapes, nothing written.
  Result w = RunMtdata(absl::StrCat("import-vault ", vault,
                                    " --env lbf --task 10x10-3p-3f --out ",
                                    *tmp, "/wrong"));
  EXPECT_EQ(w.rc, 1);
  EXPECT_THAT(w.out, HasSubstr("INVALID_ARGUMENT"));
  EXPECT_THAT(w.out, HasSubstr(", 2, 12)"));
  EXPECT_THAT(w.out, HasSubstr(", 3, 18)"));
  EXPECT_FALSE(std::filesystem::exists(*tmp + "/wrong"));
  // Not a vault; a missing required flag (CLI11 usage error).
  Result n = RunMtdata(absl::StrCat(
      "import-vault ", ds, " --env lbf --task 8x8-2p-2f --out ", *tmp, "/x"));
  EXPECT_EQ(n.rc, 1);
  EXPECT_THAT(n.out, HasSubstr("metadata.json"));
  Result u = RunMtdata(absl::StrCat("import-vault ", vault, " --env lbf"));
  EXPECT_NE(u.rc, 0);
  EXPECT_THAT(u.out, HasSubstr("--task is required"));
  (void)RemoveAll(*tmp);
}

}  // namespace
}  // namespace mtmarl::data::vault

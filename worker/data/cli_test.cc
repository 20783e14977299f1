// End-to-end tests of the mtdata CLI on a real registered task (LBF).
#include <sys/stat.h>
#include <sys/wait.h>

#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <string>

#include "absl/strings/str_cat.h"
#include "common/file_util.h"
#include "common/status_matchers.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "nlohmann/json.hpp"
#include "worker/data/dataset.h"

namespace mtmarl::data {
namespace {

using ::testing::HasSubstr;

bool Exists(const std::string& path) {
  struct stat st;
  return ::stat(path.c_str(), &st) == 0;
}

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

class CliTest : public ::testing::Test {
 protected:
  void SetUp() override {
    auto d = MakeTempDir("mtdata_cli_test");
    ASSERT_TRUE(d.ok());
    tmp_ = *d;
  }
  void TearDown() override { (void)RemoveAll(tmp_); }
  std::string tmp_;
};

TEST_F(CliTest, CollectStatsVerifySampleOnLbf) {
  const std::string out = tmp_ + "/lbf8";
  Result c = RunMtdata(absl::StrCat(
      "collect lbf/8x8-2p-2f --rollouts 3 --seed 1 --out ", out,
      " --episodes-per-rollout 4 --reference-episodes 8 --threads 2 "
      "--quiet"));
  ASSERT_EQ(c.rc, 0) << c.out;
  EXPECT_THAT(c.out, HasSubstr("12 episodes"));
  EXPECT_TRUE(Exists(out + "/manifest.json"));
  EXPECT_FALSE(Exists(out + ".partial"));

  Result s = RunMtdata(absl::StrCat("stats ", out, " --format json"));
  ASSERT_EQ(s.rc, 0) << s.out;
  const nlohmann::json j = nlohmann::json::parse(s.out);
  EXPECT_EQ(j["task"], "lbf/8x8-2p-2f");
  EXPECT_EQ(j["subsets"]["all"]["episodes"], 12);
  EXPECT_EQ(j["subsets"]["low"]["episodes"], 8);
  EXPECT_EQ(j["subsets"]["high"]["episodes"], 4);
  EXPECT_EQ(j["checkpoints"].size(), 3u);
  Result t = RunMtdata(absl::StrCat("stats ", out));
  ASSERT_EQ(t.rc, 0) << t.out;
  EXPECT_THAT(t.out, HasSubstr("reference return (expert)"));

  Result v = RunMtdata(absl::StrCat("verify ", out));
  EXPECT_EQ(v.rc, 0) << v.out;
  EXPECT_THAT(v.out, HasSubstr("chunks OK"));

  Result p = RunMtdata(absl::StrCat(
      "sample ", out, " --batch-size 16 --seq-len 10 --batches 2"));
  ASSERT_EQ(p.rc, 0) << p.out;
  EXPECT_THAT(p.out, HasSubstr("B=16, T=10"));
  EXPECT_THAT(p.out, HasSubstr("lbf/8x8-2p-2f:16"));

  Result q = RunMtdata(absl::StrCat("sample ", out, " --quality medium"));
  EXPECT_NE(q.rc, 0);
  EXPECT_THAT(q.out, HasSubstr("unknown quality filter 'medium'"));

  // A corrupted chunk fails verification, naming the file.
  const std::string chunk = out + "/team_rewards/0";
  {
    std::fstream f(chunk, std::ios::in | std::ios::out | std::ios::binary);
    ASSERT_TRUE(f.good());
    f.seekp(9);
    f.put('\x01');
  }
  Result bad = RunMtdata(absl::StrCat("verify ", out));
  EXPECT_EQ(bad.rc, 1);
  EXPECT_THAT(bad.out, HasSubstr("DATA_LOSS"));
  EXPECT_THAT(bad.out, HasSubstr(chunk));
  Result bad_stats = RunMtdata(absl::StrCat("stats ", out));
  EXPECT_EQ(bad_stats.rc, 1);
}

// A collection killed at an arbitrary moment (SIGKILL) and rerun yields the
// same dataset as an uninterrupted one (whether the kill landed before the
// first commit, mid-rollout, or after the end).
TEST_F(CliTest, KilledCollectionRerunEqualsUninterrupted) {
  const std::string args =
      " --rollouts 12 --seed 4 --episodes-per-rollout 16 --reference-episodes "
      "8 --quiet";
  const std::string a = tmp_ + "/a", b = tmp_ + "/b";
  Result full =
      RunMtdata(absl::StrCat("collect lbf/10x10-3p-3f", args, " --out ", a));
  ASSERT_EQ(full.rc, 0) << full.out;
  const char* bin = std::getenv("MTMARL_BINARY_DIR");
  const std::string killed =
      absl::StrCat("timeout -s KILL 0.4 ", bin != nullptr ? bin : ".",
                   "/bin/mtdata collect lbf/10x10-3p-3f", args, " --out ", b,
                   " >/dev/null 2>&1");
  (void)std::system(killed.c_str());
  Result rerun =
      RunMtdata(absl::StrCat("collect lbf/10x10-3p-3f", args, " --out ", b));
  if (rerun.rc != 0) {
    // The kill came after the rename: the dataset is complete already.
    EXPECT_THAT(rerun.out, HasSubstr("already exists"));
  }
  auto ma = ReadManifest(a);
  auto mb = ReadManifest(b);
  ASSERT_TRUE(ma.ok()) << ma.status();
  ASSERT_TRUE(mb.ok()) << mb.status();
  EXPECT_EQ(ma->chunk_sha256, mb->chunk_sha256);
  EXPECT_EQ(ma->timesteps, mb->timesteps);
  EXPECT_FALSE(Exists(b + ".partial"));
  // No stray temp files in the finished dataset.
  Result tmpfiles = RunMtdata(absl::StrCat("verify ", b));
  EXPECT_EQ(tmpfiles.rc, 0) << tmpfiles.out;
  const std::string find =
      absl::StrCat("find ", b, " -name '*.tmp*' | grep -q .");
  EXPECT_NE(std::system(find.c_str()), 0) << "temp files left in " << b;
}

TEST_F(CliTest, BadInputExitsNonZeroAndWritesNothing) {
  const std::string out = tmp_ + "/x";
  Result unknown = RunMtdata(
      absl::StrCat("collect lbf/9x9-nope --rollouts 2 --seed 1 --out ", out));
  EXPECT_EQ(unknown.rc, 1);
  EXPECT_THAT(unknown.out, HasSubstr("lbf/9x9-nope"));
  EXPECT_FALSE(Exists(out));
  EXPECT_FALSE(Exists(out + ".partial"));

  Result zero = RunMtdata(
      absl::StrCat("collect lbf/8x8-2p-2f --rollouts 0 --seed 1 --out ", out));
  EXPECT_EQ(zero.rc, 1);
  EXPECT_THAT(zero.out, HasSubstr("rollouts"));
  EXPECT_FALSE(Exists(out));

  Result comp = RunMtdata(
      absl::StrCat("collect lbf/8x8-2p-2f --rollouts 1 --seed 1 --out ", out,
                   " --compressor lz4"));
  EXPECT_EQ(comp.rc, 1);
  EXPECT_THAT(comp.out, HasSubstr("unknown compressor"));
  EXPECT_FALSE(Exists(out));

  Result missing = RunMtdata(absl::StrCat("stats ", tmp_, "/nothing"));
  EXPECT_EQ(missing.rc, 1);
  EXPECT_THAT(missing.out, HasSubstr("does not exist"));

  Result foreign = RunMtdata(absl::StrCat("stats ", tmp_));
  EXPECT_EQ(foreign.rc, 1);
  EXPECT_THAT(foreign.out, HasSubstr("not an mtmarl dataset"));

  // Bad usage exits 2, mtdata's documented status (not CLI11's own codes).
  Result format = RunMtdata(absl::StrCat("stats ", tmp_, " --format xml"));
  EXPECT_EQ(format.rc, 2) << format.out;

  Result usage = RunMtdata("collect");
  EXPECT_EQ(usage.rc, 2) << usage.out;
  Result unknown_flag = RunMtdata("stats --no-such-flag");
  EXPECT_EQ(unknown_flag.rc, 2) << unknown_flag.out;
  Result help = RunMtdata("--help");
  EXPECT_EQ(help.rc, 0);
}

}  // namespace
}  // namespace mtmarl::data

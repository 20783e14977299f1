#include <algorithm>
#include <chrono>
#include <filesystem>
#include <set>
#include <string>
#include <thread>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "common/dir_archive.h"
#include "common/file_util.h"
#include "common/rng.h"
#include "common/status_macros.h"
#include "common/status_matchers.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"

namespace mtmarl {
namespace {

using ::mtmarl::testing::IsOk;
using ::mtmarl::testing::StatusIs;
using ::testing::HasSubstr;
using ::testing::Not;

absl::StatusOr<int> ParsePositive(int x) {
  if (x <= 0) return absl::InvalidArgumentError("x must be positive");
  return x;
}

absl::Status CheckTwice(int x, int* calls) {
  ++*calls;
  RETURN_IF_ERROR(ParsePositive(x).status());
  ++*calls;
  return absl::OkStatus();
}

absl::StatusOr<int> Doubled(int x) {
  ASSIGN_OR_RETURN(int value, ParsePositive(x));
  return 2 * value;
}

absl::StatusOr<int> AssignExisting(int x) {
  int value = -1;
  ASSIGN_OR_RETURN(value, ParsePositive(x));
  return value;
}

TEST(StatusMacrosTest, ReturnIfErrorStopsAtFirstError) {
  int calls = 0;
  EXPECT_THAT(CheckTwice(-1, &calls),
              StatusIs(absl::StatusCode::kInvalidArgument));
  EXPECT_EQ(calls, 1);
  calls = 0;
  EXPECT_THAT(CheckTwice(3, &calls), IsOk());
  EXPECT_EQ(calls, 2);
}

TEST(StatusMacrosTest, AssignOrReturnPropagatesErrorAndValue) {
  EXPECT_THAT(Doubled(-5), StatusIs(absl::StatusCode::kInvalidArgument,
                                    HasSubstr("positive")));
  ASSERT_OK_AND_ASSIGN(int value, Doubled(21));
  EXPECT_EQ(value, 42);
  EXPECT_THAT(AssignExisting(0), Not(IsOk()));
  EXPECT_EQ(*AssignExisting(7), 7);
}

TEST(StatusMatchersTest, MatchersRejectWrongCodeAndMessage) {
  const absl::Status not_found = absl::NotFoundError("no such task 'lbf/x'");
  EXPECT_THAT(not_found, Not(IsOk()));
  EXPECT_THAT(not_found, Not(StatusIs(absl::StatusCode::kInvalidArgument)));
  EXPECT_THAT(not_found,
              Not(StatusIs(absl::StatusCode::kNotFound, HasSubstr("rware"))));
  EXPECT_THAT(not_found,
              StatusIs(absl::StatusCode::kNotFound, HasSubstr("lbf/x")));
  EXPECT_THAT(absl::OkStatus(), Not(StatusIs(absl::StatusCode::kNotFound)));
}

TEST(StatusMacrosTest, AnnotateKeepsCode) {
  const absl::Status s =
      Annotate(absl::DataLossError("bad hash"), "reading chunk 3");
  EXPECT_THAT(
      s, StatusIs(absl::StatusCode::kDataLoss, "reading chunk 3: bad hash"));
  EXPECT_THAT(Annotate(absl::OkStatus(), "x"), IsOk());
}

TEST(RngTest, SameSeedSameStreamIsIdentical) {
  Rng a(42, 7), b(42, 7), c(42, 8), d(43, 7);
  bool differs_c = false, differs_d = false;
  for (int i = 0; i < 100; ++i) {
    const uint64_t x = a.Next();
    EXPECT_EQ(x, b.Next());
    differs_c |= x != c.Next();
    differs_d |= x != d.Next();
  }
  EXPECT_TRUE(differs_c);
  EXPECT_TRUE(differs_d);
}

TEST(RngTest, BelowCoversRangeUniformly) {
  Rng rng(1);
  int counts[6] = {0};
  constexpr int kDraws = 60000;
  for (int i = 0; i < kDraws; ++i) {
    const uint64_t v = rng.Below(6);
    ASSERT_LT(v, 6u);
    ++counts[v];
  }
  for (int c : counts) EXPECT_NEAR(c, kDraws / 6, 500);
  for (int i = 0; i < 1000; ++i) {
    const int64_t v = rng.UniformInt(-2, 2);
    EXPECT_GE(v, -2);
    EXPECT_LE(v, 2);
    const double u = rng.Uniform();
    EXPECT_GE(u, 0.0);
    EXPECT_LT(u, 1.0);
  }
}

TEST(RngTest, StateRoundTripsAndBadStateIsRejected) {
  Rng a(5);
  for (int i = 0; i < 10; ++i) a.Next();
  Rng b(999);
  ASSERT_OK(b.RestoreState(a.SerializeState()));
  EXPECT_EQ(a.Next(), b.Next());
  EXPECT_THAT(b.RestoreState("garbage"),
              StatusIs(absl::StatusCode::kInvalidArgument));
  EXPECT_THAT(b.RestoreState("xoshiro256ss:" + std::string(64, 'z')),
              StatusIs(absl::StatusCode::kInvalidArgument));
}

// The same contents pack to the same bytes whatever the files' times and
// creation order (a dataset's digest names its data), and unpack whole.
TEST(DirArchiveTest, PackIsDeterministicAndUnpacksWhole) {
  ASSERT_OK_AND_ASSIGN(std::string dir, MakeTempDir("mtmarl_common_test"));
  ASSERT_OK(MakeDirs(dir + "/a/sub"));
  ASSERT_OK(MakeDirs(dir + "/b/sub"));
  ASSERT_OK(WriteFileAtomic(dir + "/a/x", "one"));
  ASSERT_OK(WriteFileAtomic(dir + "/a/sub/y", "two"));
  ASSERT_OK(WriteFileAtomic(dir + "/b/sub/y", "two"));  // other order
  ASSERT_OK(WriteFileAtomic(dir + "/b/x", "one"));
  std::filesystem::last_write_time(
      dir + "/b/x",
      std::filesystem::file_time_type::clock::now() - std::chrono::hours(50));
  ASSERT_OK(PackDir(dir + "/a", dir + "/a.tar"));
  ASSERT_OK(PackDir(dir + "/b", dir + "/b.tar"));
  ASSERT_OK_AND_ASSIGN(std::string ta, ReadFile(dir + "/a.tar"));
  ASSERT_OK_AND_ASSIGN(std::string tb, ReadFile(dir + "/b.tar"));
  EXPECT_EQ(ta, tb);
  ASSERT_OK(WriteFileAtomic(dir + "/b/x", "One"));
  ASSERT_OK(PackDir(dir + "/b", dir + "/b.tar"));
  EXPECT_NE(ReadFile(dir + "/b.tar").value_or(""), ta);
  ASSERT_OK(UnpackTar(dir + "/a.tar", dir + "/c"));
  EXPECT_EQ(ReadFile(dir + "/c/x").value_or(""), "one");
  EXPECT_EQ(ReadFile(dir + "/c/sub/y").value_or(""), "two");
  EXPECT_THAT(UnpackTar(dir + "/missing.tar", dir + "/d"), Not(IsOk()));
  EXPECT_THAT(PackDir(dir + "/missing", dir + "/e.tar"),
              StatusIs(absl::StatusCode::kInternal, HasSubstr("tar")));
  ASSERT_OK(RemoveAll(dir));
}

TEST(FileUtilTest, AtomicWriteThenRead) {
  ASSERT_OK_AND_ASSIGN(std::string dir, MakeTempDir("mtmarl_common_test"));
  const std::string path = dir + "/a.txt";
  ASSERT_OK(WriteFileAtomic(path, "hello"));
  ASSERT_OK(WriteFileAtomic(path, "world"));
  ASSERT_OK_AND_ASSIGN(std::string text, ReadFile(path));
  EXPECT_EQ(text, "world");
  EXPECT_THAT(ReadFile(dir + "/missing"),
              StatusIs(absl::StatusCode::kNotFound));
  EXPECT_THAT(WriteFileAtomic(dir + "/no/such/dir/x", "y"), Not(IsOk()));
  ASSERT_OK(RemoveAll(dir));
}

std::vector<std::string> DirEntries(const std::string& dir) {
  std::vector<std::string> names;
  for (const auto& e : std::filesystem::directory_iterator(dir))
    names.push_back(e.path().filename().string());
  std::sort(names.begin(), names.end());
  return names;
}

// Both modes replace the file whole and leave no temp file; a relative path
// (no directory part) syncs the current directory.
TEST(FileUtilTest, AtomicWriteWithAndWithoutFsync) {
  ASSERT_OK_AND_ASSIGN(std::string dir, MakeTempDir("mtmarl_common_test"));
  AtomicWriteOptions no_fsync;
  no_fsync.fsync = false;
  EXPECT_TRUE(AtomicWriteOptions().fsync);  // the documented default
  ASSERT_OK(WriteFileAtomic(dir + "/a", "durable"));
  ASSERT_OK(WriteFileAtomic(dir + "/b", "atomic only", no_fsync));
  ASSERT_OK(WriteFileAtomic(dir + "/b", "again", no_fsync));
  EXPECT_EQ(ReadFile(dir + "/a").value_or(""), "durable");
  EXPECT_EQ(ReadFile(dir + "/b").value_or(""), "again");
  EXPECT_EQ(DirEntries(dir), (std::vector<std::string>{"a", "b"}));
  EXPECT_THAT(WriteFileAtomic(dir + "/none/x", "y", no_fsync),
              StatusIs(absl::StatusCode::kNotFound));

  const auto cwd = std::filesystem::current_path();
  std::filesystem::current_path(dir);
  absl::Status relative = WriteFileAtomic("c", "here");
  std::filesystem::current_path(cwd);
  ASSERT_OK(relative);
  EXPECT_EQ(ReadFile(dir + "/c").value_or(""), "here");
  ASSERT_OK(RemoveAll(dir));
}

// Threads of one process writing the same path each use their own temp file:
// every write succeeds and the result is one writer's contents, whole.
TEST(FileUtilTest, ConcurrentWritersOfOnePathDoNotCollide) {
  ASSERT_OK_AND_ASSIGN(std::string dir, MakeTempDir("mtmarl_common_test"));
  const std::string path = dir + "/shared";
  constexpr int kThreads = 8, kWrites = 50;
  std::vector<absl::Status> status(kThreads);
  std::vector<std::thread> threads;
  for (int t = 0; t < kThreads; ++t) {
    threads.emplace_back([&, t] {
      AtomicWriteOptions no_fsync;
      no_fsync.fsync = false;
      const std::string body(4096, static_cast<char>('a' + t));
      for (int i = 0; i < kWrites && status[t].ok(); ++i)
        status[t] = WriteFileAtomic(path, body, no_fsync);
    });
  }
  for (auto& th : threads) th.join();
  for (int t = 0; t < kThreads; ++t) EXPECT_OK(status[t]) << t;
  ASSERT_OK_AND_ASSIGN(std::string text, ReadFile(path));
  ASSERT_EQ(text.size(), 4096u);
  EXPECT_EQ(text, std::string(4096, text[0]));
  EXPECT_EQ(DirEntries(dir), (std::vector<std::string>{"shared"}));
  ASSERT_OK(RemoveAll(dir));
}

}  // namespace
}  // namespace mtmarl

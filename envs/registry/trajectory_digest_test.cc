// Every registered task's fixed trajectory (envs/registry/trajectory_digest.h)
// still has the digests stored in
// envs/registry/testdata/trajectory_digests.txt. A change to any env's
// dynamics, observations, masks or rewards fails here; docs/envs.md "Trajectory
// digests" says how to update the file (in the same commit as the change, with
// the reason).
#include "envs/registry/trajectory_digest.h"

#include <cstdlib>
#include <fstream>
#include <set>
#include <sstream>

#include "absl/strings/str_format.h"
#include "common/status_matchers.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"

namespace mtmarl::envs {
namespace {

using ::mtmarl::testing::StatusIs;
using ::testing::HasSubstr;

constexpr char kStored[] = "envs/registry/testdata/trajectory_digests.txt";

std::string SourceRoot() {
  // ctest sets MTMARL_SOURCE_DIR; run by hand, fall back to this file's
  // location (<root>/envs/registry/trajectory_digest_test.cc).
  if (const char* root = std::getenv("MTMARL_SOURCE_DIR")) return root;
  std::string root = __FILE__;
  return root.substr(0, root.rfind("/envs/registry/"));
}

std::map<std::string, TaskDigest> Stored() {
  std::ifstream f(SourceRoot() + "/" + kStored);
  EXPECT_TRUE(f.good()) << kStored << " not found under " << SourceRoot();
  std::stringstream text;
  text << f.rdbuf();
  absl::StatusOr<std::map<std::string, TaskDigest>> parsed =
      ParseDigests(text.str());
  EXPECT_TRUE(parsed.ok()) << kStored << ": " << parsed.status();
  return parsed.ok() ? *parsed : std::map<std::string, TaskDigest>();
}

TEST(TrajectoryDigestTest, EveryTaskMatchesTheStoredDigests) {
  const std::map<std::string, TaskDigest> stored = Stored();
  ASSERT_FALSE(AllTasks().empty()) << "no task is registered";
  std::string changed;
  for (const Task& t : AllTasks()) {
    // The 1-thread, non-persistent VecEnv only: its agreement with 2 threads
    // and buffers_persist is vec_env_test's and conformance_test's (and
    // env_bench --digest's) to check; this keeps the test at a few seconds.
    const TaskDigest now = ComputeTaskDigest(t, /*variants=*/false);
    auto it = stored.find(t.name);
    if (it == stored.end()) {
      ADD_FAILURE() << t.name << " has no stored digest; add its line:\n"
                    << DigestLine(t.name, now);
      continue;
    }
    if (it->second.raw != now.raw || it->second.vec != now.vec) {
      changed += absl::StrFormat("  stored %s\n  now    %s\n",
                                 DigestLine(t.name, it->second),
                                 DigestLine(t.name, now));
    }
  }
  EXPECT_TRUE(changed.empty())
      << "trajectories changed (raw = one Env, vec = VecEnv batch):\n"
      << changed << "If the change is intended, update " << kStored
      << " with `bin/env_bench --digest --all > " << kStored
      << "` in the same commit and say why in its message (docs/envs.md "
         "\"Trajectory digests\").";
  // No stale line: each stored task is registered, unless its whole family
  // is not built.
  for (const auto& [name, d] : stored) {
    if (FindTask(name).ok()) continue;
    const std::string family = name.substr(0, name.find('/'));
    EXPECT_TRUE(TasksOf(family).empty())
        << kStored << " has " << name << ", which is not registered";
  }
}

TEST(TrajectoryDigestTest, StoredDigestsAreConsistentAcrossVecEnvVariants) {
  for (const auto& [name, d] : Stored())
    EXPECT_TRUE(d.consistent) << name << " is stored with a MISMATCH";
}

TEST(TrajectoryDigestTest, DigestsAreDeterministicAndSeeTheTrajectory) {
  ASSERT_FALSE(AllTasks().empty()) << "no task is registered";
  const Task& t = AllTasks().front();
  EXPECT_EQ(DigestRaw(t, 50), DigestRaw(t, 50));
  EXPECT_NE(DigestRaw(t, 50), DigestRaw(t, 51));
  EXPECT_EQ(DigestVec(t, 2, 1, false, 20), DigestVec(t, 2, 2, true, 20));
  EXPECT_NE(DigestVec(t, 2, 1, false, 20), DigestVec(t, 2, 1, false, 21));
}

TEST(TrajectoryDigestTest, ParseRoundTripsAndRejectsBadLines) {
  TaskDigest a{0x0123456789abcdefull, 0xfedcba9876543210ull, true};
  TaskDigest b{1, 2, false};
  const std::string text = DigestHeaderLine() + "\n# note\n" +
                           DigestLine("lbf/x", a) + "\n\n" +
                           DigestLine("lbf/y", b) + "\n";
  ASSERT_OK_AND_ASSIGN(auto parsed, ParseDigests(text));
  ASSERT_EQ(parsed.size(), 2u);
  EXPECT_EQ(parsed["lbf/x"].raw, a.raw);
  EXPECT_EQ(parsed["lbf/x"].vec, a.vec);
  EXPECT_TRUE(parsed["lbf/x"].consistent);
  EXPECT_FALSE(parsed["lbf/y"].consistent);
  EXPECT_THAT(
      ParseDigests("lbf/x 12 34\n"),
      StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("line 1")));
  EXPECT_THAT(
      ParseDigests(DigestLine("lbf/x", a) + "\n" + DigestLine("lbf/x", a)),
      StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("appears twice")));
}

}  // namespace
}  // namespace mtmarl::envs

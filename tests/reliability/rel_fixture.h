// File: tests/reliability/rel_fixture.h
//
// Base fixture for the reliability suites that run one coordinator (include
// from *_test.cc only): a temp root that is also $HOME (so mtctl's per-user
// files stay inside it) and is removed when the test passed, and mtcoord on
// root/coord with FastCoordFlags(). A subclass stops its own workers in its
// TearDown first, then calls CoordinatorTest::TearDown(). Not thread-safe.
#ifndef MTMARL_TESTS_RELIABILITY_REL_FIXTURE_H_
#define MTMARL_TESTS_RELIABILITY_REL_FIXTURE_H_

#include <signal.h>

#include <string>

#include "common/file_util.h"
#include "gtest/gtest.h"
#include "tests/reliability/rel_util.h"

namespace mtmarl::rel {

class CoordinatorTest : public ::testing::Test {
 protected:
  // root_ = a fresh temp dir named after `prefix`, also $HOME
  // (e2e::MakeIsolatedHome).
  void MakeRoot(const std::string& prefix) {
    root_ = e2e::MakeIsolatedHome(prefix);
    ASSERT_FALSE(root_.empty()) << "no temp dir for " << prefix;
  }
  // mtcoord on root_/coord, 127.0.0.1, log root_/coord.log; sets addr_.
  void StartCoordinator() {
    addr_ = StartCoord(&coord_, root_ + "/coord", "127.0.0.1:0",
                       root_ + "/coord.log", FastCoordFlags());
    ASSERT_FALSE(addr_.empty()) << Tail(root_ + "/coord.log");
  }
  // Stops the coordinator cleanly (exit 0) and checks its index with
  // `mtcoord check` (PRAGMA quick_check).
  void StopCoordinatorAndCheck() {
    coord_.Signal(SIGTERM);
    ASSERT_EQ(coord_.Wait(20), 0);
    e2e::RunResult check = e2e::RunProgram(
        {e2e::Bin("mtcoord"), "check", "--data-dir", root_ + "/coord"});
    EXPECT_EQ(check.exit_code, 0) << check.out << check.err;
  }
  void TearDown() override {
    coord_.Signal(SIGTERM);
    coord_.Wait(10);
    if (!HasFailure() && !root_.empty()) (void)RemoveAll(root_);
  }

  std::string root_, addr_;
  Child coord_;
};

}  // namespace mtmarl::rel

#endif  // MTMARL_TESTS_RELIABILITY_REL_FIXTURE_H_

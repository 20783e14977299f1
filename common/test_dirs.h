// File: common/test_dirs.h
//
// Where a test finds the checkout: mtmarl_cc_test runs every test with
// MTMARL_SOURCE_DIR (and MTMARL_BINARY_DIR) in its environment. Test-only
// (library mtmarl_testing); stateless and thread-safe.
#ifndef MTMARL_COMMON_TEST_DIRS_H_
#define MTMARL_COMMON_TEST_DIRS_H_

#include <cstdlib>
#include <string>

namespace mtmarl::testing {

// The repository root ($MTMARL_SOURCE_DIR), or "." when run by hand from it.
inline std::string SourceDir() {
  const char* dir = std::getenv("MTMARL_SOURCE_DIR");
  return dir != nullptr ? dir : ".";
}

}  // namespace mtmarl::testing

#endif  // MTMARL_COMMON_TEST_DIRS_H_

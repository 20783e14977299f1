// File: common/status_matchers.h
//
// GoogleMock matchers for absl::Status and absl::StatusOr<T> (Debian's Abseil
// has no absl_testing::IsOk / StatusIs). Test-only: link mtmarl_testing.
//
//   EXPECT_THAT(Load(path), IsOk());
//   EXPECT_THAT(Load(bad), StatusIs(absl::StatusCode::kNotFound,
//   HasSubstr("x"))); ASSERT_OK_AND_ASSIGN(auto env, MakeEnv("lbf/8x8-2p-2f"));
#ifndef MTMARL_COMMON_STATUS_MATCHERS_H_
#define MTMARL_COMMON_STATUS_MATCHERS_H_

#include <ostream>
#include <string>
#include <utility>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"

namespace mtmarl::testing {
namespace internal {

inline const absl::Status& GetStatus(const absl::Status& status) {
  return status;
}
template <typename T>
const absl::Status& GetStatus(const absl::StatusOr<T>& status_or) {
  return status_or.status();
}

}  // namespace internal

MATCHER(IsOk, negation ? "is not OK" : "is OK") {
  const absl::Status& status = internal::GetStatus(arg);
  if (!status.ok()) *result_listener << "status is " << status;
  return status.ok();
}

MATCHER_P(StatusIs, code,
          std::string(negation ? "does not have" : "has") + " code " +
              absl::StatusCodeToString(code)) {
  const absl::Status& status = internal::GetStatus(arg);
  *result_listener << "status is " << status;
  return status.code() == code;
}

MATCHER_P2(StatusIs, code, message_matcher,
           std::string(negation ? "does not have" : "has") + " code " +
               absl::StatusCodeToString(code) + " and a matching message") {
  const absl::Status& status = internal::GetStatus(arg);
  *result_listener << "status is " << status;
  return status.code() == code &&
         ::testing::ExplainMatchResult(
             message_matcher, std::string(status.message()), result_listener);
}

}  // namespace mtmarl::testing

#define MTMARL_TEST_CONCAT_INNER_(a, b) a##b
#define MTMARL_TEST_CONCAT_(a, b) MTMARL_TEST_CONCAT_INNER_(a, b)

// Asserts that `rexpr` (a StatusOr) is OK and moves its value into `lhs`.
#define ASSERT_OK_AND_ASSIGN(lhs, rexpr) \
  MTMARL_ASSERT_OK_AND_ASSIGN_IMPL_(     \
      MTMARL_TEST_CONCAT_(mtmarl_test_statusor_, __LINE__), lhs, rexpr)
#define MTMARL_ASSERT_OK_AND_ASSIGN_IMPL_(statusor, lhs, rexpr) \
  auto statusor = (rexpr);                                      \
  ASSERT_TRUE(statusor.ok()) << statusor.status();              \
  lhs = std::move(statusor).value()

#define ASSERT_OK(expr) ASSERT_THAT((expr), ::mtmarl::testing::IsOk())
#define EXPECT_OK(expr) EXPECT_THAT((expr), ::mtmarl::testing::IsOk())

#endif  // MTMARL_COMMON_STATUS_MATCHERS_H_

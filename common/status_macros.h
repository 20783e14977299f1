// File: common/status_macros.h
//
// RETURN_IF_ERROR and ASSIGN_OR_RETURN for absl::Status / absl::StatusOr.
// Debian 12's Abseil (20220623) ships neither ABSL_RETURN_IF_ERROR nor
// ABSL_ASSIGN_OR_RETURN, so the project keeps its own, in this one home.
//
//   absl::Status Load(const std::string& path) {
//     RETURN_IF_ERROR(CheckExists(path));
//     ASSIGN_OR_RETURN(std::string text, ReadFile(path));
//     ...
//   }
#ifndef MTMARL_COMMON_STATUS_MACROS_H_
#define MTMARL_COMMON_STATUS_MACROS_H_

#include <utility>

#include "absl/status/status.h"
#include "absl/status/statusor.h"

#define MTMARL_STATUS_CONCAT_INNER_(a, b) a##b
#define MTMARL_STATUS_CONCAT_(a, b) MTMARL_STATUS_CONCAT_INNER_(a, b)

// Evaluates `expr` (an absl::Status) and returns it from the enclosing
// function if it is not OK.
#define RETURN_IF_ERROR(expr)                        \
  do {                                               \
    ::absl::Status mtmarl_status_ = (expr);          \
    if (!mtmarl_status_.ok()) return mtmarl_status_; \
  } while (0)

// Evaluates `rexpr` (an absl::StatusOr<T>); on error returns its status from
// the enclosing function, otherwise moves the value into `lhs`, which may be a
// declaration (`ASSIGN_OR_RETURN(auto x, F())`) or an existing variable.
#define ASSIGN_OR_RETURN(lhs, rexpr) \
  MTMARL_ASSIGN_OR_RETURN_IMPL_(     \
      MTMARL_STATUS_CONCAT_(mtmarl_statusor_, __LINE__), lhs, rexpr)

#define MTMARL_ASSIGN_OR_RETURN_IMPL_(statusor, lhs, rexpr) \
  auto statusor = (rexpr);                                  \
  if (!statusor.ok()) return std::move(statusor).status();  \
  lhs = std::move(statusor).value()

namespace mtmarl {

// Prepends context to a non-OK status, keeping its code:
//   return Annotate(status, "reading dataset 'x'");  ->  "reading dataset 'x':
//   <msg>"
absl::Status Annotate(const absl::Status& status, absl::string_view context);

}  // namespace mtmarl

#endif  // MTMARL_COMMON_STATUS_MACROS_H_

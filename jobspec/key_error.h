// File: jobspec/key_error.h
//
// The error type of the job vocabulary: INVALID_ARGUMENT "path: message",
// where `path` is the key as a sweep file writes it ("model.embed_dim",
// "train.lr", "ablations.task_sampling"). The path also travels as a status
// payload, so the sweep-file parser can point at the line and column where
// the cell set that key. Stateless; thread-safe.
#ifndef MTMARL_JOBSPEC_KEY_ERROR_H_
#define MTMARL_JOBSPEC_KEY_ERROR_H_

#include <string>

#include "absl/status/status.h"
#include "absl/strings/string_view.h"

namespace mtmarl::jobspec {

absl::Status KeyError(absl::string_view path, absl::string_view message);
// The key path of a KeyError; empty for any other status.
std::string KeyErrorPath(const absl::Status& status);

}  // namespace mtmarl::jobspec

#endif  // MTMARL_JOBSPEC_KEY_ERROR_H_

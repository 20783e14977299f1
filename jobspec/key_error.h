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
#include <vector>

#include "absl/status/status.h"
#include "absl/strings/string_view.h"
#include "nlohmann/json.hpp"

namespace mtmarl::jobspec {

absl::Status KeyError(absl::string_view path, absl::string_view message);
// The key path of a KeyError; empty for any other status.
std::string KeyErrorPath(const absl::Status& status);

// `section` (a path such as "train"; "" for the top level) must be a JSON
// object whose keys are all in `known` (or `also_known`, keys read by other
// parsers, not listed in the message). The error names the first unknown
// key's path and lists `known`.
absl::Status CheckKnownKeys(const nlohmann::json& section,
                            absl::string_view path,
                            const std::vector<std::string>& known,
                            const std::vector<std::string>& also_known = {});

}  // namespace mtmarl::jobspec

#endif  // MTMARL_JOBSPEC_KEY_ERROR_H_

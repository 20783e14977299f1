// File: common/file_util.h
//
// Small filesystem helpers shared by every component. All writes are atomic:
// data goes to a temporary file in the same directory, is fsync'ed, then
// renamed over the target, so readers never see a partial file.
#ifndef MTMARL_COMMON_FILE_UTIL_H_
#define MTMARL_COMMON_FILE_UTIL_H_

#include <string>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"

namespace mtmarl {

// Reads a whole file. NOT_FOUND if it does not exist.
absl::StatusOr<std::string> ReadFile(const std::string& path);

// Writes `contents` to `path` atomically (temp file + fsync + rename).
absl::Status WriteFileAtomic(const std::string& path,
                             absl::string_view contents);

// Creates a directory and its parents (like mkdir -p).
absl::Status MakeDirs(const std::string& path);

// Creates a fresh, empty temporary directory under $TMPDIR (or /tmp).
absl::StatusOr<std::string> MakeTempDir(absl::string_view prefix);

// Removes a file or a directory tree; OK if it does not exist.
absl::Status RemoveAll(const std::string& path);

}  // namespace mtmarl

#endif  // MTMARL_COMMON_FILE_UTIL_H_

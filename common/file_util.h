// File: common/file_util.h
//
// Small filesystem helpers shared by every component. Stateless and
// thread-safe. Every file write is atomic: the data go to a temporary file in
// the same directory (a name unique to the process and call), which is then
// renamed over the target, so a reader sees the old file or the new one, never
// a part. By default it is also durable (AtomicWriteOptions).
#ifndef MTMARL_COMMON_FILE_UTIL_H_
#define MTMARL_COMMON_FILE_UTIL_H_

#include <string>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"

namespace mtmarl {

// Reads a whole file. NOT_FOUND if it does not exist.
absl::StatusOr<std::string> ReadFile(const std::string& path);

struct AtomicWriteOptions {
  // true (default): fsync the temporary file before the rename and the
  // directory after it, so once WriteFileAtomic returns the new contents
  // survive a crash or power loss. false: atomic only (no fsync); for callers
  // that write many files and make them durable together later (the Zarr
  // chunks of a dataset, synced with data::SyncFilesystem at each commit).
  bool fsync = true;
};

// Writes `contents` to `path` atomically (temp file, rename), durably unless
// options.fsync is false. On an error the target is unchanged and the temp
// file removed, except when only the directory fsync fails: then the new
// contents are in place but may not survive a crash.
absl::Status WriteFileAtomic(const std::string& path,
                             absl::string_view contents,
                             const AtomicWriteOptions& options = {});

// The second half of WriteFileAtomic, for writers that stream into their own
// temporary file `tmp` (closed, in the directory of `path`): with
// options.fsync, fsyncs `tmp`, renames it over `path` and fsyncs the
// directory. On error `tmp` is removed and `path` is left as it was.
absl::Status PublishFileAtomic(const std::string& tmp, const std::string& path,
                               const AtomicWriteOptions& options = {});

// Creates a directory and its parents (like mkdir -p).
absl::Status MakeDirs(const std::string& path);

// Creates a fresh, empty temporary directory under $TMPDIR (or /tmp).
absl::StatusOr<std::string> MakeTempDir(absl::string_view prefix);

// Removes a file or a directory tree; OK if it does not exist.
absl::Status RemoveAll(const std::string& path);

}  // namespace mtmarl

#endif  // MTMARL_COMMON_FILE_UTIL_H_

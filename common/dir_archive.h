// File: common/dir_archive.h
//
// A directory as one file: a deterministic tar (sorted names, zero mtimes
// and owners, GNU format), so the same directory always has the same bytes
// and therefore the same artifact digest. The worker packs the datasets it
// collects with it and `mtctl submit` the datasets a sweep imports; both
// unpack with UnpackTar. Runs the system `tar` (RunCommand). Free
// functions; thread-safe (each call uses its own files).
#ifndef MTMARL_COMMON_DIR_ARCHIVE_H_
#define MTMARL_COMMON_DIR_ARCHIVE_H_

#include <string>
#include <vector>

#include "absl/status/status.h"

namespace mtmarl {

// Packs `dir` (its contents, not the directory itself) into `tar_path`.
absl::Status PackDir(const std::string& dir, const std::string& tar_path);
// Unpacks `tar_path` into the new directory `dir` (extracted beside it, then
// renamed into place: a concurrent unpack of the same tar is harmless).
absl::Status UnpackTar(const std::string& tar_path, const std::string& dir);

// Runs argv (argv[0] looked up in PATH), waits; error with the output tail
// when it exits non-zero.
absl::Status RunCommand(const std::vector<std::string>& argv);

}  // namespace mtmarl

#endif  // MTMARL_COMMON_DIR_ARCHIVE_H_

// File: common/provenance.h
//
// Which code produced an artifact or a figure: the git commit of the source
// tree this binary was built from (and whether that tree had uncommitted
// changes), the build type, the compiler and the versions of the libraries
// the program links, plus the host and hardware threads it runs on. Every
// program prints it with --version; dataset manifests, checkpoints and result
// rows record it (docs/architecture.md "Provenance").
//
// The commit and dirty flag are taken when the build runs (the generated
// build_info.cc is rewritten only when they change, so an unchanged tree
// relinks nothing), not when CMake configures: a commit made after
// configuring is still the one reported. Outside a git checkout the commit is
// "unknown".
//
// Torch-free and gRPC-free: a program that links LibTorch, gRPC, protobuf or
// SQLite adds their versions with AddLibraryVersion() at start (the headers
// that know them are not this library's). Thread-safe.
#ifndef MTMARL_COMMON_PROVENANCE_H_
#define MTMARL_COMMON_PROVENANCE_H_

#include <map>
#include <string>

#include "nlohmann/json.hpp"

namespace mtmarl {

struct Provenance {
  std::string commit;      // 40 hex digits, or "unknown"
  bool dirty = false;      // uncommitted changes to tracked files
  std::string build_type;  // CMAKE_BUILD_TYPE, e.g. "Release"
  std::string compiler;    // e.g. "GNU 12.2.0"
  std::map<std::string, std::string> libraries;  // name -> version
  std::string host;                              // gethostname()
  int threads = 0;                               // hardware threads

  // "0123456789ab" (12 digits) plus "-dirty" when dirty.
  std::string ShortCommit() const;
  nlohmann::json ToJson() const;
  // Reads ToJson()'s form; missing fields stay empty (old records).
  static Provenance FromJson(const nlohmann::json& j);
  // One line per field, for --version:
  //   commit 0123…cdef (dirty)
  //   build Release, GNU 12.2.0
  //   libraries: abseil 20220623, LibTorch 1.13.0, …
  //   host vm-1, 2 hardware threads
  std::string ToText() const;
};

// This binary's provenance (with the libraries added so far).
Provenance BuildProvenance();

// Records the version of a library this program links (e.g. "LibTorch",
// TORCH_VERSION). A later call for the same name replaces it.
void AddLibraryVersion(const std::string& name, const std::string& version);

// The text --version prints: "<program> (mtmarl)\n" + ToText(), without
// the last newline (CLI11 prints one).
std::string VersionText(const std::string& program);

}  // namespace mtmarl

#endif  // MTMARL_COMMON_PROVENANCE_H_

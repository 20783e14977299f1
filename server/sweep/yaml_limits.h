// File: server/sweep/yaml_limits.h
//
// Bounds on a YAML document, checked on the parser's event stream before any
// node tree is built. A sweep file is small, but YAML aliases let a 1 KB file
// name billions of nodes ("billion laughs"): each alias of a nested anchor
// repeats everything under it, and any code that walks the tree (conversion to
// JSON, key checks) pays for every repetition. The check counts the nodes the
// document denotes with every alias expanded, the nesting depth and the
// scalar lengths, and stops at the first limit crossed, so its cost is bounded
// by the input size, not by what the aliases expand to. See
// docs/sweep-file.md "Limits".
//
// Pure functions; thread-safe.
#ifndef MTMARL_SERVER_SWEEP_YAML_LIMITS_H_
#define MTMARL_SERVER_SWEEP_YAML_LIMITS_H_

#include <cstdint>
#include <optional>
#include <string>

#include "absl/status/status.h"

namespace mtmarl::sweep {

struct YamlLimits {
  // Input bytes (the coordinator's Submit limit is the same).
  int64_t max_bytes = 1 << 20;
  // Nodes (scalars, sequences, mappings) with every alias expanded.
  int64_t max_expanded_nodes = 200000;
  // Alias references in the text.
  int64_t max_aliases = 1000;
  // Nesting of sequences and mappings (a sweep file needs fewer than 10).
  int max_depth = 64;
  // Characters of one scalar (a key or a value).
  int64_t max_scalar_bytes = 4096;
};

// Where a limit is crossed (1-based line and column) and which.
struct YamlLimitProblem {
  int line = 0;
  int column = 0;
  std::string message;
};

// The first problem of `text` (not UTF-8, a NUL byte, a limit crossed), or
// nullopt. A YAML syntax error is not a problem here: the parser proper
// reports it with its own position.
std::optional<YamlLimitProblem> FindYamlLimitProblem(
    const std::string& text, const YamlLimits& limits = {});

// OK when `text` is valid UTF-8 without NUL bytes and within `limits`;
// otherwise INVALID_ARGUMENT "FILE:LINE:COL: ..." naming the first limit
// crossed, its value and where (FindYamlLimitProblem, formatted).
absl::Status CheckYamlLimits(const std::string& text,
                             const std::string& file_name,
                             const YamlLimits& limits = {});

}  // namespace mtmarl::sweep

#endif  // MTMARL_SERVER_SWEEP_YAML_LIMITS_H_

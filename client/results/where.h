// File: client/results/where.h
//
// The `--where` filter language of `mtctl results` / `mtctl jobs`:
//
//   algo == oryx and (param.train.lr < 1e-3 or seed in (0, 2)) and not task ~
//   17x17
//
// Comparisons: ==  =  !=  <  <=  >  >=  ~ (substring)  in (v, ...)  not in
// (...). Combinators: and / or / not (also && || !), parentheses. Values are
// numbers, 'quoted' or "quoted" strings, or bare words (oryx, 8x8-2p-2f). Two
// numbers compare numerically, anything else as text. A field missing from a
// record makes its comparison false (`!=` and `not in` true). A parsed
// WhereExpr is immutable and thread-safe.
#ifndef MTMARL_CLIENT_RESULTS_WHERE_H_
#define MTMARL_CLIENT_RESULTS_WHERE_H_

#include <functional>
#include <memory>
#include <optional>
#include <set>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "nlohmann/json.hpp"

namespace mtmarl::ctl {

// Looks a field up in one record; nullopt when absent.
using FieldLookup =
    std::function<std::optional<nlohmann::json>(const std::string&)>;

class WhereExpr {
 public:
  // Parses `text`; INVALID_ARGUMENT names the offending column and token.
  // An empty text matches everything.
  static absl::StatusOr<WhereExpr> Parse(const std::string& text);

  bool Matches(const FieldLookup& lookup) const;
  // Every field name the expression mentions.
  std::set<std::string> Fields() const;
  // INVALID_ARGUMENT naming the first field not in `known` (with a
  // suggestion when one is close).
  absl::Status CheckFields(const std::set<std::string>& known) const;

  struct Node;

 private:
  std::shared_ptr<const Node> root_;
};

// Closest string to `word` in `candidates` by edit distance (empty if none is
// within a third of the word's length + 1). Used for "did you mean".
std::string ClosestMatch(const std::string& word,
                         const std::vector<std::string>& candidates);

}  // namespace mtmarl::ctl

#endif  // MTMARL_CLIENT_RESULTS_WHERE_H_

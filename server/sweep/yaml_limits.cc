#include "server/sweep/yaml_limits.h"

#include <sstream>
#include <unordered_map>
#include <vector>

#include "absl/strings/str_cat.h"
#include "yaml-cpp/eventhandler.h"
#include "yaml-cpp/yaml.h"

namespace mtmarl::sweep {
namespace {

// Thrown by the event handler to stop the parser at the first limit crossed.
struct LimitCrossed {
  YAML::Mark mark;
  std::string message;
};

// Counts what the document denotes. Each event adds the nodes it stands for
// to the open collection and to the running total: 1 for a scalar or a
// collection, the anchor's whole expanded size for an alias.
class LimitCounter : public YAML::EventHandler {
 public:
  explicit LimitCounter(const YamlLimits& limits) : limits_(limits) {}

  void OnDocumentStart(const YAML::Mark&) override {}
  void OnDocumentEnd() override {}
  void OnNull(const YAML::Mark& mark, YAML::anchor_t anchor) override {
    Leaf(mark, anchor, 1);
  }
  void OnAlias(const YAML::Mark& mark, YAML::anchor_t anchor) override {
    if (++aliases_ > limits_.max_aliases) {
      throw LimitCrossed{mark, absl::StrCat("more than ", limits_.max_aliases,
                                            " alias references (*name)")};
    }
    auto it = anchor_sizes_.find(anchor);
    Leaf(mark, 0, it == anchor_sizes_.end() ? 1 : it->second);
  }
  void OnScalar(const YAML::Mark& mark, const std::string&,
                YAML::anchor_t anchor, const std::string& value) override {
    if (static_cast<int64_t>(value.size()) > limits_.max_scalar_bytes) {
      throw LimitCrossed{
          mark, absl::StrCat("a scalar of ", value.size(),
                             " bytes; the limit is ", limits_.max_scalar_bytes,
                             " (names, tasks and values are short)")};
    }
    Leaf(mark, anchor, 1);
  }
  void OnSequenceStart(const YAML::Mark& mark, const std::string&,
                       YAML::anchor_t anchor,
                       YAML::EmitterStyle::value) override {
    Open(mark, anchor);
  }
  void OnSequenceEnd() override { Close(); }
  void OnMapStart(const YAML::Mark& mark, const std::string&,
                  YAML::anchor_t anchor, YAML::EmitterStyle::value) override {
    Open(mark, anchor);
  }
  void OnMapEnd() override { Close(); }

 private:
  struct Open_ {
    int64_t size;
    YAML::anchor_t anchor;
  };

  void Add(const YAML::Mark& mark, int64_t nodes) {
    total_ += nodes;
    if (total_ > limits_.max_expanded_nodes) {
      throw LimitCrossed{
          mark, absl::StrCat("the document expands to more than ",
                             limits_.max_expanded_nodes,
                             " nodes (aliases count once per use); a sweep "
                             "file needs a few hundred")};
    }
    if (!open_.empty()) open_.back().size += nodes;
  }
  void Leaf(const YAML::Mark& mark, YAML::anchor_t anchor, int64_t nodes) {
    Add(mark, nodes);
    if (anchor != YAML::NullAnchor) anchor_sizes_[anchor] = nodes;
  }
  void Open(const YAML::Mark& mark, YAML::anchor_t anchor) {
    if (static_cast<int>(open_.size()) >= limits_.max_depth) {
      throw LimitCrossed{
          mark, absl::StrCat("sequences and mappings nested more than ",
                             limits_.max_depth, " deep")};
    }
    Add(mark, 1);
    open_.push_back({1, anchor});
  }
  void Close() {
    if (open_.empty()) return;
    const Open_ done = open_.back();
    open_.pop_back();
    if (done.anchor != YAML::NullAnchor) anchor_sizes_[done.anchor] = done.size;
    // The parent already counted the collection's own node; add its children.
    if (!open_.empty()) open_.back().size += done.size - 1;
  }

  const YamlLimits& limits_;
  std::vector<Open_> open_;
  std::unordered_map<YAML::anchor_t, int64_t> anchor_sizes_;
  int64_t total_ = 0;
  int64_t aliases_ = 0;
};

// The first byte that is not UTF-8 text (or is NUL), with its position.
std::optional<YamlLimitProblem> FindNonUtf8(const std::string& text) {
  int line = 1, col = 1;
  const auto* s = reinterpret_cast<const unsigned char*>(text.data());
  const size_t n = text.size();
  for (size_t i = 0; i < n;) {
    const unsigned char c = s[i];
    size_t len = 0;
    uint32_t min = 0, cp = 0;
    if (c == 0) {
      return YamlLimitProblem{
          line, col,
          absl::StrCat("a NUL byte at offset ", i,
                       "; a sweep file is UTF-8 text (is this a binary or "
                       "UTF-16 file?)")};
    } else if (c < 0x80) {
      len = 1;
    } else if ((c & 0xE0) == 0xC0) {
      len = 2, min = 0x80, cp = c & 0x1F;
    } else if ((c & 0xF0) == 0xE0) {
      len = 3, min = 0x800, cp = c & 0x0F;
    } else if ((c & 0xF8) == 0xF0) {
      len = 4, min = 0x10000, cp = c & 0x07;
    }
    bool ok = len > 0 && i + len <= n;
    for (size_t k = 1; ok && k < len; ++k) {
      ok = (s[i + k] & 0xC0) == 0x80;
      cp = (cp << 6) | (s[i + k] & 0x3F);
    }
    if (ok && len > 1)
      ok = cp >= min && cp <= 0x10FFFF && !(cp >= 0xD800 && cp <= 0xDFFF);
    if (!ok) {
      return YamlLimitProblem{
          line, col,
          absl::StrCat("byte 0x", absl::Hex(c), " at offset ", i,
                       " is not valid UTF-8; save the sweep file as UTF-8 "
                       "text")};
    }
    if (c == '\n') {
      ++line;
      col = 1;
    } else {
      ++col;
    }
    i += len;
  }
  return std::nullopt;
}

}  // namespace

std::optional<YamlLimitProblem> FindYamlLimitProblem(const std::string& text,
                                                     const YamlLimits& limits) {
  if (static_cast<int64_t>(text.size()) > limits.max_bytes) {
    return YamlLimitProblem{
        1, 1,
        absl::StrCat("the file is ", text.size(), " bytes; the limit is ",
                     limits.max_bytes)};
  }
  if (auto bad = FindNonUtf8(text)) return bad;
  std::istringstream in(text);
  LimitCounter counter(limits);
  try {
    YAML::Parser parser(in);
    while (parser.HandleNextDocument(counter)) {
    }
  } catch (const LimitCrossed& e) {
    return YamlLimitProblem{e.mark.line + 1, e.mark.column + 1, e.message};
  } catch (const YAML::Exception&) {
    // Syntax errors are the parser's to report, with its own position.
  }
  return std::nullopt;
}

absl::Status CheckYamlLimits(const std::string& text,
                             const std::string& file_name,
                             const YamlLimits& limits) {
  auto problem = FindYamlLimitProblem(text, limits);
  if (!problem) return absl::OkStatus();
  return absl::InvalidArgumentError(
      absl::StrCat(file_name.empty() ? "<sweep>" : file_name, ":",
                   problem->line, ":", problem->column, ": ", problem->message,
                   " (docs/sweep-file.md, Limits)"));
}

}  // namespace mtmarl::sweep

#include <algorithm>
#include <string>
#include <utility>
#include <vector>

#include "absl/strings/str_cat.h"
#include "common/sha256.h"
#include "server/sweep/sweep.h"
#include "server/sweep/sweep_parser.h"
#include "yaml-cpp/yaml.h"

// `dataset.import` (docs/sweep-file.md, 'Imported datasets'): the parser's
// reading of the key, and the text-level view `mtctl submit` uses to replace
// each path by the digest of the dataset it uploaded.
namespace mtmarl::sweep {

namespace internal {

void SweepParser::ParseDatasetImport(const YAML::Node& node) {
  // A reference is a digest or a path; a path is replaced by its digest in
  // `mtctl submit`, so the expander refuses one that reaches it.
  auto ref_ok = [&](const YAML::Node& v, const std::string& what) {
    if (!v.IsScalar() || v.Scalar().empty()) {
      Error(v, what +
                   ": expected an artifact digest (sha256:<64 hex>) or the "
                   "path of a dataset directory");
      return false;
    }
    const std::string& r = v.Scalar();
    if (r.rfind("sha256:", 0) == 0 && !IsValidDigest(r)) {
      Error(v, what + ": '" + r +
                   "' is not an artifact digest (sha256: and 64 lowercase "
                   "hex digits)");
      return false;
    }
    return true;
  };
  if (node.IsScalar()) {
    if (ref_ok(node, "dataset.import")) {
      out_.imports.push_back({"", node.Scalar(), LocOf(node), LocOf(node)});
    }
    return;
  }
  if (!node.IsMap() || node.size() == 0) {
    Error(node,
          "dataset.import: expected a mapping task: PATH (or task: "
          "sha256:<digest>), or one PATH when every cell trains on one task; "
          "it cannot be a sweep axis");
    return;
  }
  for (const auto& kv : node) {
    const std::string task = ResolveTask(kv.first, "dataset.import");
    if (task.empty()) continue;
    const auto same =
        std::find_if(out_.imports.begin(), out_.imports.end(),
                     [&](const DatasetImport& i) { return i.task == task; });
    if (same != out_.imports.end()) {
      Error(kv.first, "dataset.import: task '" + task +
                          "' is given twice (first at line " +
                          std::to_string(same->key_loc.line) + ")");
      continue;
    }
    if (!ref_ok(kv.second, "dataset.import." + kv.first.Scalar())) continue;
    out_.imports.push_back(
        {task, kv.second.Scalar(), LocOf(kv.second), LocOf(kv.first)});
  }
}

}  // namespace internal

namespace {

// The extent of the scalar `node` in `text`: [offset, offset + length), the
// quotes included. False when the value is not one plain or quoted scalar
// on one line (an alias, a block scalar, a folded plain scalar).
bool ScalarExtent(const std::string& text, const YAML::Node& node,
                  size_t* offset, size_t* length) {
  const YAML::Mark m = node.Mark();
  if (m.pos < 0 || static_cast<size_t>(m.pos) >= text.size()) return false;
  const size_t pos = static_cast<size_t>(m.pos);
  const char q = text[pos];
  if (q == '"' || q == '\'') {
    for (size_t i = pos + 1; i < text.size() && text[i] != '\n'; ++i) {
      if (q == '"' && text[i] == '\\') {
        ++i;
        continue;
      }
      if (text[i] != q) continue;
      if (q == '\'' && i + 1 < text.size() && text[i + 1] == '\'') {
        ++i;  // '' is a quote inside single quotes
        continue;
      }
      *offset = pos;
      *length = i + 1 - pos;
      return true;
    }
    return false;
  }
  const std::string& v = node.Scalar();
  if (text.compare(pos, v.size(), v) != 0) return false;
  *offset = pos;
  *length = v.size();
  return true;
}

}  // namespace

absl::StatusOr<std::vector<DatasetImportRef>> FindDatasetImports(
    const std::string& text, const std::string& file_name) {
  const std::string file = file_name.empty() ? "<sweep>" : file_name;
  std::vector<DatasetImportRef> out;
  YAML::Node root;
  try {
    root = YAML::Load(text);
  } catch (const YAML::Exception&) {
    return out;  // the coordinator reports the syntax error
  }
  if (!root.IsMap()) return out;
  const YAML::Node dataset = root["dataset"];
  if (!dataset || !dataset.IsMap()) return out;
  const YAML::Node imports = dataset["import"];
  if (!imports) return out;
  std::string env;
  if (root["env"] && root["env"].IsScalar()) env = root["env"].Scalar();
  std::vector<std::pair<std::string, YAML::Node>> values;
  if (imports.IsScalar()) {
    values.emplace_back("", imports);
  } else if (imports.IsMap()) {
    for (const auto& kv : imports) {
      if (!kv.first.IsScalar() || !kv.second.IsScalar()) continue;
      std::string task = kv.first.Scalar();
      if (task.find('/') == std::string::npos) task = env + "/" + task;
      values.emplace_back(task, kv.second);
    }
  }
  for (const auto& [task, node] : values) {
    DatasetImportRef r;
    r.task = task;
    r.env = env;
    r.ref = node.Scalar();
    r.is_path = r.ref.rfind("sha256:", 0) != 0;
    const internal::Loc loc = internal::LocOf(node);
    r.line = loc.line;
    r.column = loc.col;
    if (r.is_path && !ScalarExtent(text, node, &r.offset, &r.length)) {
      return absl::InvalidArgumentError(absl::StrCat(
          file, ":", r.line, ":", r.column, ": dataset.import",
          task.empty() ? "" : "." + task,
          ": write the path as one plain or quoted scalar on one line "
          "(mtctl submit replaces it with the dataset's digest)"));
    }
    out.push_back(std::move(r));
  }
  return out;
}

std::string ReplaceDatasetImports(
    std::string text,
    std::vector<std::pair<DatasetImportRef, std::string>> replacements) {
  // From the end, so earlier offsets stay valid.
  std::sort(replacements.begin(), replacements.end(),
            [](const auto& a, const auto& b) {
              return a.first.offset > b.first.offset;
            });
  for (const auto& [ref, digest] : replacements) {
    text.replace(ref.offset, ref.length, "\"" + digest + "\"");
  }
  return text;
}

}  // namespace mtmarl::sweep

#include <algorithm>
#include <string>
#include <vector>

#include "absl/strings/str_join.h"
#include "server/sweep/sweep.h"
#include "server/sweep/sweep_parse.h"
#include "server/sweep/yaml_limits.h"
#include "yaml-cpp/yaml.h"

// The scale step (`mtctl submit FILE --scale NAME`): rewrites the file's text
// with one of its `scales:` override sets before it is parsed.
namespace mtmarl::sweep {

using internal::Loc;
using internal::LocOf;

absl::StatusOr<std::string> ApplySweepScale(const std::string& yaml_text,
                                            const std::string& scale,
                                            const std::string& file_name) {
  const std::string where = file_name.empty() ? "<sweep>" : file_name;
  if (absl::Status s = CheckYamlLimits(yaml_text, where); !s.ok()) return s;
  try {
    YAML::Node root = YAML::Load(yaml_text);
    if (!root.IsMap()) {
      return absl::InvalidArgumentError(where + ": not a sweep mapping");
    }
    const YAML::Node scales = root["scales"];
    std::vector<std::string> names;
    if (scales && scales.IsMap()) {
      for (const auto& kv : scales) names.push_back(kv.first.Scalar());
    }
    if (std::find(names.begin(), names.end(), scale) == names.end()) {
      return absl::InvalidArgumentError(
          where + ": no scale '" + scale + "' (the file defines: " +
          (names.empty() ? std::string("none") : absl::StrJoin(names, ", ")) +
          "; add it under 'scales:')");
    }
    for (const auto& kv : scales[scale]) {
      const std::string key = kv.first.Scalar();
      const auto dot = key.find('.');
      if (dot == std::string::npos || dot == 0 || dot + 1 == key.size()) {
        const Loc loc = LocOf(kv.first);
        return absl::InvalidArgumentError(
            where + ":" + std::to_string(loc.line) + ":" +
            std::to_string(loc.col) + ": scales." + scale + ": key '" + key +
            "' must be section.key, e.g. train.updates");
      }
      const std::string section = key.substr(0, dot);
      if (!root[section] || !root[section].IsMap())
        root[section] = YAML::Node(YAML::NodeType::Map);
      root[section][key.substr(dot + 1)] = YAML::Clone(kv.second);
    }
    root.remove("scales");
    YAML::Emitter out;
    out << root;
    return std::string("# ") + where + " with scale '" + scale + "'\n" +
           out.c_str() + "\n";
  } catch (const YAML::Exception& e) {
    return absl::InvalidArgumentError(
        where + ":" + std::to_string(e.mark.line + 1) + ":" +
        std::to_string(e.mark.column + 1) + ": YAML syntax error: " + e.msg);
  }
}

}  // namespace mtmarl::sweep

// File: jobspec/yaml_json.h
//
// The one YAML -> JSON conversion of the project, used by the sweep-file
// parser and by `mttrain --config`. Scalars are typed by one rule
// (docs/sweep-file.md, 'Values'):
//   - quoted scalars are strings;
//   - unquoted: a base-10 integer -> int; a finite number -> float
//     (`inf`, `nan` stay strings, so a numeric key rejects them);
//     true/True/yes and false/False/no -> bool; null/~ -> null;
//     anything else -> string.
// Stateless; thread-safe.
#ifndef MTMARL_JOBSPEC_YAML_JSON_H_
#define MTMARL_JOBSPEC_YAML_JSON_H_

#include <string>

#include "absl/status/statusor.h"
#include "nlohmann/json.hpp"
#include "yaml-cpp/yaml.h"

namespace mtmarl::jobspec {

nlohmann::json YamlScalarToJson(const YAML::Node& scalar);
// Maps, sequences and scalars; undefined nodes become null.
nlohmann::json YamlToJson(const YAML::Node& node);
// Parses `text` (YAML; JSON is a subset). INVALID_ARGUMENT with the line and
// column of a syntax error.
absl::StatusOr<nlohmann::json> YamlTextToJson(const std::string& text);

}  // namespace mtmarl::jobspec

#endif  // MTMARL_JOBSPEC_YAML_JSON_H_

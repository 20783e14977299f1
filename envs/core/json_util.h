// File: envs/core/json_util.h
//
// Strict readers for scenario / config JSON shared by every env family. Each
// reader names the offending field by its full path and states what was
// expected, e.g.
//
//   field 'state.agents[1].row': expected integer in [0, 7], got 9
//   field 'config.grid_size': missing (expected integer in [5, 64])
//   field 'state.agents': expected array of 3 elements, got 2
//   unknown field 'state.agents[0].lvl' (known fields: row, col, level,
//   loading)
//
// All errors are absl::InvalidArgumentError. Paths are built with
// FieldPath(where, key) ("state" + "agents" -> "state.agents") and
// IndexPath(where, i) ("state.agents" + 1 -> "state.agents[1]").
//
// Usage inside a family's FromJson:
//   const nlohmann::json* agents = nullptr;
//   RETURN_IF_ERROR(json_util::GetArray(state, "state", "agents", n, &agents));
//   for (int i = 0; i < n; ++i) {
//     const std::string where = json_util::IndexPath("state.agents", i);
//     RETURN_IF_ERROR(json_util::CheckKeys((*agents)[i], where, {"row",
//     "col"})); RETURN_IF_ERROR(json_util::GetInt((*agents)[i], where, "row",
//     0, g - 1, &row));
//   }
//
// Stateless free functions; thread-safe. No exceptions escape.
#ifndef MTMARL_ENVS_CORE_JSON_UTIL_H_
#define MTMARL_ENVS_CORE_JSON_UTIL_H_

#include <cstdint>
#include <initializer_list>
#include <string>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "nlohmann/json.hpp"

namespace mtmarl::envs::json_util {

std::string FieldPath(const std::string& where, const std::string& key);
std::string IndexPath(const std::string& where, int index);
// Short rendering of a JSON value for messages (strings quoted, long values
// cut).
std::string Describe(const nlohmann::json& value);

// `obj` (at path `where`) must be an object with no keys outside `known`.
absl::Status CheckKeys(const nlohmann::json& obj, const std::string& where,
                       std::initializer_list<const char*> known);

// Required fields. `obj` must be an object; `key` must exist and match.
absl::Status GetInt(const nlohmann::json& obj, const std::string& where,
                    const char* key, int64_t lo, int64_t hi, int* out);
absl::Status GetInt64(const nlohmann::json& obj, const std::string& where,
                      const char* key, int64_t lo, int64_t hi, int64_t* out);
absl::Status GetUint64(const nlohmann::json& obj, const std::string& where,
                       const char* key, uint64_t* out);
absl::Status GetDouble(const nlohmann::json& obj, const std::string& where,
                       const char* key, double lo, double hi, double* out);
absl::Status GetFloat(const nlohmann::json& obj, const std::string& where,
                      const char* key, double lo, double hi, float* out);
absl::Status GetBool(const nlohmann::json& obj, const std::string& where,
                     const char* key, bool* out);
absl::Status GetString(const nlohmann::json& obj, const std::string& where,
                       const char* key, std::string* out);
// `expected_size` < 0 accepts any length.
absl::Status GetArray(const nlohmann::json& obj, const std::string& where,
                      const char* key, int expected_size,
                      const nlohmann::json** out);
absl::Status GetObject(const nlohmann::json& obj, const std::string& where,
                       const char* key, const nlohmann::json** out);

// Optional fields: absent (or null) leaves *out untouched; present must match.
absl::Status OptInt(const nlohmann::json& obj, const std::string& where,
                    const char* key, int64_t lo, int64_t hi, int* out);
absl::Status OptDouble(const nlohmann::json& obj, const std::string& where,
                       const char* key, double lo, double hi, double* out);
absl::Status OptBool(const nlohmann::json& obj, const std::string& where,
                     const char* key, bool* out);
absl::Status OptString(const nlohmann::json& obj, const std::string& where,
                       const char* key, std::string* out);

absl::Status OptFloat(const nlohmann::json& obj, const std::string& where,
                      const char* key, double lo, double hi, float* out);

// A pair [x, y] of numbers, each in [lo, hi] ("array of 2 numbers in
// [lo, hi]").
absl::Status GetVec2(const nlohmann::json& obj, const std::string& where,
                     const char* key, double lo, double hi, float* x, float* y);
absl::Status OptVec2(const nlohmann::json& obj, const std::string& where,
                     const char* key, double lo, double hi, float* x, float* y);

// The two message shapes, for a family's own checks:
//   field '<path>': expected <expected>, got <Describe(got)>
//   field '<path>': missing (expected <expected>)
absl::Status FieldError(const std::string& path, const std::string& expected,
                        const nlohmann::json& got);
absl::Status MissingField(const std::string& path, const std::string& expected);
// As FieldError, with the offending value already rendered (e.g. a short
// array in full: "[5,3]" reads better than "array of 2 elements").
absl::Status FieldErrorText(const std::string& path,
                            const std::string& expected,
                            const std::string& got_text);

// Element readers for arrays of scalars: value `v` at path `where`.
absl::Status AsInt(const nlohmann::json& v, const std::string& where,
                   int64_t lo, int64_t hi, int* out);
absl::Status AsDouble(const nlohmann::json& v, const std::string& where,
                      double lo, double hi, double* out);

// Parses text as JSON; INVALID_ARGUMENT "malformed JSON in <what>: <parser
// message>".
absl::StatusOr<nlohmann::json> Parse(const std::string& text,
                                     const std::string& what);

// Reads the common scenario envelope (docs/scenario-json.md): checks that
// scenario["family"] == family and returns scenario["config"] / ["state"].
absl::Status ReadEnvelope(const nlohmann::json& scenario, const char* family,
                          const nlohmann::json** config,
                          const nlohmann::json** state);

}  // namespace mtmarl::envs::json_util

#endif  // MTMARL_ENVS_CORE_JSON_UTIL_H_

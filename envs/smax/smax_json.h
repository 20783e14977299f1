// File: envs/smax/smax_json.h
//
// Internal strict JSON readers used by the SMAX config and scenario parsers.
// Errors are INVALID_ARGUMENT and name the field by its full path and what was
// expected, e.g. "field 'state.units[2].pos': expected array of 2 numbers in
// [0, 32], got [1,40]". Stateless; thread-safe; no exceptions escape.
#ifndef MTMARL_ENVS_SMAX_SMAX_JSON_H_
#define MTMARL_ENVS_SMAX_SMAX_JSON_H_

#include <initializer_list>
#include <string>

#include "absl/status/status.h"
#include "nlohmann/json.hpp"

namespace mtmarl::envs::smax_json {

std::string Path(const std::string& where, const std::string& key);
std::string Index(const std::string& where, int i);
std::string Describe(const nlohmann::json& value);

// `obj` must be a JSON object whose keys are all in `known`.
absl::Status CheckObject(const nlohmann::json& obj, const std::string& where,
                         std::initializer_list<const char*> known);

// Readers: when `required` is false an absent (or null) key leaves *out as is.
absl::Status ReadInt(const nlohmann::json& obj, const std::string& where,
                     const char* key, long long lo, long long hi, bool required,
                     int* out);
absl::Status ReadFloat(const nlohmann::json& obj, const std::string& where,
                       const char* key, double lo, double hi, bool required,
                       float* out);
absl::Status ReadBool(const nlohmann::json& obj, const std::string& where,
                      const char* key, bool required, bool* out);
absl::Status ReadString(const nlohmann::json& obj, const std::string& where,
                        const char* key, bool required, std::string* out);
// A [x, y] pair of numbers, each in [lo, hi].
absl::Status ReadVec2(const nlohmann::json& obj, const std::string& where,
                      const char* key, double lo, double hi, bool required,
                      float* x, float* y);

}  // namespace mtmarl::envs::smax_json

#endif  // MTMARL_ENVS_SMAX_SMAX_JSON_H_

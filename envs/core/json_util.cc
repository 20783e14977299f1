#include "envs/core/json_util.h"

#include <cmath>
#include <cstring>
#include <limits>
#include <sstream>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_join.h"

namespace mtmarl::envs::json_util {
namespace {

using nlohmann::json;

absl::Status Missing(const std::string& path, const std::string& expected) {
  return MissingField(path, expected);
}

absl::Status NotObject(const std::string& where, const json& obj) {
  return absl::InvalidArgumentError(
      absl::StrCat(where.empty() ? std::string("scenario")
                                 : absl::StrCat("field '", where, "'"),
                   ": expected object, got ", Describe(obj)));
}

// Finds obj[key]; nullptr if absent or null. Error if obj is not an object.
absl::Status Find(const json& obj, const std::string& where, const char* key,
                  const json** out) {
  if (!obj.is_object()) return NotObject(where, obj);
  auto it = obj.find(key);
  *out = (it == obj.end() || it->is_null()) ? nullptr : &*it;
  return absl::OkStatus();
}

std::string IntRange(int64_t lo, int64_t hi) {
  return absl::StrCat("integer in [", lo, ", ", hi, "]");
}

std::string RealRange(double lo, double hi) {
  // Shortest form: 45, 0.5, 1e+09 (ostream's default precision).
  auto fmt = [](double v) -> std::string {
    if (std::isinf(v)) return v < 0 ? "-inf" : "inf";
    std::ostringstream os;
    os << v;
    return os.str();
  };
  return absl::StrCat("number in [", fmt(lo), ", ", fmt(hi), "]");
}

}  // namespace

absl::Status FieldError(const std::string& path, const std::string& expected,
                        const json& got) {
  return absl::InvalidArgumentError(absl::StrCat(
      "field '", path, "': expected ", expected, ", got ", Describe(got)));
}

absl::Status FieldErrorText(const std::string& path,
                            const std::string& expected,
                            const std::string& got_text) {
  return absl::InvalidArgumentError(absl::StrCat(
      "field '", path, "': expected ", expected, ", got ", got_text));
}

absl::Status MissingField(const std::string& path,
                          const std::string& expected) {
  return absl::InvalidArgumentError(
      absl::StrCat("field '", path, "': missing (expected ", expected, ")"));
}

std::string FieldPath(const std::string& where, const std::string& key) {
  return where.empty() ? key : absl::StrCat(where, ".", key);
}

std::string IndexPath(const std::string& where, int index) {
  return absl::StrCat(where, "[", index, "]");
}

std::string Describe(const json& value) {
  std::string s;
  if (value.is_object()) {
    s = "object";
  } else if (value.is_array()) {
    s = absl::StrCat("array of ", value.size(), " elements");
  } else {
    s = value.dump();
    if (value.is_boolean()) s = absl::StrCat("boolean ", s);
    if (value.is_string()) s = absl::StrCat("string ", s);
  }
  if (s.size() > 60) s = absl::StrCat(s.substr(0, 57), "...");
  return s;
}

absl::Status CheckKeys(const json& obj, const std::string& where,
                       std::initializer_list<const char*> known) {
  if (!obj.is_object()) return NotObject(where, obj);
  for (auto it = obj.begin(); it != obj.end(); ++it) {
    bool ok = false;
    for (const char* k : known) ok = ok || it.key() == k;
    if (!ok) {
      return absl::InvalidArgumentError(
          absl::StrCat("unknown field '", FieldPath(where, it.key()),
                       "' (known fields: ", absl::StrJoin(known, ", "), ")"));
    }
  }
  return absl::OkStatus();
}

absl::Status AsInt(const json& v, const std::string& where, int64_t lo,
                   int64_t hi, int* out) {
  int64_t value = 0;
  const std::string expected = IntRange(lo, hi);
  if (v.is_number_integer()) {
    if (v.is_number_unsigned()) {
      const uint64_t u = v.get<uint64_t>();
      if (u > static_cast<uint64_t>(std::numeric_limits<int64_t>::max())) {
        return FieldError(where, expected, v);
      }
      value = static_cast<int64_t>(u);
    } else {
      value = v.get<int64_t>();
    }
  } else if (v.is_number_float()) {
    const double d = v.get<double>();
    if (!(std::floor(d) == d) || std::abs(d) > 9e15)
      return FieldError(where, expected, v);
    value = static_cast<int64_t>(d);
  } else {
    return FieldError(where, expected, v);
  }
  if (value < lo || value > hi) return FieldError(where, expected, v);
  *out = static_cast<int>(value);
  return absl::OkStatus();
}

absl::Status AsDouble(const json& v, const std::string& where, double lo,
                      double hi, double* out) {
  if (!v.is_number()) return FieldError(where, RealRange(lo, hi), v);
  const double d = v.get<double>();
  if (!(d >= lo && d <= hi)) return FieldError(where, RealRange(lo, hi), v);
  *out = d;
  return absl::OkStatus();
}

absl::Status GetInt(const json& obj, const std::string& where, const char* key,
                    int64_t lo, int64_t hi, int* out) {
  const json* v = nullptr;
  if (absl::Status s = Find(obj, where, key, &v); !s.ok()) return s;
  if (v == nullptr) return Missing(FieldPath(where, key), IntRange(lo, hi));
  return AsInt(*v, FieldPath(where, key), lo, hi, out);
}

absl::Status GetInt64(const json& obj, const std::string& where,
                      const char* key, int64_t lo, int64_t hi, int64_t* out) {
  const json* v = nullptr;
  if (absl::Status s = Find(obj, where, key, &v); !s.ok()) return s;
  const std::string path = FieldPath(where, key);
  if (v == nullptr) return Missing(path, IntRange(lo, hi));
  if (!v->is_number_integer() ||
      (v->is_number_unsigned() &&
       v->get<uint64_t>() >
           static_cast<uint64_t>(std::numeric_limits<int64_t>::max()))) {
    return FieldError(path, IntRange(lo, hi), *v);
  }
  const int64_t value = v->get<int64_t>();
  if (value < lo || value > hi) return FieldError(path, IntRange(lo, hi), *v);
  *out = value;
  return absl::OkStatus();
}

absl::Status GetUint64(const json& obj, const std::string& where,
                       const char* key, uint64_t* out) {
  const json* v = nullptr;
  if (absl::Status s = Find(obj, where, key, &v); !s.ok()) return s;
  const std::string path = FieldPath(where, key);
  const char* expected = "non-negative integer";
  if (v == nullptr) return Missing(path, expected);
  if (!v->is_number_integer() ||
      (!v->is_number_unsigned() && v->get<int64_t>() < 0)) {
    return FieldError(path, expected, *v);
  }
  *out = v->get<uint64_t>();
  return absl::OkStatus();
}

absl::Status GetDouble(const json& obj, const std::string& where,
                       const char* key, double lo, double hi, double* out) {
  const json* v = nullptr;
  if (absl::Status s = Find(obj, where, key, &v); !s.ok()) return s;
  if (v == nullptr) return Missing(FieldPath(where, key), RealRange(lo, hi));
  return AsDouble(*v, FieldPath(where, key), lo, hi, out);
}

absl::Status GetFloat(const json& obj, const std::string& where,
                      const char* key, double lo, double hi, float* out) {
  double d = 0;
  if (absl::Status s = GetDouble(obj, where, key, lo, hi, &d); !s.ok())
    return s;
  *out = static_cast<float>(d);
  return absl::OkStatus();
}

absl::Status GetBool(const json& obj, const std::string& where, const char* key,
                     bool* out) {
  const json* v = nullptr;
  if (absl::Status s = Find(obj, where, key, &v); !s.ok()) return s;
  const std::string path = FieldPath(where, key);
  if (v == nullptr) return Missing(path, "boolean");
  if (!v->is_boolean()) return FieldError(path, "boolean", *v);
  *out = v->get<bool>();
  return absl::OkStatus();
}

absl::Status GetString(const json& obj, const std::string& where,
                       const char* key, std::string* out) {
  const json* v = nullptr;
  if (absl::Status s = Find(obj, where, key, &v); !s.ok()) return s;
  const std::string path = FieldPath(where, key);
  if (v == nullptr) return Missing(path, "string");
  if (!v->is_string()) return FieldError(path, "string", *v);
  *out = v->get<std::string>();
  return absl::OkStatus();
}

absl::Status GetArray(const json& obj, const std::string& where,
                      const char* key, int expected_size, const json** out) {
  const json* v = nullptr;
  if (absl::Status s = Find(obj, where, key, &v); !s.ok()) return s;
  const std::string path = FieldPath(where, key);
  const std::string expected =
      expected_size < 0 ? std::string("array")
                        : absl::StrCat("array of ", expected_size, " elements");
  if (v == nullptr) return Missing(path, expected);
  if (!v->is_array() ||
      (expected_size >= 0 && v->size() != static_cast<size_t>(expected_size))) {
    return FieldError(path, expected, *v);
  }
  *out = v;
  return absl::OkStatus();
}

absl::Status GetObject(const json& obj, const std::string& where,
                       const char* key, const json** out) {
  const json* v = nullptr;
  if (absl::Status s = Find(obj, where, key, &v); !s.ok()) return s;
  const std::string path = FieldPath(where, key);
  if (v == nullptr) return Missing(path, "object");
  if (!v->is_object()) return FieldError(path, "object", *v);
  *out = v;
  return absl::OkStatus();
}

absl::Status OptInt(const json& obj, const std::string& where, const char* key,
                    int64_t lo, int64_t hi, int* out) {
  const json* v = nullptr;
  if (absl::Status s = Find(obj, where, key, &v); !s.ok()) return s;
  if (v == nullptr) return absl::OkStatus();
  return AsInt(*v, FieldPath(where, key), lo, hi, out);
}

absl::Status OptDouble(const json& obj, const std::string& where,
                       const char* key, double lo, double hi, double* out) {
  const json* v = nullptr;
  if (absl::Status s = Find(obj, where, key, &v); !s.ok()) return s;
  if (v == nullptr) return absl::OkStatus();
  return AsDouble(*v, FieldPath(where, key), lo, hi, out);
}

absl::Status OptBool(const json& obj, const std::string& where, const char* key,
                     bool* out) {
  const json* v = nullptr;
  if (absl::Status s = Find(obj, where, key, &v); !s.ok()) return s;
  if (v == nullptr) return absl::OkStatus();
  return GetBool(obj, where, key, out);
}

absl::Status OptString(const json& obj, const std::string& where,
                       const char* key, std::string* out) {
  const json* v = nullptr;
  if (absl::Status s = Find(obj, where, key, &v); !s.ok()) return s;
  if (v == nullptr) return absl::OkStatus();
  return GetString(obj, where, key, out);
}

absl::Status OptFloat(const json& obj, const std::string& where,
                      const char* key, double lo, double hi, float* out) {
  double d = 0;
  const json* v = nullptr;
  if (absl::Status s = Find(obj, where, key, &v); !s.ok()) return s;
  if (v == nullptr) return absl::OkStatus();
  if (absl::Status s = AsDouble(*v, FieldPath(where, key), lo, hi, &d); !s.ok())
    return s;
  *out = static_cast<float>(d);
  return absl::OkStatus();
}

namespace {
absl::Status ReadVec2(const json& obj, const std::string& where,
                      const char* key, double lo, double hi, bool required,
                      float* x, float* y) {
  const json* v = nullptr;
  if (absl::Status s = Find(obj, where, key, &v); !s.ok()) return s;
  const std::string path = FieldPath(where, key);
  const std::string expected = absl::StrCat(
      "array of 2 numbers in ", RealRange(lo, hi).substr(strlen("number in ")));
  if (v == nullptr)
    return required ? Missing(path, expected) : absl::OkStatus();
  if (!v->is_array() || v->size() != 2 || !(*v)[0].is_number() ||
      !(*v)[1].is_number()) {
    return FieldError(path, expected, *v);
  }
  const double a = (*v)[0].get<double>(), b = (*v)[1].get<double>();
  if (!(a >= lo && a <= hi && b >= lo && b <= hi)) {
    // The pair itself is short and more telling than "array of 2 elements".
    return FieldErrorText(path, expected, v->dump());
  }
  *x = static_cast<float>(a);
  *y = static_cast<float>(b);
  return absl::OkStatus();
}
}  // namespace

absl::Status GetVec2(const json& obj, const std::string& where, const char* key,
                     double lo, double hi, float* x, float* y) {
  return ReadVec2(obj, where, key, lo, hi, true, x, y);
}

absl::Status OptVec2(const json& obj, const std::string& where, const char* key,
                     double lo, double hi, float* x, float* y) {
  return ReadVec2(obj, where, key, lo, hi, false, x, y);
}

absl::StatusOr<json> Parse(const std::string& text, const std::string& what) {
  try {
    return json::parse(text);
  } catch (const json::exception& e) {
    return absl::InvalidArgumentError(
        absl::StrCat("malformed JSON in ", what, ": ", e.what()));
  }
}

absl::Status ReadEnvelope(const json& scenario, const char* family,
                          const json** config, const json** state) {
  if (absl::Status s =
          CheckKeys(scenario, "", {"family", "task", "config", "state", "rng"});
      !s.ok()) {
    return s;
  }
  std::string got;
  if (absl::Status s = GetString(scenario, "", "family", &got); !s.ok())
    return s;
  if (got != family) {
    return absl::InvalidArgumentError(absl::StrCat(
        "field 'family': expected \"", family, "\", got \"", got, "\""));
  }
  if (absl::Status s = GetObject(scenario, "", "config", config); !s.ok())
    return s;
  return GetObject(scenario, "", "state", state);
}

}  // namespace mtmarl::envs::json_util

#include "envs/smax/smax_json.h"

#include <cmath>
#include <sstream>

#include "absl/strings/str_cat.h"

namespace mtmarl::envs::smax_json {
namespace {

std::string Num(double v) {
  std::ostringstream os;
  os << v;
  return os.str();
}

absl::Status Bad(const std::string& path, const std::string& expected,
                 const nlohmann::json* got) {
  if (got == nullptr) {
    return absl::InvalidArgumentError(
        absl::StrCat("field '", path, "': missing (expected ", expected, ")"));
  }
  return absl::InvalidArgumentError(absl::StrCat(
      "field '", path, "': expected ", expected, ", got ", Describe(*got)));
}

// Returns the value at obj[key] or nullptr when absent/null.
const nlohmann::json* Find(const nlohmann::json& obj, const char* key) {
  if (!obj.is_object()) return nullptr;
  auto it = obj.find(key);
  if (it == obj.end() || it->is_null()) return nullptr;
  return &*it;
}

}  // namespace

std::string Path(const std::string& where, const std::string& key) {
  return where.empty() ? key : absl::StrCat(where, ".", key);
}

std::string Index(const std::string& where, int i) {
  return absl::StrCat(where, "[", i, "]");
}

std::string Describe(const nlohmann::json& value) {
  std::string s = value.dump();
  if (s.size() > 60) s = s.substr(0, 57) + "...";
  return s;
}

absl::Status CheckObject(const nlohmann::json& obj, const std::string& where,
                         std::initializer_list<const char*> known) {
  if (!obj.is_object()) return Bad(where, "an object", &obj);
  for (auto it = obj.begin(); it != obj.end(); ++it) {
    bool ok = false;
    for (const char* k : known) ok = ok || it.key() == k;
    if (!ok) {
      std::string list;
      for (const char* k : known)
        absl::StrAppend(&list, list.empty() ? "" : ", ", k);
      return absl::InvalidArgumentError(
          absl::StrCat("unknown field '", Path(where, it.key()),
                       "' (known fields: ", list, ")"));
    }
  }
  return absl::OkStatus();
}

absl::Status ReadInt(const nlohmann::json& obj, const std::string& where,
                     const char* key, long long lo, long long hi, bool required,
                     int* out) {
  const std::string path = Path(where, key);
  const std::string expected = absl::StrCat("integer in [", lo, ", ", hi, "]");
  const nlohmann::json* v = Find(obj, key);
  if (v == nullptr)
    return required ? Bad(path, expected, nullptr) : absl::OkStatus();
  if (!v->is_number_integer()) return Bad(path, expected, v);
  const long long x = v->get<long long>();
  if (x < lo || x > hi) return Bad(path, expected, v);
  *out = static_cast<int>(x);
  return absl::OkStatus();
}

absl::Status ReadFloat(const nlohmann::json& obj, const std::string& where,
                       const char* key, double lo, double hi, bool required,
                       float* out) {
  const std::string path = Path(where, key);
  const std::string expected =
      absl::StrCat("number in [", Num(lo), ", ", Num(hi), "]");
  const nlohmann::json* v = Find(obj, key);
  if (v == nullptr)
    return required ? Bad(path, expected, nullptr) : absl::OkStatus();
  if (!v->is_number()) return Bad(path, expected, v);
  const double x = v->get<double>();
  if (!std::isfinite(x) || x < lo || x > hi) return Bad(path, expected, v);
  *out = static_cast<float>(x);
  return absl::OkStatus();
}

absl::Status ReadBool(const nlohmann::json& obj, const std::string& where,
                      const char* key, bool required, bool* out) {
  const std::string path = Path(where, key);
  const nlohmann::json* v = Find(obj, key);
  if (v == nullptr)
    return required ? Bad(path, "true or false", nullptr) : absl::OkStatus();
  if (!v->is_boolean()) return Bad(path, "true or false", v);
  *out = v->get<bool>();
  return absl::OkStatus();
}

absl::Status ReadString(const nlohmann::json& obj, const std::string& where,
                        const char* key, bool required, std::string* out) {
  const std::string path = Path(where, key);
  const nlohmann::json* v = Find(obj, key);
  if (v == nullptr)
    return required ? Bad(path, "a string", nullptr) : absl::OkStatus();
  if (!v->is_string()) return Bad(path, "a string", v);
  *out = v->get<std::string>();
  return absl::OkStatus();
}

absl::Status ReadVec2(const nlohmann::json& obj, const std::string& where,
                      const char* key, double lo, double hi, bool required,
                      float* x, float* y) {
  const std::string path = Path(where, key);
  const std::string expected =
      absl::StrCat("array of 2 numbers in [", Num(lo), ", ", Num(hi), "]");
  const nlohmann::json* v = Find(obj, key);
  if (v == nullptr)
    return required ? Bad(path, expected, nullptr) : absl::OkStatus();
  if (!v->is_array() || v->size() != 2 || !(*v)[0].is_number() ||
      !(*v)[1].is_number()) {
    return Bad(path, expected, v);
  }
  const double a = (*v)[0].get<double>(), b = (*v)[1].get<double>();
  if (!std::isfinite(a) || !std::isfinite(b) || a < lo || a > hi || b < lo ||
      b > hi) {
    return Bad(path, expected, v);
  }
  *x = static_cast<float>(a);
  *y = static_cast<float>(b);
  return absl::OkStatus();
}

}  // namespace mtmarl::envs::smax_json

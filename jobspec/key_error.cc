#include "jobspec/key_error.h"

#include <algorithm>

#include "absl/strings/cord.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_join.h"
#include "absl/types/optional.h"

namespace mtmarl::jobspec {
namespace {
constexpr char kKeyPayload[] = "type.mtmarl/jobspec.key";
}  // namespace

absl::Status KeyError(absl::string_view path, absl::string_view message) {
  absl::Status status =
      absl::InvalidArgumentError(absl::StrCat(path, ": ", message));
  status.SetPayload(kKeyPayload, absl::Cord(path));
  return status;
}

std::string KeyErrorPath(const absl::Status& status) {
  absl::optional<absl::Cord> path = status.GetPayload(kKeyPayload);
  return path ? std::string(*path) : std::string();
}

absl::Status CheckKnownKeys(const nlohmann::json& section,
                            absl::string_view path,
                            const std::vector<std::string>& known,
                            const std::vector<std::string>& also_known) {
  if (!section.is_object()) {
    return KeyError(path.empty() ? "job" : path,
                    "must be a mapping of keys to values");
  }
  for (const auto& [key, value] : section.items()) {
    if (std::find(known.begin(), known.end(), key) == known.end() &&
        std::find(also_known.begin(), also_known.end(), key) ==
            also_known.end()) {
      return KeyError(path.empty() ? key : absl::StrCat(path, ".", key),
                      absl::StrCat("unknown key (known: ",
                                   absl::StrJoin(known, ", "), ")"));
    }
  }
  return absl::OkStatus();
}

}  // namespace mtmarl::jobspec

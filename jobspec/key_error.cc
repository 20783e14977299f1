#include "jobspec/key_error.h"

#include "absl/strings/cord.h"
#include "absl/strings/str_cat.h"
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

}  // namespace mtmarl::jobspec

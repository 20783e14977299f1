#include "envs/core/task.h"

#include <cstdlib>
#include <string>

#include "absl/strings/match.h"
#include "absl/strings/str_cat.h"

namespace mtmarl::envs {

const char* SplitName(Split split) {
  return split == Split::kTrain ? "train" : "test";
}

absl::StatusOr<std::unique_ptr<Policy>> MakePolicyFromSpec(
    const Task& task, absl::string_view spec) {
  auto expert = [&]() -> std::unique_ptr<Policy> {
    return task.make_expert ? task.make_expert() : nullptr;
  };
  if (spec == "random") return MakeRandomPolicy();
  if (spec == "expert") {
    std::unique_ptr<Policy> p = expert();
    if (p == nullptr) {
      return absl::FailedPreconditionError(
          absl::StrCat("task ", task.name, " has no expert"));
    }
    return p;
  }
  if (absl::StartsWith(spec, "quality=")) {
    const std::string value(spec.substr(8));
    char* end = nullptr;
    const double q = std::strtod(value.c_str(), &end);
    if (!value.empty() && end == value.c_str() + value.size() && q >= 0.0 &&
        q <= 1.0) {
      std::unique_ptr<Policy> p = expert();
      if (p == nullptr && q > 0.0) {
        return absl::FailedPreconditionError(
            absl::StrCat("task ", task.name, " has no expert"));
      }
      return MakeQualityPolicy(std::move(p), q);
    }
  }
  return absl::InvalidArgumentError(
      absl::StrCat("bad policy '", std::string(spec),
                   "': expected expert, random or quality=Q with Q in [0, 1]"));
}

}  // namespace mtmarl::envs

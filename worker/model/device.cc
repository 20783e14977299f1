#include "worker/model/device.h"

#include <torch/torch.h>

#include "absl/strings/str_cat.h"

namespace mtmarl::model {

absl::StatusOr<std::string> ResolveDevice(const std::string& requested) {
  const bool has_cuda = torch::cuda::is_available();
  if (requested == "auto") return std::string(has_cuda ? "cuda:0" : "cpu");
  if (requested == "cpu") return std::string("cpu");
  if (requested.rfind("cuda", 0) == 0) {
    if (!has_cuda) {
      return absl::UnavailableError(
          absl::StrCat("device '", requested,
                       "' requested but LibTorch reports no CUDA device (CPU "
                       "build or no GPU); "
                       "use --device cpu or auto"));
    }
    return requested == "cuda" ? std::string("cuda:0") : requested;
  }
  return absl::InvalidArgumentError(absl::StrCat(
      "unknown device '", requested, "'; expected auto, cpu or cuda[:K]"));
}

}  // namespace mtmarl::model

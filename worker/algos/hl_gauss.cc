#include "worker/algos/hl_gauss.h"

#include <cmath>

namespace mtmarl::algos {

torch::Tensor HlGaussProject(const torch::Tensor& y, const HlGaussSupport& s) {
  const double width = (s.value_max - s.value_min) / s.bins;
  const double sigma = s.sigma_ratio * width;
  auto edges =
      s.value_min + torch::arange(s.bins + 1, y.options()) * width;  // [K+1]
  auto yc = y.clamp(s.value_min, s.value_max).unsqueeze(-1);
  auto cdf = torch::erf((edges - yc) / (std::sqrt(2.0) * sigma));
  auto mass = cdf.slice(-1, 1) - cdf.slice(-1, 0, s.bins);
  auto total = cdf.slice(-1, s.bins) - cdf.slice(-1, 0, 1);
  return mass / total;
}

torch::Tensor HlGaussCentres(const HlGaussSupport& s,
                             const torch::TensorOptions& options) {
  const double width = (s.value_max - s.value_min) / s.bins;
  return s.value_min + (torch::arange(s.bins, options) + 0.5) * width;
}

torch::Tensor HlGaussCrossEntropy(const torch::Tensor& logits,
                                  const torch::Tensor& target_probs) {
  return -(target_probs * torch::log_softmax(logits, -1)).sum(-1);
}

}  // namespace mtmarl::algos

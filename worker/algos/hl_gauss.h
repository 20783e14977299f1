// File: worker/algos/hl_gauss.h
//
// HL-Gauss value classification (Farebrother et al. 2024; docs/models.md,
// 'Losses'): projects scalar targets onto K bins of a fixed support as the
// Gaussian mass (sigma = ratio * bin width) in each bin, renormalised to the
// support, and the matching cross-entropy. Pure functions.
#ifndef MTMARL_WORKER_ALGOS_HL_GAUSS_H_
#define MTMARL_WORKER_ALGOS_HL_GAUSS_H_

#include <torch/torch.h>

namespace mtmarl::algos {

struct HlGaussSupport {
  double value_min = -1.0;
  double value_max = 1.0;
  int64_t bins = 51;
  double sigma_ratio = 0.75;
};

// y [...] -> probabilities [..., K]. Targets are clipped to the support first
// (docs/models.md, 'Losses'), so the normaliser never underflows.
torch::Tensor HlGaussProject(const torch::Tensor& y, const HlGaussSupport& s);

// Bin centres [K] on y's device.
torch::Tensor HlGaussCentres(const HlGaussSupport& s,
                             const torch::TensorOptions& options);

// Cross-entropy -sum_k p_k log softmax(logits)_k over the last axis: [...].
torch::Tensor HlGaussCrossEntropy(const torch::Tensor& logits,
                                  const torch::Tensor& target_probs);

}  // namespace mtmarl::algos

#endif  // MTMARL_WORKER_ALGOS_HL_GAUSS_H_

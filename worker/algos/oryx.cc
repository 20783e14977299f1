// MT Oryx: sequential (autoregressive) ICQ on the Sable network,
// with the multi-task masking (docs/models.md, 'Losses').
#include "worker/algos/algorithm.h"

namespace mtmarl::algos {
namespace {

class Oryx : public Algorithm {
 public:
  Oryx(const AlgoConfig& config, const model::ModelConfig& model)
      : config_(config), model_(model) {}

  AlgorithmKind kind() const override { return AlgorithmKind::kOryx; }
  bool needs_target() const override { return true; }
  ActionRule default_action_rule() const override {
    return ActionRule::kSamplePolicy;
  }

  LossResult Loss(model::SableNetImpl& online, model::SableNetImpl* target,
                  const LossBatch& batch) override {
    const int64_t t = batch.obs.size(1);
    const auto in = batch.inputs();
    model::SableOutput out = online.Forward(in, /*need_policy=*/true, true);
    torch::Tensor target_q;
    {
      torch::NoGradGuard no_grad;
      target_q = target->Forward(in, /*need_policy=*/false, true).q_raw;
    }
    const auto a = batch.actions.unsqueeze(-1);
    const auto& m = batch.agent_mask;
    // 1. Data Q (online). Data actions are legal, so the unmasked values
    //    equal the masked ones and never carry the mask sentinel.
    auto q_data = out.q_raw.gather(-1, a).squeeze(-1);  // [B, T, N]

    torch::Tensor y, td_mask, value_w;
    {
      torch::NoGradGuard no_grad;
      // 2. ICQ value weights on the target side: softmax per position over
      //    the sequences of the same task (tasks do not compete for weight).
      auto tq = target_q.gather(-1, a).squeeze(-1);
      value_w = BatchSoftmaxWeights(tq / config_.value_temp, m,
                                    batch.task_onehot);
      // 3. Target: same slot, next step; (1 - terminated) stops bootstrapping
      //    at episode ends; truncated steps are masked out below.
      auto not_term = (1.0 - batch.terminated.slice(1, 0, t - 1)).unsqueeze(-1);
      y = batch.rewards.slice(1, 0, t - 1) +
          config_.gamma * not_term * (value_w * tq).slice(1, 1, t);
      td_mask = TdMask(batch);
    }
    // 4. Critic loss (HL-Gauss CE or 1/2 MSE) over valid positions.
    //    Every term is a mean within each task, then over tasks.
    const auto& tasks = batch.task_onehot;
    auto critic = TaskMaskedMean(
        CriticLoss(out, q_data, y, batch.actions, model_), td_mask, tasks);

    // 5-7. Advantage with the COMA-style baseline, policy weights, policy loss.
    auto log_pi = torch::log_softmax(out.logits, -1);
    auto log_pi_a = log_pi.gather(-1, a).squeeze(-1);
    torch::Tensor adv, policy_w;
    {
      torch::NoGradGuard no_grad;
      auto pi = log_pi.exp();
      auto baseline = (pi * out.q).sum(-1);  // pi = 0 where q = sentinel
      adv = q_data - baseline;
      policy_w = BatchSoftmaxWeights(adv / config_.policy_temp, m,
                                     batch.task_onehot);
    }
    auto policy = TaskMaskedMean(-policy_w * log_pi_a, m, tasks);
    LossResult r;
    r.loss = config_.critic_coef * critic + policy;
    torch::NoGradGuard no_grad;
    const auto valid = m > 0;
    auto qv = q_data.detach().masked_select(valid);
    r.metrics = {
        {"critic_loss", critic.detach()},
        {"policy_loss", policy.detach()},
        {"q_mean", qv.mean()},
        {"q_min", qv.min()},
        {"q_max", qv.max()},
        {"target_mean", MaskedMean(y, td_mask)},
        {"advantage_mean", MaskedMean(adv, m)},
        {"policy_weight_max", policy_w.max()},
        {"value_weight_max", value_w.max()},
        {"entropy",
         MaskedMean(-(log_pi.exp() * log_pi.clamp_min(-1e30)).sum(-1), m)}};
    return r;
  }

 private:
  AlgoConfig config_;
  model::ModelConfig model_;
};

}  // namespace

std::unique_ptr<Algorithm> MakeOryx(const AlgoConfig& config,
                                    const model::ModelConfig& model) {
  return std::make_unique<Oryx>(config, model);
}

}  // namespace mtmarl::algos

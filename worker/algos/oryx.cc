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

  LossResult LossOfParts(model::SableNetImpl& online,
                         model::SableNetImpl* target,
                         const std::vector<LossBatch>& parts) override {
    // Per part: the per-position terms; the means below span all parts.
    std::vector<torch::Tensor> critic_x, td_masks, policy_x, masks, tasks;
    std::vector<torch::Tensor> q_valid, ys, advs, entropies, policy_ws,
        value_ws;
    for (const LossBatch& batch : parts) {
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
        //    the sequences of the same task (tasks do not compete for
        //    weight; a task's sequences are all in this part).
        auto tq = target_q.gather(-1, a).squeeze(-1);
        value_w =
            BatchSoftmaxWeights(tq / config_.value_temp, m, batch.task_onehot);
        // 3. Target: same slot, next step; (1 - terminated) stops
        //    bootstrapping at episode ends; truncated steps are masked out.
        auto not_term =
            (1.0 - batch.terminated.slice(1, 0, t - 1)).unsqueeze(-1);
        y = batch.rewards.slice(1, 0, t - 1) +
            config_.gamma * not_term * (value_w * tq).slice(1, 1, t);
        td_mask = TdMask(batch);
      }
      // 4. Critic loss (HL-Gauss CE or 1/2 MSE) per valid position.
      critic_x.push_back(CriticLoss(out, q_data, y, batch.actions, model_));
      td_masks.push_back(td_mask);

      // 5-7. Advantage with the COMA-style baseline, policy weights, policy
      // loss.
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
      policy_x.push_back(-policy_w * log_pi_a);
      masks.push_back(m);
      tasks.push_back(batch.task_onehot);
      torch::NoGradGuard no_grad;
      q_valid.push_back(q_data.detach().masked_select(m > 0));
      ys.push_back(y);
      advs.push_back(adv);
      entropies.push_back(-(log_pi.exp() * log_pi.clamp_min(-1e30)).sum(-1));
      policy_ws.push_back(policy_w);
      value_ws.push_back(value_w);
    }
    // Every term is a mean within each task, then over tasks.
    auto critic = TaskMaskedMean(critic_x, td_masks, tasks);
    auto policy = TaskMaskedMean(policy_x, masks, tasks);
    LossResult r;
    r.loss = config_.critic_coef * critic + policy;
    torch::NoGradGuard no_grad;
    auto qv = q_valid.size() == 1 ? q_valid[0] : torch::cat(q_valid);
    r.metrics = {{"critic_loss", critic.detach()},
                 {"policy_loss", policy.detach()},
                 {"q_mean", qv.mean()},
                 {"q_min", qv.min()},
                 {"q_max", qv.max()},
                 {"target_mean", MaskedMean(ys, td_masks)},
                 {"advantage_mean", MaskedMean(advs, masks)},
                 {"policy_weight_max", MaxOver(policy_ws)},
                 {"value_weight_max", MaxOver(value_ws)},
                 {"entropy", MaskedMean(entropies, masks)}};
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

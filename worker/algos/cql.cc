// MT CQL-Sable: autoregressive CQL on the Sable network (docs/models.md,
// 'Losses').
#include "worker/algos/algorithm.h"

namespace mtmarl::algos {
namespace {

class Cql : public Algorithm {
 public:
  Cql(const AlgoConfig& config, const model::ModelConfig& model)
      : config_(config), model_(model) {}

  AlgorithmKind kind() const override { return AlgorithmKind::kCql; }
  bool needs_target() const override { return true; }
  ActionRule default_action_rule() const override {
    return ActionRule::kGreedyQ;
  }

  LossResult LossOfParts(model::SableNetImpl& online,
                         model::SableNetImpl* target,
                         const std::vector<LossBatch>& parts) override {
    // Per part: the per-position terms; the means below span all parts.
    std::vector<torch::Tensor> td_x, td_masks, gaps, masks, tasks, q_valid, ys;
    for (const LossBatch& batch : parts) {
      const int64_t t = batch.obs.size(1);
      const auto in = batch.inputs();
      model::SableOutput out = online.Forward(in, /*need_policy=*/false, true);
      const auto a = batch.actions.unsqueeze(-1);
      const auto& m = batch.agent_mask;
      auto q_data = out.q_raw.gather(-1, a).squeeze(-1);  // [B, T, N]

      torch::Tensor y, td_mask;
      {
        torch::NoGradGuard no_grad;
        model::SableOutput tout = target->Forward(in, false, true);
        torch::Tensor next;  // [B, T, N] value of the next step's best action
        if (config_.cql_double_q) {
          auto best = out.q.detach().argmax(-1, /*keepdim=*/true);  // legal
          next = tout.q_raw.gather(-1, best).squeeze(-1);
        } else {
          next = std::get<0>(tout.q.max(-1));
        }
        auto not_term =
            (1.0 - batch.terminated.slice(1, 0, t - 1)).unsqueeze(-1);
        y = batch.rewards.slice(1, 0, t - 1) +
            config_.gamma * not_term * next.slice(1, 1, t);
        td_mask = TdMask(batch);
      }
      td_x.push_back(CriticLoss(out, q_data, y, batch.actions, model_));
      td_masks.push_back(td_mask);
      // Conservative term over legal actions (the mask sentinel drops out
      // of the logsumexp), averaged over real-agent tokens.
      gaps.push_back(torch::logsumexp(out.q, -1) - q_data);
      masks.push_back(m);
      tasks.push_back(batch.task_onehot);
      torch::NoGradGuard no_grad;
      q_valid.push_back(q_data.detach().masked_select(m > 0));
      ys.push_back(y);
    }
    // Every term is a mean within each task, then over tasks.
    auto td = TaskMaskedMean(td_x, td_masks, tasks);
    auto cql = TaskMaskedMean(gaps, masks, tasks);
    LossResult r;
    r.loss = td + config_.cql_alpha * cql;
    torch::NoGradGuard no_grad;
    auto qv = q_valid.size() == 1 ? q_valid[0] : torch::cat(q_valid);
    r.metrics = {{"critic_loss", td.detach()},
                 {"cql_term", cql.detach()},
                 {"q_mean", qv.mean()},
                 {"q_min", qv.min()},
                 {"q_max", qv.max()},
                 {"target_mean", MaskedMean(ys, td_masks)}};
    return r;
  }

 private:
  AlgoConfig config_;
  model::ModelConfig model_;
};

}  // namespace

std::unique_ptr<Algorithm> MakeCql(const AlgoConfig& config,
                                   const model::ModelConfig& model) {
  return std::make_unique<Cql>(config, model);
}

}  // namespace mtmarl::algos

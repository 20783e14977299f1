// MT BC-Sable: autoregressive behaviour cloning, masked cross-entropy of the
// policy head with teacher-forced actions (docs/models.md, 'Losses').
#include "worker/algos/algorithm.h"

namespace mtmarl::algos {
namespace {

class Bc : public Algorithm {
 public:
  explicit Bc(const AlgoConfig& config) : config_(config) {}

  AlgorithmKind kind() const override { return AlgorithmKind::kBc; }
  bool needs_target() const override { return false; }
  ActionRule default_action_rule() const override {
    return ActionRule::kSamplePolicy;
  }

  LossResult LossOfParts(model::SableNetImpl& online,
                         model::SableNetImpl* /*target*/,
                         const std::vector<LossBatch>& parts) override {
    std::vector<torch::Tensor> nll, masks, tasks, correct;
    for (const LossBatch& batch : parts) {
      model::SableOutput out = online.Forward(
          batch.inputs(), /*need_policy=*/true, /*need_q=*/false);
      const auto a = batch.actions.unsqueeze(-1);
      auto log_pi = torch::log_softmax(out.logits, -1);
      nll.push_back(-log_pi.gather(-1, a).squeeze(-1));
      masks.push_back(batch.agent_mask);
      tasks.push_back(batch.task_onehot);
      torch::NoGradGuard no_grad;
      correct.push_back(
          out.logits.argmax(-1).eq(batch.actions).to(batch.agent_mask.dtype()));
    }
    LossResult r;
    // Mean within each task, then over tasks (each task weighted equally).
    r.loss = TaskMaskedMean(nll, masks, tasks);
    torch::NoGradGuard no_grad;
    r.metrics = {{"bc_loss", r.loss.detach()},
                 {"accuracy", MaskedMean(correct, masks)}};
    return r;
  }

 private:
  AlgoConfig config_;
};

}  // namespace

std::unique_ptr<Algorithm> MakeBc(const AlgoConfig& config,
                                  const model::ModelConfig& /*model*/) {
  return std::make_unique<Bc>(config);
}

}  // namespace mtmarl::algos

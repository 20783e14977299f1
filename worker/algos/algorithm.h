// File: worker/algos/algorithm.h
//
// The one interface of the three offline losses (MT Oryx, MT CQL-Sable,
// MT BC-Sable; docs/models.md, 'Losses'): given the online network (and the
// target network when the algorithm has one) and a LossBatch, return a
// differentiable scalar loss and detached metric scalars. The trainer owns
// optimisation, clipping and the Polyak update.
//
// Also the conversion of a sampler data::Batch into a LossBatch on a device
// (shifted reset flags, masks) and the per-update agent permutation
// (docs/models.md, 'Losses').
//
// Masking (docs/models.md, 'Losses'): critic terms average over positions whose
// token and next-step token are real agents and whose step was not truncated (a
// truncated step's next state is not in the data, so it neither bootstraps
// into the next episode nor is treated as terminal); policy / BC / CQL terms
// average over real-agent tokens. Every loss term is averaged within each
// task first, then over tasks (TaskMaskedMean); ICQ batch softmaxes run over
// the sequences of one task at a time (LossBatch::task_onehot), give invalid
// entries weight 0 and rescale to n_valid * softmax.
//
// Packed execution (docs/models.md, 'Training'): PackByTask splits a padded
// batch into parts at the tasks' own agent counts, and every loss runs over a
// list of parts with each reduction (per-task means, per-task ICQ softmaxes)
// taken over all parts as over the batch they came from. Pads are invisible
// to real agents (worker/model/sable.h), so the parts give the padded batch's
// losses and gradients up to float summation order; the padded batch is the
// one-part case.
//
// Algorithms are stateless apart from their config; not thread-safe only in
// that LibTorch modules passed in are not.
#ifndef MTMARL_WORKER_ALGOS_ALGORITHM_H_
#define MTMARL_WORKER_ALGOS_ALGORITHM_H_

#include <torch/torch.h>

#include <memory>
#include <string>
#include <utility>
#include <vector>

#include "absl/status/statusor.h"
#include "common/rng.h"
#include "jobspec/algo_config.h"
#include "worker/data/batch.h"
#include "worker/model/sable.h"

namespace mtmarl::algos {

// A training batch as tensors on the training device.
struct LossBatch {
  torch::Tensor obs;         // [B, T, N, O] float
  torch::Tensor actions;     // [B, T, N] int64
  torch::Tensor legal;       // [B, T, N, A] bool
  torch::Tensor rewards;     // [B, T, N] float
  torch::Tensor agent_mask;  // [B, T, N] float
  torch::Tensor terminated;  // [B, T] float, raw: step t ended the episode
  torch::Tensor truncated;   // [B, T] float, raw: step t hit the time limit
  torch::Tensor resets;      // [B, T] float, shifted: step t starts an episode
  // [B, K] float one-hot of each sequence's task (K = largest task index + 1).
  // Not a network input (the paper feeds no task ids); it groups the ICQ
  // softmaxes and the per-task means of the losses.
  torch::Tensor task_onehot;

  model::SableInputs inputs() const {
    return {obs, actions, legal, agent_mask, resets};
  }
};

// Validates the batch (sizes, action range, dataset actions legal for real
// agents) and copies it to `device`. INVALID_ARGUMENT names the field.
absl::StatusOr<LossBatch> MakeLossBatch(const data::Batch& batch,
                                        const torch::Device& device);

// Applies the update's agent permutation in place (docs/models.md, 'Losses') to
// every per-agent field. kAllSlots: one permutation of the N slots for the
// whole batch; kPadsLast: per sequence, real agents (agent_mask at t = 0)
// shuffled among themselves, pads kept after them; kNone: nothing.
void PermuteAgents(PermutationMode mode, Rng& rng, LossBatch* batch);

// Packed execution: the sequences of `batch` grouped by task, each group
// keeping only the agent slots that hold a real agent (agent_mask > 0 at some
// step) in at least one of its sequences, in slot order. Tasks with the same
// slot set share one part. Kept slots keep their relative order and every
// sequence of a task keeps the task's slot set, so the decoder's agent order
// and the ICQ softmax positions are those of the padded batch; dropped slots
// are pads in every sequence of the part. Rows keep their batch order within
// a part. Returns {batch} itself when nothing would be dropped. One host
// sync (the agent mask). With ModelConfig::zero_token_after_pad pads are
// visible and packing would change the loss: callers use the padded batch.
std::vector<LossBatch> PackByTask(const LossBatch& batch);

enum class ActionRule {
  kSamplePolicy,  // sample from the masked policy (Oryx; BC default)
  kGreedyPolicy,  // argmax of the masked policy
  kGreedyQ,       // argmax of the masked Q (CQL-Sable)
};
const char* ActionRuleName(ActionRule rule);

struct LossResult {
  torch::Tensor loss;  // scalar, differentiable
  // Detached scalar tensors (one host sync when the trainer reads them all).
  std::vector<std::pair<std::string, torch::Tensor>> metrics;
};

class Algorithm {
 public:
  virtual ~Algorithm() = default;
  virtual AlgorithmKind kind() const = 0;
  virtual bool needs_target() const = 0;
  virtual ActionRule default_action_rule() const = 0;
  // `target` is null iff !needs_target().
  LossResult Loss(model::SableNetImpl& online, model::SableNetImpl* target,
                  const LossBatch& batch) {
    return LossOfParts(online, target, {batch});
  }
  // The same loss over the parts of one batch (PackByTask; every sequence of
  // a task in one part, all parts with the same task_onehot width): the
  // network runs once per part, the reductions span all parts.
  virtual LossResult LossOfParts(model::SableNetImpl& online,
                                 model::SableNetImpl* target,
                                 const std::vector<LossBatch>& parts) = 0;
};

// INVALID_ARGUMENT if the model lacks a head the algorithm needs (Oryx: both;
// CQL: Q; BC: policy).
absl::StatusOr<std::unique_ptr<Algorithm>> MakeAlgorithm(
    const AlgoConfig& config, const model::ModelConfig& model);

// Implementations (one file each: oryx.cc, cql.cc, bc.cc).
std::unique_ptr<Algorithm> MakeOryx(const AlgoConfig& config,
                                    const model::ModelConfig& model);
std::unique_ptr<Algorithm> MakeCql(const AlgoConfig& config,
                                   const model::ModelConfig& model);
std::unique_ptr<Algorithm> MakeBc(const AlgoConfig& config,
                                  const model::ModelConfig& model);

// ---- shared loss pieces (used by the implementations and tests) ----

// sum(x * m) / max(sum(m), 1).
torch::Tensor MaskedMean(const torch::Tensor& x, const torch::Tensor& m);
// The same over parts: sum over parts of sum(x * m), divided once.
torch::Tensor MaskedMean(const std::vector<torch::Tensor>& x,
                         const std::vector<torch::Tensor>& m);

// The paper's multi-task objective, (1/M) sum over tasks of each task's
// loss: the masked mean of x within each task (`groups` [B, K] one-hot of
// the sequences' tasks, x and m [B, ...]), then the plain mean over the
// tasks that have at least one valid entry. One mean over all tokens would
// weigh an 8-agent task 4x a 2-agent one.
torch::Tensor TaskMaskedMean(const torch::Tensor& x, const torch::Tensor& m,
                             const torch::Tensor& groups);
// The same over parts (x[p], m[p], groups[p] of part p; every groups[p] has
// the same K): per-task sums and counts add up over the parts first.
torch::Tensor TaskMaskedMean(const std::vector<torch::Tensor>& x,
                             const std::vector<torch::Tensor>& m,
                             const std::vector<torch::Tensor>& groups);
// The largest element over all tensors of `x` (a scalar tensor).
torch::Tensor MaxOver(const std::vector<torch::Tensor>& x);

// ICQ weights: n_valid(pos) * softmax over the batch axis (dim 0) of x at
// every other index, invalid entries (m = 0) excluded and weighted 0.
torch::Tensor BatchSoftmaxWeights(const torch::Tensor& x,
                                  const torch::Tensor& m);
// The same within each group of sequences: `groups` [B, K] one-hot (a
// sequence's task), so sequence b is weighted n_valid_k(pos) * softmax over
// the valid sequences of its own task k only. Tasks with larger value or
// advantage scales then cannot take the weight of the others.
torch::Tensor BatchSoftmaxWeights(const torch::Tensor& x,
                                  const torch::Tensor& m,
                                  const torch::Tensor& groups);

// Mask of critic positions t < T-1: [B, T-1, N] (see header comment).
torch::Tensor TdMask(const LossBatch& batch);

// The critic loss at t < T-1 against targets y [B, T-1, N] for the data
// actions: HL-Gauss cross-entropy (q_logits defined) or 1/2 squared error on
// q_data. Returns the per-position loss [B, T-1, N].
torch::Tensor CriticLoss(const model::SableOutput& out,
                         const torch::Tensor& q_data, const torch::Tensor& y,
                         const torch::Tensor& actions,
                         const model::ModelConfig& model);

}  // namespace mtmarl::algos

#endif  // MTMARL_WORKER_ALGOS_ALGORITHM_H_

// File: worker/model/sable.h
//
// SableNet: the og-marl "OryxNetwork" (docs/models.md, 'Network') — a retention
// encoder over all agents of a step with temporal memory, an autoregressive
// decoder over agents (start token / previous agent's action, causal
// self-retention, cross-retention onto the encoder output), a policy head and a
// Q head (scalar or HL-Gauss categorical). Owns its parameters; not
// thread-safe.
//
// Two ways to run it:
//   * Forward: teacher-forced over a window [B, T, N] (training; chunkwise
//     retention, zero initial memory, resets from the shifted done flags);
//   * the recurrent API (InitialState / BeginStep / EncodeStep / DecodeAgent)
//     for execution, one env step and one agent at a time, O(1) memory per
//     team: 3 * L * H * h_s^2 floats.
// Both give the same numbers for the same inputs (tested).
//
// Padding: an agent row with zero observation and a zero action token
// contributes nothing to any other token; Forward builds the zero tokens from
// agent_mask. Padded slots may sit anywhere among the real ones (the
// per-update shuffle mixes them): the decoder token of a real agent is the
// action of the previous *real* agent of its step (the start token for the
// first real agent), exactly what execution feeds when it runs the real
// agents alone in that order. So real agents' outputs do not depend on where
// the pads are, or whether there are any (tested).
#ifndef MTMARL_WORKER_MODEL_SABLE_H_
#define MTMARL_WORKER_MODEL_SABLE_H_

#include <torch/torch.h>

#include <cstdint>
#include <vector>

#include "jobspec/model_config.h"
#include "worker/model/retention.h"

namespace mtmarl::model {

// float32 lowest: the value illegal actions' logits and Q values get
// (docs/models.md, 'Network'); softmax gives them exactly 0 and 0 * lowest =
// -0 (no NaN).
inline constexpr float kMaskedValue = -3.4028234663852886e38f;

struct SableInputs {
  torch::Tensor obs;      // [B, T, N, O] float
  torch::Tensor actions;  // [B, T, N] int64, dataset actions (teacher forcing)
  torch::Tensor legal;    // [B, T, N, A] bool
  torch::Tensor agent_mask;  // [B, T, N] float, 1 = real agent
  torch::Tensor resets;      // [B, T] float, 1 = step t starts a new episode
};

// The decoder's shifted action tokens of a window (teacher forcing): [B, T, N]
// int64, 0 = the start token, a + 1 = the previous real agent's action a, for
// every slot with agent_mask > 0; padded slots get 0 and *valid = 0 there
// (their embedding is zeroed). With agent_mask all ones this is the plain
// shift of og-marl Oryx.
// zero_after_pad: the pre-2026-12-20 rule (ModelConfig::zero_token_after_pad,
// an ablation): a real agent whose previous slot is a pad gets a zero token.
torch::Tensor ShiftedActionTokens(const torch::Tensor& actions,
                                  const torch::Tensor& agent_mask,
                                  torch::Tensor* valid,
                                  bool zero_after_pad = false);

struct SableOutput {
  torch::Tensor logits;    // [B, T, N, A] policy logits, illegal = kMaskedValue
  torch::Tensor q;         // [B, T, N, A] (expected) Q, illegal = kMaskedValue
  torch::Tensor q_raw;     // [B, T, N, A] (expected) Q without the mask
  torch::Tensor q_logits;  // [B, T, N, A, K] bin logits (HL-Gauss only)
};

// Recurrent memory, one [E, H, h_s, h_s] tensor per block for each of the
// three retentions (docs/models.md, 'Network').
struct SableState {
  std::vector<torch::Tensor> enc, dec_self, dec_cross;
};

class SwiGLUImpl : public torch::nn::Module {
 public:
  explicit SwiGLUImpl(int64_t dim);
  torch::Tensor forward(const torch::Tensor& x);
  torch::nn::Linear w_gate{nullptr}, w_lin{nullptr}, w_out{nullptr};
};
TORCH_MODULE(SwiGLU);

// Dense(D->D, bias) -> gelu -> RMSNorm -> Dense(D->out, bias).
class HeadImpl : public torch::nn::Module {
 public:
  HeadImpl(int64_t dim, int64_t out);
  torch::Tensor forward(const torch::Tensor& x);
  torch::nn::Linear hidden{nullptr}, out{nullptr};
  RMSNorm norm{nullptr};
};
TORCH_MODULE(Head);

class EncodeBlockImpl : public torch::nn::Module {
 public:
  EncodeBlockImpl(int64_t dim, int64_t heads, double decay_scaling);
  MultiScaleRetention retention{nullptr};
  RMSNorm norm1{nullptr}, norm2{nullptr};
  SwiGLU ffn{nullptr};
};
TORCH_MODULE(EncodeBlock);

class DecodeBlockImpl : public torch::nn::Module {
 public:
  DecodeBlockImpl(int64_t dim, int64_t heads, double decay_scaling);
  MultiScaleRetention self_retention{nullptr}, cross_retention{nullptr};
  RMSNorm norm1{nullptr}, norm2{nullptr}, norm3{nullptr};
  SwiGLU ffn{nullptr};
};
TORCH_MODULE(DecodeBlock);

class SableNetImpl : public torch::nn::Module {
 public:
  // REQUIRES: ValidateModelConfig(config).ok(). Parameters get LibTorch's
  // default init; call Initialize for the reference init.
  explicit SableNetImpl(const ModelConfig& config);

  const ModelConfig& config() const { return config_; }
  int64_t NumParameters() const;

  // The reference initialisation (docs/models.md, 'Network'), drawn from
  // mtmarl::Rng(seed): retention N(0, (1/D)^2), SwiGLU 0 (or Xavier if
  // !ffn_zero_init), W_obs, W_act and head layer 1 orthogonal(sqrt 2), head
  // outputs orthogonal(0.01), biases 0, norm scales 1.
  void Initialize(uint64_t seed);

  // Teacher-forced pass over a window. Heads not requested (or absent) are
  // left undefined in the output.
  SableOutput Forward(const SableInputs& in, bool need_policy = true,
                      bool need_q = true);

  // ---- recurrent execution ----
  SableState InitialState(int64_t batch, const torch::Device& device) const;
  // Start of an env step: decays every state by kappa and zeroes the states
  // of rows with reset = 1 ([E] float, or undefined for none).
  void BeginStep(SableState* state, const torch::Tensor& reset);
  // Encoder over all N agents of the step: obs [E, N, O] -> obs_rep [E, N, D].
  torch::Tensor EncodeStep(const torch::Tensor& obs, SableState* state);
  // Cross-retention queries of every block for all agents: [E, N, H, hs]
  // each (computed once per env step).
  std::vector<torch::Tensor> CrossQueries(const torch::Tensor& obs_rep);
  // One decoder token for agent i: token [E] int64 (0 = start token, a + 1 =
  // previous agent's action a); obs_rep_i [E, D]; cross_q: CrossQueries(...)
  // and agent i. Returns the decoder output u [E, D].
  torch::Tensor DecodeAgent(const torch::Tensor& token,
                            const torch::Tensor& obs_rep_i,
                            const std::vector<torch::Tensor>& cross_q,
                            int64_t agent, SableState* state);
  // Heads on decoder outputs u [..., D] (no action mask applied).
  torch::Tensor PolicyLogits(const torch::Tensor& u);
  // Q values [..., A]; with HL-Gauss the expectation over bins, and the bin
  // logits [..., A, K] go to *q_logits when non-null.
  torch::Tensor QValues(const torch::Tensor& u, torch::Tensor* q_logits);

  // The chunk (in env steps) Forward uses for a window of T steps, N agents.
  int64_t ChunkSteps(int64_t t_len, int64_t num_agents) const;

  const torch::Tensor& bin_centres() const { return bin_centres_; }

  RMSNorm obs_norm{nullptr}, enc_norm{nullptr}, dec_norm{nullptr};
  torch::nn::Linear obs_proj{nullptr}, act_proj{nullptr};
  torch::nn::ModuleList enc_blocks{nullptr}, dec_blocks{nullptr};
  Head policy_head{nullptr}, q_head{nullptr};

 private:
  torch::Tensor EmbedTokens(const torch::Tensor& token,
                            const torch::Tensor& valid);
  torch::Tensor Ffn(SwiGLU& ffn, const torch::Tensor& x);

  ModelConfig config_;
  torch::Tensor bin_centres_;  // [K] buffer (HL-Gauss)
};
TORCH_MODULE(SableNet);

}  // namespace mtmarl::model

#endif  // MTMARL_WORKER_MODEL_SABLE_H_

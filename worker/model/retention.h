// File: worker/model/retention.h
//
// Retention with temporal memory and episode resets (docs/models.md,
// 'Network'), in its three numerically equivalent forms:
//   * ParallelRetention: one chunk, the whole window at once (C x C decay
//     matrix built from per-step decays and reset flags) — the reference's
//     training form;
//   * ChunkwiseRetention: the window split into chunks of c env steps,
//     parallel inside a chunk and carrying the h_s x h_s state across chunks;
//   * the recurrent form, one env step (RecurrentStepAll, encoder: all N agents
//     of a step together) or one token (RecurrentStepOne, decoder) at a time,
//     with the per-step decay/reset applied by DecayStates.
// And MultiScaleRetention, the module of docs/models.md, 'Network' (per-head
// Q/K/V, GroupNorm with H groups per head, swish gate on the key input, output
// projection).
//
// Token layout: j = t*N + i (time-major, then agent). Reset flags are per env
// step in the shifted convention: resets[b][t] = 1 iff step t starts a new
// episode, i.e. memory from steps < t is dropped before step t.
//
// Functions are pure; modules are not thread-safe (LibTorch modules).
#ifndef MTMARL_WORKER_MODEL_RETENTION_H_
#define MTMARL_WORKER_MODEL_RETENTION_H_

#include <torch/torch.h>

#include <vector>

namespace mtmarl::model {

// kappa_h = s * (1 - exp(l_h)), l = linspace(ln 1/32, ln 1/512, H) (H = 1:
// ln 1/32). Float64 on CPU, shape [H].
torch::Tensor HeadDecays(int num_heads, double decay_scaling);

struct RetentionOut {
  torch::Tensor out;    // [B, H, T*N, hs]
  torch::Tensor state;  // [B, H, hs, hs], the state after the window
};

// q, k, v: [B, H, T*N, hs]; resets: [B, T] (0/1 float); decay: [H] (any
// float dtype, converted); state_in: [B, H, hs, hs] or undefined (= zeros).
// causal = decoder (token l <= j only); else the encoder's block form (all
// agents of a step see each other).
RetentionOut ParallelRetention(const torch::Tensor& q, const torch::Tensor& k,
                               const torch::Tensor& v,
                               const torch::Tensor& resets,
                               const torch::Tensor& decay, int64_t num_agents,
                               bool causal, const torch::Tensor& state_in);

// Same result, computed in chunks of `chunk_steps` env steps (T need not be a
// multiple; the last chunk is shorter). chunk_steps >= T is ParallelRetention.
RetentionOut ChunkwiseRetention(const torch::Tensor& q, const torch::Tensor& k,
                                const torch::Tensor& v,
                                const torch::Tensor& resets,
                                const torch::Tensor& decay, int64_t num_agents,
                                bool causal, const torch::Tensor& state_in,
                                int64_t chunk_steps);

// Start of an env step in the recurrent form: state *= kappa_h * (1 - reset).
// state: [E, H, hs, hs]; reset: [E] 0/1 float or undefined (no reset).
void DecayStates(torch::Tensor& state, const torch::Tensor& decay,
                 const torch::Tensor& reset);

// Encoder step: S += sum_i K_i^T V_i, then R_i = Q_i S. q, k, v: [E, H, N, hs].
// Returns R [E, H, N, hs]; updates `state` in place (functional update, so
// autograd works on it).
torch::Tensor RecurrentStepAll(const torch::Tensor& q, const torch::Tensor& k,
                               const torch::Tensor& v, torch::Tensor& state);

// Decoder token: S += K^T V, R = Q S. q, k, v: [E, H, hs]. Returns [E, H, hs].
torch::Tensor RecurrentStepOne(const torch::Tensor& q, const torch::Tensor& k,
                               const torch::Tensor& v, torch::Tensor& state);

// x / sqrt(mean(x^2) + 1e-6) * g (flax RMSNorm).
class RMSNormImpl : public torch::nn::Module {
 public:
  explicit RMSNormImpl(int64_t dim);
  torch::Tensor forward(const torch::Tensor& x);
  torch::Tensor scale;
};
TORCH_MODULE(RMSNorm);

// Multi-scale retention (docs/models.md, 'Network'). Parameters: W_q, W_k, W_v
// (per head, stored fused as D x D), W_g, W_o (D x D), GroupNorm scale/bias
// (h_s). The decay buffer is derived from the config (not a parameter).
class MultiScaleRetentionImpl : public torch::nn::Module {
 public:
  MultiScaleRetentionImpl(int64_t embed_dim, int64_t num_heads,
                          double decay_scaling);

  // Training form over a window: xk, xq, xv [B, T*N, D]; resets [B, T].
  // chunk_steps >= T (or 0) = one parallel chunk. Zero initial state.
  torch::Tensor Forward(const torch::Tensor& xk, const torch::Tensor& xq,
                        const torch::Tensor& xv, const torch::Tensor& resets,
                        int64_t num_agents, bool causal, int64_t chunk_steps);

  // Recurrent encoder step: x [E, N, D] is key, query and value. The caller
  // applies DecayStates at the start of the env step.
  torch::Tensor StepAll(const torch::Tensor& x, torch::Tensor& state);
  // Recurrent decoder token: kv [E, D] is key and value (and gate input);
  // q_proj [E, H, hs] is the already projected query (ProjectQuery).
  torch::Tensor StepOne(const torch::Tensor& kv, const torch::Tensor& q_proj,
                        torch::Tensor& state);
  // Recurrent decoder token of the self-retention: x [E, D] is key, query,
  // value and gate input.
  torch::Tensor StepOneSelf(const torch::Tensor& x, torch::Tensor& state);
  // Query projection [..., D] -> [..., H, hs].
  torch::Tensor ProjectQuery(const torch::Tensor& xq);

  int64_t embed_dim() const { return embed_dim_; }
  int64_t num_heads() const { return num_heads_; }
  int64_t head_size() const { return head_size_; }
  const torch::Tensor& decay() const { return decay_; }

  torch::nn::Linear w_q{nullptr}, w_k{nullptr}, w_v{nullptr}, w_g{nullptr},
      w_o{nullptr};
  torch::Tensor gn_scale, gn_bias;

 private:
  // GroupNorm with H groups on each head's h_s features, affine of size h_s
  // shared across heads (reference quirk, docs/models.md, 'Network'). r: [...,
  // H, hs] ->
  // [..., D].
  torch::Tensor GroupNormHeads(const torch::Tensor& r);
  torch::Tensor Finish(const torch::Tensor& gate_pre, const torch::Tensor& r);

  int64_t embed_dim_, num_heads_, head_size_;
  torch::Tensor decay_;  // [H] float32 buffer
};
TORCH_MODULE(MultiScaleRetention);

}  // namespace mtmarl::model

#endif  // MTMARL_WORKER_MODEL_RETENTION_H_

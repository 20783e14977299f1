// File: worker/model/sable_exec.h
//
// SableExecutor: fast recurrent execution (evaluation) of a SableNet on CPU.
// The same maths as SableNetImpl's recurrent API (InitialState / BeginStep /
// EncodeStep / CrossQueries / DecodeAgent + heads, docs/models.md, 'Network';
// docs/models.md, 'Evaluation'), restructured for throughput at every batch
// size E:
//   * a snapshot of the weights taken at Create: fused Q|K|V|G and K|V|G
//     matrices (the net's recurrent API concatenates them on every call), and
//     for the first decoder block two token tables, dec_norm(gelu(W_act row))
//     and its Q|K|V|G projection (an action token takes only A + 1 values, so
//     the first block's self-retention needs no GEMM per agent);
//   * every element-wise part (RMSNorm, GroupNorm + swish gate, GELU, the
//     rank-1 state update fused with the read-out q S in one pass over the
//     state, the per-step decay, masked softmax / argmax / inverse-CDF
//     sampling) as plain loops over executor-owned buffers; the GEMMs go
//     through LibTorch (mm_out / addmm_out into the same buffers);
//   * no allocation proportional to E per agent, no host sync: observations
//     and legal masks are read from, and actions written to, caller buffers.
// E = 1 runs the same code as E = 320, so "batched vs one at a time" compares
// like with like.
//
// Owns its weight snapshot, recurrent state and scratch; keeps no reference
// to the net (rebuild it after the weights change). Not thread-safe. CPU
// float32 only: Create refuses other devices (use the net's recurrent API).
#ifndef MTMARL_WORKER_MODEL_SABLE_EXEC_H_
#define MTMARL_WORKER_MODEL_SABLE_EXEC_H_

#include <torch/torch.h>

#include <cstdint>
#include <memory>
#include <vector>

#include "absl/status/statusor.h"
#include "jobspec/model_config.h"

namespace mtmarl::model {

class SableNetImpl;

// How an agent's action is chosen from its decoder output.
enum class ExecActionRule {
  kSamplePolicy,  // inverse-CDF sample of the masked policy
  kGreedyPolicy,  // argmax of the masked policy logits
  kGreedyQ,       // argmax of the masked (expected) Q
};

// One env step's caller-owned buffers. Row k of the executor reads the env
// instance source_rows[k]: its agent i's observation at
// obs + source_rows[k] * obs_row_stride + i * O, its legal mask (nonzero =
// legal) at legal + source_rows[k] * legal_row_stride + i * A, and its
// action goes to actions[source_rows[k] * action_row_stride + i].
struct ExecStepIo {
  const float* obs = nullptr;
  int64_t obs_row_stride = 0;
  const uint8_t* legal = nullptr;
  int64_t legal_row_stride = 0;
  const int* source_rows = nullptr;  // [rows()]
  // kSamplePolicy only: uniforms in (0, 1], agent-major: agent i of row k
  // uses uniforms[i * rows() + k].
  const float* uniforms = nullptr;
  int32_t* actions = nullptr;
  int64_t action_row_stride = 0;
  // Optional: the values each action was chosen from, before masking
  // (policy logits, or expected Q for kGreedyQ), [rows(), N, A] densely.
  float* values = nullptr;
};

class SableExecutor {
 public:
  // Snapshots `net`'s weights for teams of `num_agents` agents and at most
  // `capacity` rows. INVALID_ARGUMENT if the net is not on the CPU in
  // float32, or num_agents / capacity < 1.
  static absl::StatusOr<std::unique_ptr<SableExecutor>> Create(
      SableNetImpl& net, int64_t num_agents, int64_t capacity);

  // Starts `rows` (<= capacity) fresh teams: zero memory.
  void Reset(int64_t rows);
  int64_t rows() const { return rows_; }
  // Keeps the rows `keep` (strictly increasing indices into the current
  // rows), in that order; the others' memory is dropped.
  void KeepRows(const std::vector<int64_t>& keep);

  // One env step of every row: decays the memory, encodes the N agents,
  // decodes them autoregressively (agent 0 gets the start token, agent i
  // the action chosen for agent i - 1) and writes the chosen actions.
  void Step(const ExecStepIo& io, ExecActionRule rule);

 private:
  struct Retention {
    torch::Tensor w_fused;  // [4D, D] (Q|K|V|G) or [3D, D] (K|V|G)
    torch::Tensor w_q;      // [D, D], cross-retention only
    torch::Tensor w_o;      // [D, D]
    std::vector<float> gn_scale, gn_bias, kappa;
  };
  struct Block {
    Retention enc, self, cross;
    std::vector<float> enc_norm1, enc_norm2;
    std::vector<float> dec_norm1, dec_norm2, dec_norm3;
    torch::Tensor enc_ffn[3], dec_ffn[3];  // gate, lin, out (if computed)
  };
  struct HeadW {
    torch::Tensor w1, b1, w2, b2;
    std::vector<float> norm;
    int64_t out = 0;
  };

  SableExecutor() = default;
  void RunHeadAndChoose(const ExecStepIo& io, ExecActionRule rule,
                        int64_t agent);
  void Ffn(const torch::Tensor* w, float* x, int64_t rows);

  ModelConfig config_;
  int64_t n_ = 0, cap_ = 0, rows_ = 0, d_ = 0, h_ = 0, hs_ = 0;
  int64_t o_ = 0, a_ = 0;
  std::vector<float> obs_norm_, enc_norm_, dec_norm_;
  torch::Tensor obs_proj_;                   // [D, O]
  std::vector<float> token_u_, token_qkvg_;  // [A + 1, D], [A + 1, 4D]
  std::vector<Block> blocks_;
  HeadW policy_, q_;
  std::vector<float> bin_centres_;

  // Recurrent memory, [cap, H, hs, hs] per block and retention.
  std::vector<std::vector<float>> s_enc_, s_self_, s_cross_;
  // Scratch.
  std::vector<float> x_obs_;  // [cap * N, O]
  std::vector<float> rep_;    // [cap * N, D] encoder output
  std::vector<float> enc_x_, enc_p_, enc_r_, enc_t_;  // [cap*N, D|4D|D|D]
  std::vector<std::vector<float>> cross_q_;           // per block [cap*N, D]
  std::vector<float> u_, p_, r_, t_, x1_, kvg_;       // decoder, per row
  std::vector<float> head_h_, head_out_;  // [cap, D], [cap, A*K] (HL-Gauss)
  std::vector<float> vals_, cdf_;         // [cap, A], [A]
  std::vector<int64_t> token_;            // [cap]
};

}  // namespace mtmarl::model

#endif  // MTMARL_WORKER_MODEL_SABLE_EXEC_H_

// File: jobspec/model_config.h
//
// ModelConfig: every shape and switch of the Sable / Oryx network
// (docs/models.md, 'Network'), plus its JSON form (stored in checkpoints so a
// checkpoint names the architecture it was trained with) and the closed-form
// parameter count (docs/models.md, 'Network'). Plain data, no LibTorch; safe to
// copy and share.
#ifndef MTMARL_JOBSPEC_MODEL_CONFIG_H_
#define MTMARL_JOBSPEC_MODEL_CONFIG_H_

#include <cstdint>
#include <string>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "nlohmann/json.hpp"

namespace mtmarl::model {

// The value head on the decoder output.
enum class QHeadKind {
  kNone,     // no Q head (BC-Sable)
  kScalar,   // A outputs, one scalar Q per action (plain MSE ablation)
  kHlGauss,  // A*K logits, a categorical over K bins per action (paper)
};
const char* QHeadKindName(QHeadKind kind);  // "none" | "scalar" | "hl_gauss"
absl::StatusOr<QHeadKind> ParseQHeadKind(const std::string& name);

struct ModelConfig {
  // Per-agent input width O (padded family layout, agent id included when on)
  // and action count A (padded). Set from the FamilyLayout; no default.
  int obs_width = 0;
  int num_actions = 0;
  // Network size, the sweep file's `model.embed_dim`, `model.heads` and
  // `model.blocks` (docs/sweep-file.md, 'Keys'). Defaults: the paper's
  // 512 / 4 / 1; tests and the CPU scale set a smaller embed_dim.
  int embed_dim = 512;  // D; must be divisible by heads^2 (GroupNorm)
  int heads = 4;        // H
  int blocks = 1;       // L
  // Retention decay scaling s, kappa_h = s (1 - exp(l_h)) (docs/models.md,
  // 'Network'). Paper and Mava Sable: 0.8 (og-marl config: 0.5).
  double decay_scaling = 0.8;
  bool policy_head = true;  // false only if an algorithm never reads it
  QHeadKind q_head = QHeadKind::kHlGauss;
  // HL-Gauss (docs/models.md, 'Losses'): bins K, support [value_min, value_max]
  // (per env, from Task::value_min/value_max), sigma = sigma_ratio * bin width.
  int hl_gauss_bins = 51;
  double value_min = -1.0;
  double value_max = 1.0;
  double hl_gauss_sigma_ratio = 0.75;
  // The reference initialises every SwiGLU matrix to zero, which makes the FFN
  // output and its gradients exactly zero forever (docs/models.md, 'Network').
  // true (default): keep the parameters (they count, docs/models.md, 'Network')
  // but skip computing the FFN — bit-identical to computing it. false: "fixed"
  // variant, Xavier-normal init, FFN computed (deviates from the reference).
  bool ffn_zero_init = true;
  // Training retention chunk, in env steps (docs/models.md, 'Network'). 0 =
  // automatic: the whole window as one chunk (the reference) when T*N <= 256
  // tokens, else the largest divisor c of T with c*N <= 256 (chunkwise form,
  // same maths, O(T c N^2) memory instead of O(T^2 N^2)).
  int chunk_steps = 0;
  // Ablation only (measures the decoder-token fix): true = the rule before
  // 2026-12-20, a real agent right after a padded slot gets an all-zero
  // token instead of the previous real agent's action. Training only;
  // execution always feeds the previous real agent's action.
  bool zero_token_after_pad = false;
};

// The checks on what a job (sweep cell, mttrain file) sets: sizes, the
// GroupNorm divisibility, decay and HL-Gauss ranges. Errors are
// jobspec::KeyError naming the key ("model.embed_dim"). Run at submit.
absl::Status ValidateModelSettings(const ModelConfig& config);
// ValidateModelSettings plus the widths that come from the family layout
// (obs_width, num_actions > 0). Run before building a network.
absl::Status ValidateModelConfig(const ModelConfig& config);
nlohmann::json ModelConfigToJson(const ModelConfig& config);
// The JSON keys are the field names (the sweep file's names). Unknown keys
// are an error (so typos do not silently fall back to defaults); missing
// keys keep their defaults. Checkpoints written before the names were
// unified (num_heads, num_blocks) are read through
// jobspec/legacy_keys.h.
absl::StatusOr<ModelConfig> ModelConfigFromJson(const nlohmann::json& json);

// Q-head output width A_q: A*K (HL-Gauss), A (scalar), 0 (none).
int QHeadOutputs(const ModelConfig& config);

// The closed form of docs/models.md, 'Network' generalised to optional heads:
//   (21L+2) D^2 + D (O + 2A + A_q + 7) + 5 L D + 6 L D/H + O + A + A_q
// for both heads; each missing head removes D^2 + 2D + D*out + out.
int64_t ExpectedParameterCount(const ModelConfig& config);

}  // namespace mtmarl::model

#endif  // MTMARL_JOBSPEC_MODEL_CONFIG_H_

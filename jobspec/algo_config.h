// File: jobspec/algo_config.h
//
// AlgoConfig: which offline MARL loss trains the Sable network and its
// hyperparameters (docs/models.md, 'Losses'; docs/sweep-file.md, 'Keys'), with
// the paper's defaults, plus the agent-permutation mode (docs/models.md,
// 'Losses'). Plain data, no LibTorch.
#ifndef MTMARL_JOBSPEC_ALGO_CONFIG_H_
#define MTMARL_JOBSPEC_ALGO_CONFIG_H_

#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "nlohmann/json.hpp"

namespace mtmarl::algos {

enum class AlgorithmKind {
  kOryx,  // MT Oryx: sequential ICQ (docs/models.md, 'Losses')
  kCql,   // MT CQL-Sable (docs/models.md, 'Losses')
  kBc,    // MT BC-Sable (docs/models.md, 'Losses')
};
const char* AlgorithmName(AlgorithmKind kind);  // "oryx" | "cql" | "bc"
absl::StatusOr<AlgorithmKind> ParseAlgorithm(const std::string& name);

// How agent slots are shuffled before every update (docs/models.md, 'Losses').
enum class PermutationMode {
  kAllSlots,  // paper: one permutation per update over all N_max slots,
              // real and padded together (default)
  kPadsLast,  // per sequence, permute the real agents only; pads stay last
              // (padding exactly neutral, docs/models.md, 'Network')
  kNone,      // no shuffling (ablation "no masking and shuffling")
};
const char* PermutationName(
    PermutationMode mode);  // "all" | "pads_last" | "none"
absl::StatusOr<PermutationMode> ParsePermutation(const std::string& name);

struct AlgoConfig {
  AlgorithmKind kind = AlgorithmKind::kOryx;
  double gamma = 0.99;       // discount
  double tau = 0.005;        // Polyak rate of the target net, every update
  double value_temp = 1000;  // ICQ beta_v (Oryx)
  double policy_temp = 0.1;  // ICQ beta_p (Oryx)
  double critic_coef = 1.0;  // c_Q (Oryx)
  double cql_alpha = 10.0;   // CQL regulariser weight (paper)
  // CQL TD target: true = online argmax over legal actions, evaluated by the
  // target net (double Q, og-marl IQL+CQL); false = max over the target net.
  bool cql_double_q = true;
  PermutationMode permutation = PermutationMode::kAllSlots;
};

// JSON keys: "algorithm" (the name) and the field names, which are the
// sweep file's `train.*` names (gamma, tau, value_temp, ...). A sweep cell
// writes the hyperparameters under `train`; jobspec/train_config.h splits
// that section between this struct and TrainConfig.
nlohmann::json AlgoConfigToJson(const AlgoConfig& config);
// Missing keys keep defaults; unknown keys and bad values are errors
// (jobspec::KeyError, paths "train.<key>", "algorithm").
absl::StatusOr<AlgoConfig> AlgoConfigFromJson(const nlohmann::json& json);
// The hyperparameter keys (the JSON keys other than "algorithm").
const std::vector<std::string>& AlgoConfigKeys();

}  // namespace mtmarl::algos

#endif  // MTMARL_JOBSPEC_ALGO_CONFIG_H_

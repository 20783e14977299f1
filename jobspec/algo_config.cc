#include "jobspec/algo_config.h"

#include <algorithm>
#include <utility>
#include <vector>

#include "absl/strings/str_cat.h"
#include "common/status_macros.h"
#include "jobspec/key_error.h"

namespace mtmarl::algos {

using jobspec::KeyError;

const char* AlgorithmName(AlgorithmKind kind) {
  switch (kind) {
    case AlgorithmKind::kOryx:
      return "oryx";
    case AlgorithmKind::kCql:
      return "cql";
    case AlgorithmKind::kBc:
      return "bc";
  }
  return "?";
}

absl::StatusOr<AlgorithmKind> ParseAlgorithm(const std::string& name) {
  if (name == "oryx" || name == "mt_oryx") return AlgorithmKind::kOryx;
  if (name == "cql" || name == "cql_sable" || name == "mt_cql_sable") {
    return AlgorithmKind::kCql;
  }
  if (name == "bc" || name == "bc_sable" || name == "mt_bc_sable") {
    return AlgorithmKind::kBc;
  }
  return KeyError("algorithm",
                  absl::StrCat("unknown algorithm '", name,
                               "'; expected one of oryx (MT Oryx), cql (MT "
                               "CQL-Sable), bc (MT BC-Sable)"));
}

const char* PermutationName(PermutationMode mode) {
  switch (mode) {
    case PermutationMode::kAllSlots:
      return "all";
    case PermutationMode::kPadsLast:
      return "pads_last";
    case PermutationMode::kNone:
      return "none";
  }
  return "?";
}

absl::StatusOr<PermutationMode> ParsePermutation(const std::string& name) {
  if (name == "all") return PermutationMode::kAllSlots;
  if (name == "pads_last") return PermutationMode::kPadsLast;
  if (name == "none") return PermutationMode::kNone;
  return absl::InvalidArgumentError(absl::StrCat(
      "unknown permutation '", name, "'; expected all, pads_last or none"));
}

nlohmann::json AlgoConfigToJson(const AlgoConfig& c) {
  return nlohmann::json{{"algorithm", AlgorithmName(c.kind)},
                        {"gamma", c.gamma},
                        {"tau", c.tau},
                        {"value_temp", c.value_temp},
                        {"policy_temp", c.policy_temp},
                        {"critic_coef", c.critic_coef},
                        {"cql_alpha", c.cql_alpha},
                        {"cql_double_q", c.cql_double_q},
                        {"permutation", PermutationName(c.permutation)}};
}

const std::vector<std::string>& AlgoConfigKeys() {
  static const std::vector<std::string> keys = {
      "gamma",       "tau",       "value_temp",   "policy_temp",
      "critic_coef", "cql_alpha", "cql_double_q", "permutation"};
  return keys;
}

absl::StatusOr<AlgoConfig> AlgoConfigFromJson(const nlohmann::json& j) {
  if (!j.is_object()) {
    return absl::InvalidArgumentError("algorithm config must be an object");
  }
  RETURN_IF_ERROR(
      jobspec::CheckKnownKeys(j, "train", AlgoConfigKeys(), {"algorithm"}));
  AlgoConfig c;
  std::string at = "algorithm";
  try {
    if (j.contains("algorithm")) {
      auto kind = ParseAlgorithm(j.at("algorithm").get<std::string>());
      if (!kind.ok()) return kind.status();
      c.kind = *kind;
    }
    at = "train.permutation";
    if (j.contains("permutation")) {
      auto mode = ParsePermutation(j.at("permutation").get<std::string>());
      if (!mode.ok()) return KeyError(at, mode.status().message());
      c.permutation = *mode;
    }
    for (const auto& [key, field] :
         std::vector<std::pair<const char*, double*>>{
             {"gamma", &c.gamma},
             {"tau", &c.tau},
             {"value_temp", &c.value_temp},
             {"policy_temp", &c.policy_temp},
             {"critic_coef", &c.critic_coef},
             {"cql_alpha", &c.cql_alpha}}) {
      at = absl::StrCat("train.", key);
      *field = j.value(key, *field);
    }
    at = "train.cql_double_q";
    c.cql_double_q = j.value("cql_double_q", c.cql_double_q);
  } catch (const nlohmann::json::exception& e) {
    return KeyError(at, absl::StrCat("wrong value type: ", e.what()));
  }
  if (!(c.gamma >= 0 && c.gamma <= 1)) {
    return KeyError("train.gamma", "must be in [0, 1]");
  }
  if (!(c.tau > 0 && c.tau <= 1)) {
    return KeyError("train.tau", "must be in (0, 1]");
  }
  if (!(c.value_temp > 0)) return KeyError("train.value_temp", "must be > 0");
  if (!(c.policy_temp > 0)) {
    return KeyError("train.policy_temp", "must be > 0");
  }
  if (!(c.critic_coef >= 0)) {
    return KeyError("train.critic_coef", "must be >= 0");
  }
  if (!(c.cql_alpha >= 0)) return KeyError("train.cql_alpha", "must be >= 0");
  return c;
}

}  // namespace mtmarl::algos

#include "worker/algos/algo_config.h"

#include <set>

#include "absl/strings/str_cat.h"

namespace mtmarl::algos {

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
  return absl::InvalidArgumentError(
      absl::StrCat("unknown algorithm '", name,
                   "'; expected one of oryx (MT Oryx), cql (MT CQL-Sable), bc "
                   "(MT BC-Sable)"));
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
                        {"value_temperature", c.value_temperature},
                        {"policy_temperature", c.policy_temperature},
                        {"critic_coef", c.critic_coef},
                        {"cql_alpha", c.cql_alpha},
                        {"cql_double_q", c.cql_double_q},
                        {"permutation", PermutationName(c.permutation)}};
}

absl::StatusOr<AlgoConfig> AlgoConfigFromJson(const nlohmann::json& j) {
  if (!j.is_object()) {
    return absl::InvalidArgumentError("algorithm config must be an object");
  }
  static const std::set<std::string> kKeys = {
      "algorithm",          "gamma",       "tau",       "value_temperature",
      "policy_temperature", "critic_coef", "cql_alpha", "cql_double_q",
      "permutation"};
  for (const auto& [key, value] : j.items()) {
    if (!kKeys.count(key)) {
      return absl::InvalidArgumentError(
          absl::StrCat("algorithm config: unknown key '", key, "'"));
    }
  }
  AlgoConfig c;
  try {
    if (j.contains("algorithm")) {
      auto kind = ParseAlgorithm(j.at("algorithm").get<std::string>());
      if (!kind.ok()) return kind.status();
      c.kind = *kind;
    }
    if (j.contains("permutation")) {
      auto mode = ParsePermutation(j.at("permutation").get<std::string>());
      if (!mode.ok()) return mode.status();
      c.permutation = *mode;
    }
    c.gamma = j.value("gamma", c.gamma);
    c.tau = j.value("tau", c.tau);
    c.value_temperature = j.value("value_temperature", c.value_temperature);
    c.policy_temperature = j.value("policy_temperature", c.policy_temperature);
    c.critic_coef = j.value("critic_coef", c.critic_coef);
    c.cql_alpha = j.value("cql_alpha", c.cql_alpha);
    c.cql_double_q = j.value("cql_double_q", c.cql_double_q);
  } catch (const nlohmann::json::exception& e) {
    return absl::InvalidArgumentError(
        absl::StrCat("algorithm config: wrong value type: ", e.what()));
  }
  if (!(c.gamma >= 0 && c.gamma <= 1)) {
    return absl::InvalidArgumentError(
        "algorithm config: gamma must be in [0, 1]");
  }
  if (!(c.tau > 0 && c.tau <= 1)) {
    return absl::InvalidArgumentError(
        "algorithm config: tau must be in (0, 1]");
  }
  if (!(c.value_temperature > 0) || !(c.policy_temperature > 0)) {
    return absl::InvalidArgumentError(
        "algorithm config: temperatures must be > 0");
  }
  return c;
}

}  // namespace mtmarl::algos

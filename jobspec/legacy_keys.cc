#include "jobspec/legacy_keys.h"

#include <utility>

namespace mtmarl::jobspec {

nlohmann::json UpgradeLegacyKeys(nlohmann::json config) {
  if (!config.is_object()) return config;
  static const std::pair<const char*, const char*> kRenamed[] = {
      {"num_heads", "heads"},
      {"num_blocks", "blocks"},
      {"num_updates", "updates"},
      {"learning_rate", "lr"},
      {"value_temperature", "value_temp"},
      {"policy_temperature", "policy_temp"}};
  for (const auto& [old_key, new_key] : kRenamed) {
    auto it = config.find(old_key);
    if (it == config.end() || config.contains(new_key)) continue;
    config[new_key] = *it;
    config.erase(old_key);
  }
  return config;
}

}  // namespace mtmarl::jobspec

// File: jobspec/legacy_keys.h
//
// Checkpoints written before the job vocabulary was unified (before
// 2026-12-23) store their model, algorithm and train configs under the old
// key names (num_heads, num_blocks, num_updates, learning_rate,
// value_temperature, policy_temperature). The checkpoint reader passes each
// stored config through UpgradeLegacyKeys so that those files still load
// and resume. Only for reading files; nothing writes the old names.
// Stateless; thread-safe.
#ifndef MTMARL_JOBSPEC_LEGACY_KEYS_H_
#define MTMARL_JOBSPEC_LEGACY_KEYS_H_

#include "nlohmann/json.hpp"

namespace mtmarl::jobspec {

// Returns `config` with every old key renamed to its current name (a key
// whose new name is also present is left for the parser to reject).
nlohmann::json UpgradeLegacyKeys(nlohmann::json config);

}  // namespace mtmarl::jobspec

#endif  // MTMARL_JOBSPEC_LEGACY_KEYS_H_

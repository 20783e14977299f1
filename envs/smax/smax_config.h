// File: envs/smax/smax_config.h
//
// SmaxConfig: every parameter of the marine-only SMAX environment (JaxMARL
// HeuristicEnemySMAX, docs/envs-smax.md, 'Behaviour'), with the paper's values
// as defaults, plus its JSON form (ToJson / FromJson, strict: unknown keys and
// values out of range are INVALID_ARGUMENT naming the field and the expected
// value). Plain data; thread-compatible.
#ifndef MTMARL_ENVS_SMAX_SMAX_CONFIG_H_
#define MTMARL_ENVS_SMAX_SMAX_CONFIG_H_

#include <array>
#include <string>

#include "absl/status/statusor.h"
#include "nlohmann/json.hpp"

namespace mtmarl::envs {

// Number of SMAX unit types (the one-hot width in observations).
inline constexpr int kSmaxNumUnitTypes = 6;
// Movement actions: 0 +y, 1 +x, 2 -y, 3 -x, 4 stop; 5 + k attacks target k.
inline constexpr int kSmaxNumMoveActions = 5;
inline constexpr int kSmaxStopAction = 4;
// Feature widths of the "unit_list" observation (7 + 6 and 4 + 6).
inline constexpr int kSmaxUnitFeatures = 7 + kSmaxNumUnitTypes;
inline constexpr int kSmaxOwnFeatures = 4 + kSmaxNumUnitTypes;

// Stats of one unit type (docs/envs-smax.md, 'Behaviour'). Speeds are per
// second of game time.
struct SmaxUnitType {
  std::string name;
  float speed = 0.f;         // distance per second (a tick is time_per_step s)
  float attack = 0.f;        // damage per shot
  float attack_range = 0.f;  // shots need distance < attack_range
  float sight_range = 0.f;   // observation needs distance < sight_range
  float radius = 0.f;        // push-apart radius
  float health = 0.f;        // maximum (and starting) health
  float weapon_cooldown = 0.f;  // base cooldown in seconds after a shot
};

// The six JaxMARL unit types in index order: marine, marauder, stalker,
// zealot, zergling, hydralisk (docs/envs-smax.md, 'Behaviour').
std::array<SmaxUnitType, kSmaxNumUnitTypes> DefaultSmaxUnitTypes();

struct SmaxConfig {
  int num_allies = 3;                // N, controlled agents (ally_0..N-1)
  int num_enemies = 3;               // M, heuristic enemies
  float map_width = 32.f;            // x extent; positions live in [0, w]
  float map_height = 32.f;           // y extent
  int world_steps_per_env_step = 8;  // ticks per env step
  float time_per_step = 1.f / 16.f;  // tick length dt in seconds
  int max_steps = 100;               // done when step >= max_steps before the
                                     // increment: up to max_steps + 1 steps
  float won_battle_bonus = 1.f;      // added to the ally reward on a win
  bool walls_cause_death = true;     // a coordinate <= 0 or >= map size kills
  bool see_enemy_actions = true;     // enemy prev move/attack are observed
  // false (default): legacy JaxMARL <= v0.1.0 (dead units move and take part
  // in push-apart; raw last_attack and cooldown features). true: JaxMARL HEAD
  // (commits d0c5a42, fc58928): only living units move / push, normalised
  // last_attack and cooldown features. docs/envs-smax.md, 'Behaviour'.
  bool head_semantics = false;
  bool enemy_shoots = true;  // heuristic enemies may attack
  std::string attack_mode =
      "closest";            // heuristic target choice: closest|random
  float spawn_noise = 2.f;  // spawn offsets ~ U(-noise, noise)^2
  // Unit stats by type index; every spawned unit has type 0 (marine).
  std::array<SmaxUnitType, kSmaxNumUnitTypes> unit_types =
      DefaultSmaxUnitTypes();
};

nlohmann::json SmaxConfigToJson(const SmaxConfig& config);

// Parses a config object at JSON path `where` (e.g. "config"). Absent keys
// keep SmaxConfig's defaults; present keys must have the right type and
// range; unknown keys are rejected.
absl::StatusOr<SmaxConfig> SmaxConfigFromJson(
    const nlohmann::json& json, const std::string& where = "config");

// Checks ranges and consistency; INVALID_ARGUMENT naming the field.
absl::Status ValidateSmaxConfig(const SmaxConfig& config);

}  // namespace mtmarl::envs

#endif  // MTMARL_ENVS_SMAX_SMAX_CONFIG_H_

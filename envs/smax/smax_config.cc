#include "envs/smax/smax_config.h"

#include "absl/strings/str_cat.h"
#include "common/status_macros.h"
#include "envs/core/json_util.h"

namespace mtmarl::envs {

std::array<SmaxUnitType, kSmaxNumUnitTypes> DefaultSmaxUnitTypes() {
  // name, speed, attack, attack_range, sight_range, radius, health, cooldown
  return {{
      {"marine", 3.15f, 9.f, 5.f, 9.f, 0.375f, 45.f, 0.61f},
      {"marauder", 2.25f, 10.f, 6.f, 10.f, 0.5625f, 125.f, 1.07f},
      {"stalker", 4.13f, 13.f, 6.f, 10.f, 0.625f, 160.f, 1.87f},
      {"zealot", 3.15f, 8.f, 2.f, 9.f, 0.5f, 150.f, 0.86f},
      {"zergling", 4.13f, 5.f, 2.f, 8.f, 0.375f, 35.f, 0.5f},
      {"hydralisk", 3.15f, 12.f, 5.f, 9.f, 0.625f, 80.f, 0.59f},
  }};
}

nlohmann::json SmaxConfigToJson(const SmaxConfig& c) {
  nlohmann::json types = nlohmann::json::array();
  for (const SmaxUnitType& t : c.unit_types) {
    types.push_back({{"name", t.name},
                     {"speed", t.speed},
                     {"attack", t.attack},
                     {"attack_range", t.attack_range},
                     {"sight_range", t.sight_range},
                     {"radius", t.radius},
                     {"health", t.health},
                     {"weapon_cooldown", t.weapon_cooldown}});
  }
  return {{"num_allies", c.num_allies},
          {"num_enemies", c.num_enemies},
          {"map_width", c.map_width},
          {"map_height", c.map_height},
          {"world_steps_per_env_step", c.world_steps_per_env_step},
          {"time_per_step", c.time_per_step},
          {"max_steps", c.max_steps},
          {"won_battle_bonus", c.won_battle_bonus},
          {"walls_cause_death", c.walls_cause_death},
          {"see_enemy_actions", c.see_enemy_actions},
          {"head_semantics", c.head_semantics},
          {"enemy_shoots", c.enemy_shoots},
          {"attack_mode", c.attack_mode},
          {"spawn_noise", c.spawn_noise},
          {"unit_types", types}};
}

absl::StatusOr<SmaxConfig> SmaxConfigFromJson(const nlohmann::json& j,
                                              const std::string& where) {
  namespace ju = json_util;
  RETURN_IF_ERROR(
      ju::CheckKeys(j, where,
                    {"num_allies", "num_enemies", "map_width", "map_height",
                     "world_steps_per_env_step", "time_per_step", "max_steps",
                     "won_battle_bonus", "walls_cause_death",
                     "see_enemy_actions", "head_semantics", "enemy_shoots",
                     "attack_mode", "spawn_noise", "unit_types"}));
  SmaxConfig c;
  RETURN_IF_ERROR(ju::OptInt(j, where, "num_allies", 1, 64, &c.num_allies));
  RETURN_IF_ERROR(ju::OptInt(j, where, "num_enemies", 1, 64, &c.num_enemies));
  RETURN_IF_ERROR(ju::OptFloat(j, where, "map_width", 1, 1e4, &c.map_width));
  RETURN_IF_ERROR(ju::OptFloat(j, where, "map_height", 1, 1e4, &c.map_height));
  RETURN_IF_ERROR(ju::OptInt(j, where, "world_steps_per_env_step", 1, 1000,
                             &c.world_steps_per_env_step));
  RETURN_IF_ERROR(
      ju::OptFloat(j, where, "time_per_step", 1e-6, 10, &c.time_per_step));
  RETURN_IF_ERROR(ju::OptInt(j, where, "max_steps", 0, 1000000, &c.max_steps));
  RETURN_IF_ERROR(ju::OptFloat(j, where, "won_battle_bonus", -1e6, 1e6,
                               &c.won_battle_bonus));
  RETURN_IF_ERROR(
      ju::OptBool(j, where, "walls_cause_death", &c.walls_cause_death));
  RETURN_IF_ERROR(
      ju::OptBool(j, where, "see_enemy_actions", &c.see_enemy_actions));
  RETURN_IF_ERROR(ju::OptBool(j, where, "head_semantics", &c.head_semantics));
  RETURN_IF_ERROR(ju::OptBool(j, where, "enemy_shoots", &c.enemy_shoots));
  RETURN_IF_ERROR(ju::OptString(j, where, "attack_mode", &c.attack_mode));
  RETURN_IF_ERROR(
      ju::OptFloat(j, where, "spawn_noise", 0, 1e4, &c.spawn_noise));
  if (j.contains("unit_types") && !j["unit_types"].is_null()) {
    const nlohmann::json& types = j["unit_types"];
    const std::string tw = ju::FieldPath(where, "unit_types");
    if (!types.is_array() ||
        types.size() != static_cast<size_t>(kSmaxNumUnitTypes)) {
      return absl::InvalidArgumentError(absl::StrCat(
          "field '", tw, "': expected array of ", kSmaxNumUnitTypes,
          " unit-type objects, got ", ju::Describe(types)));
    }
    for (int t = 0; t < kSmaxNumUnitTypes; ++t) {
      const std::string w = ju::IndexPath(tw, t);
      const nlohmann::json& o = types[t];
      SmaxUnitType& u = c.unit_types[t];
      RETURN_IF_ERROR(ju::CheckKeys(
          o, w,
          {"name", "speed", "attack", "attack_range", "sight_range", "radius",
           "health", "weapon_cooldown"}));
      RETURN_IF_ERROR(ju::OptString(o, w, "name", &u.name));
      RETURN_IF_ERROR(ju::OptFloat(o, w, "speed", 0, 1e4, &u.speed));
      RETURN_IF_ERROR(ju::OptFloat(o, w, "attack", 0, 1e6, &u.attack));
      RETURN_IF_ERROR(
          ju::OptFloat(o, w, "attack_range", 0, 1e4, &u.attack_range));
      RETURN_IF_ERROR(
          ju::OptFloat(o, w, "sight_range", 1e-6, 1e4, &u.sight_range));
      RETURN_IF_ERROR(ju::OptFloat(o, w, "radius", 0, 1e4, &u.radius));
      RETURN_IF_ERROR(ju::OptFloat(o, w, "health", 1e-6, 1e9, &u.health));
      RETURN_IF_ERROR(
          ju::OptFloat(o, w, "weapon_cooldown", 1e-6, 1e4, &u.weapon_cooldown));
    }
  }
  RETURN_IF_ERROR(ValidateSmaxConfig(c));
  return c;
}

absl::Status ValidateSmaxConfig(const SmaxConfig& c) {
  auto bad = [](const std::string& field, const std::string& expected,
                const std::string& got) {
    return absl::InvalidArgumentError(absl::StrCat(
        "field 'config.", field, "': expected ", expected, ", got ", got));
  };
  if (c.num_allies < 1 || c.num_allies > 64) {
    return bad("num_allies", "integer in [1, 64]", absl::StrCat(c.num_allies));
  }
  if (c.num_enemies < 1 || c.num_enemies > 64) {
    return bad("num_enemies", "integer in [1, 64]",
               absl::StrCat(c.num_enemies));
  }
  if (!(c.map_width >= 1.f) || !(c.map_height >= 1.f)) {
    return bad("map_width", "map_width and map_height >= 1",
               absl::StrCat(c.map_width, " x ", c.map_height));
  }
  if (c.world_steps_per_env_step < 1) {
    return bad("world_steps_per_env_step", "integer >= 1",
               absl::StrCat(c.world_steps_per_env_step));
  }
  if (!(c.time_per_step > 0.f)) {
    return bad("time_per_step", "number > 0", absl::StrCat(c.time_per_step));
  }
  if (c.max_steps < 0)
    return bad("max_steps", "integer >= 0", absl::StrCat(c.max_steps));
  if (c.attack_mode != "closest" && c.attack_mode != "random") {
    return bad("attack_mode", "\"closest\" or \"random\"",
               "\"" + c.attack_mode + "\"");
  }
  for (int t = 0; t < kSmaxNumUnitTypes; ++t) {
    const SmaxUnitType& u = c.unit_types[t];
    if (!(u.sight_range > 0.f) || !(u.health > 0.f) ||
        !(u.weapon_cooldown > 0.f) || u.speed < 0.f || u.attack < 0.f ||
        u.attack_range < 0.f || u.radius < 0.f) {
      return bad(
          absl::StrCat("unit_types[", t, "]"),
          "non-negative stats with sight_range, health, weapon_cooldown > 0",
          u.name);
    }
  }
  return absl::OkStatus();
}

}  // namespace mtmarl::envs

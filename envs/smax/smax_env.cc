#include "envs/smax/smax_env.h"

#include <algorithm>
#include <cmath>
#include <sstream>
#include <utility>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "common/logging.h"
#include "common/status_macros.h"
#include "envs/core/json_util.h"

namespace mtmarl::envs {
namespace {

// Unit vectors of the movement actions 0..3 (docs/envs-smax.md, 'Behaviour').
constexpr float kMoveX[4] = {0.f, 1.f, 0.f, -1.f};
constexpr float kMoveY[4] = {1.f, 0.f, -1.f, 0.f};

// Keeps ToJson floats readable and exact: floats widen to double exactly.
nlohmann::json Vec2(float x, float y) { return nlohmann::json::array({x, y}); }

}  // namespace

EnvSpec MakeSmaxSpec(const SmaxConfig& c) {
  EnvSpec spec;
  spec.family = "smax";
  spec.num_agents = c.num_allies;
  spec.obs_dim = kSmaxUnitFeatures * (c.num_allies - 1) +
                 kSmaxUnitFeatures * c.num_enemies + kSmaxOwnFeatures;
  spec.num_actions = kSmaxNumMoveActions + c.num_enemies;
  spec.time_limit = c.max_steps + 1;
  spec.blocks.push_back({"allies", c.num_allies - 1, kSmaxUnitFeatures,
                         std::vector<float>(kSmaxUnitFeatures, 0.f)});
  spec.blocks.push_back({"enemies", c.num_enemies, kSmaxUnitFeatures,
                         std::vector<float>(kSmaxUnitFeatures, 0.f)});
  spec.blocks.push_back(
      {"self", 1, kSmaxOwnFeatures, std::vector<float>(kSmaxOwnFeatures, 0.f)});
  return spec;
}

absl::StatusOr<std::unique_ptr<SmaxEnv>> SmaxEnv::Create(
    const SmaxConfig& config) {
  RETURN_IF_ERROR(ValidateSmaxConfig(config));
  auto env = std::make_unique<SmaxEnv>();
  env->Init(config);
  env->Seed(0, 0);
  env->Reset();
  return env;
}

void SmaxEnv::Init(const SmaxConfig& config) {
  config_ = config;
  spec_ = MakeSmaxSpec(config);
  n_ = config.num_allies;
  m_ = config.num_enemies;
  num_units_ = n_ + m_;
  const size_t u = num_units_;
  for (auto* v :
       {&px_,           &py_,        &health_,    &cooldown_, &prev_mx_,
        &prev_my_,      &tick_move_, &range_,     &sight_,    &radius_,
        &max_hp_,       &damage_,    &base_cd_,   &move_x_,   &move_y_,
        &new_x_,        &new_y_,     &damage_in_, &push_x_,   &push_y_,
        &health_before_}) {
    v->assign(u, 0.f);
  }
  alive_.assign(u, 1);
  type_.assign(u, 0);
  prev_attack_.assign(u, 0);
  attack_id_.assign(u, 0);
  attack_target_.assign(u, -1);
  default_tx_.assign(m_, 0.f);
  default_ty_.assign(m_, 0.f);
  last_attacked_.assign(m_, -1);
  enemy_actions_.assign(m_, kSmaxStopAction);
  scratch_idx_.assign(std::max(n_, m_), 0);
  shootable_.assign(n_, 0);
  sweep_order_.resize(num_units_);
  for (int u = 0; u < num_units_; ++u) sweep_order_[u] = u;
  RefreshUnitStats();
}

void SmaxEnv::RefreshUnitStats() {
  for (int u = 0; u < num_units_; ++u) {
    const SmaxUnitType& t = config_.unit_types[type_[u]];
    tick_move_[u] = t.speed * config_.time_per_step;
    range_[u] = t.attack_range;
    sight_[u] = t.sight_range;
    radius_[u] = t.radius;
    max_hp_[u] = t.health;
    damage_[u] = t.attack;
    base_cd_[u] = t.weapon_cooldown;
  }
  max_radius_ = 0.f;
  for (int u = 0; u < num_units_; ++u)
    max_radius_ = std::max(max_radius_, radius_[u]);
}

void SmaxEnv::Seed(uint64_t seed, uint64_t instance) {
  rng_.Seed(seed, instance);
}

void SmaxEnv::Reset() {
  const float cx[2] = {config_.map_width / 4.f, config_.map_width / 4.f * 3.f};
  const float cy = config_.map_height / 2.f;
  const float noise = config_.spawn_noise;
  for (int u = 0; u < num_units_; ++u) {
    const int team = u < n_ ? 0 : 1;
    px_[u] = cx[team] + rng_.UniformFloat(-noise, noise);
    py_[u] = cy + rng_.UniformFloat(-noise, noise);
    type_[u] = 0;
  }
  RefreshUnitStats();
  for (int u = 0; u < num_units_; ++u) {
    health_[u] = max_hp_[u];
    alive_[u] = 1;
    cooldown_[u] = 0.f;
    prev_mx_[u] = prev_my_[u] = 0.f;
    prev_attack_[u] = 0;
  }
  for (int e = 0; e < m_; ++e) {
    default_tx_[e] = default_ty_[e] = 0.f;
    last_attacked_[e] = -1;
  }
  step_ = 0;
  done_ = terminated_ = truncated_ = won_ = false;
  PushApart();
}

void SmaxEnv::PushApart() {
  // Sweep and prune: units sorted by (x, index) (insertion sort from the
  // previous order, which is nearly sorted; the result depends only on the
  // positions, so the float summation order is canonical), and only pairs
  // closer in x than the largest contact distance are examined. Pairs further
  // apart have overlap max(0, r / (d + 1e-6) - 1) = 0 and add nothing.
  const bool head = config_.head_semantics;
  int* order = sweep_order_.data();
  for (int a = 1; a < num_units_; ++a) {
    const int u = order[a];
    const float key = px_[u];
    int b = a - 1;
    while (b >= 0 &&
           (px_[order[b]] > key || (px_[order[b]] == key && order[b] > u))) {
      order[b + 1] = order[b];
      --b;
    }
    order[b + 1] = u;
  }
  float* __restrict x = px_.data();
  float* __restrict y = py_.data();
  float* __restrict fx = push_x_.data();
  float* __restrict fy = push_y_.data();
  const float* __restrict rad = radius_.data();
  const uint8_t* __restrict alive = alive_.data();
  const int units = num_units_;
  for (int i = 0; i < units; ++i) fx[i] = fy[i] = 0.f;
  const float reach = 2.f * max_radius_;
  for (int a = 0; a < units; ++a) {
    const int i = order[a];
    if (head && !alive[i]) continue;
    const float xi = x[i], yi = y[i], ri = rad[i];
    float sx = 0.f, sy = 0.f;
    for (int b = a + 1; b < units; ++b) {
      const int j = order[b];
      const float dx = xi - x[j];
      if (-dx >= reach) break;
      const float dy = yi - y[j];
      if (std::abs(dy) >= reach || (head && !alive[j])) continue;
      const float d2 = dx * dx + dy * dy;
      const float r = ri + rad[j];
      if (d2 >= r * r) continue;  // no overlap: r / (d + 1e-6) - 1 <= 0
      const float overlap = r / (std::sqrt(d2) + 1e-6f) - 1.f;
      if (overlap <= 0.f) continue;
      sx += dx * overlap;
      sy += dy * overlap;
      fx[j] -= dx * overlap;
      fy[j] -= dy * overlap;
    }
    fx[i] += sx;
    fy[i] += sy;
  }
  for (int i = 0; i < units; ++i) {
    x[i] += fx[i] * 0.5f;
    y[i] += fy[i] * 0.5f;
  }
}

void SmaxEnv::DecodeAction(int u, int a) {
  const int num_actions = kSmaxNumMoveActions + (u < n_ ? m_ : n_);
  if (a < 0 || a >= num_actions) a = kSmaxStopAction;
  if (a < kSmaxStopAction) {
    move_x_[u] = kMoveX[a];
    move_y_[u] = kMoveY[a];
  } else {
    move_x_[u] = move_y_[u] = 0.f;
  }
  if (a >= kSmaxNumMoveActions) {
    attack_id_[u] = a;
    const int k = a - kSmaxNumMoveActions;
    attack_target_[u] = u < n_ ? n_ + k : n_ - 1 - k;
  } else {
    attack_id_[u] = 0;
    attack_target_[u] = -1;
  }
}

void SmaxEnv::Step(absl::Span<const int32_t> actions, absl::Span<float> rewards,
                   StepResult* result) {
  if (done_) {
    StepInternal(actions, absl::Span<const int32_t>(), rewards, result);
    return;
  }
  ComputeHeuristicEnemyActions(absl::MakeSpan(enemy_actions_));
  StepInternal(actions, enemy_actions_, rewards, result);
}

void SmaxEnv::StepWithEnemyActions(absl::Span<const int32_t> ally_actions,
                                   absl::Span<const int32_t> enemy_actions,
                                   absl::Span<float> rewards,
                                   StepResult* result) {
  MT_CHECK(static_cast<int>(enemy_actions.size()) == m_);
  StepInternal(ally_actions, enemy_actions, rewards, result);
}

void SmaxEnv::StepInternal(absl::Span<const int32_t> ally_actions,
                           absl::Span<const int32_t> enemy_actions,
                           absl::Span<float> rewards, StepResult* result) {
  MT_CHECK(static_cast<int>(ally_actions.size()) == n_);
  MT_CHECK(static_cast<int>(rewards.size()) == n_);
  if (done_) {  // stays terminal until Reset()
    std::fill(rewards.begin(), rewards.end(), 0.f);
    *result = StepResult{0.f, terminated_, truncated_};
    return;
  }
  for (int i = 0; i < n_; ++i) DecodeAction(i, ally_actions[i]);
  for (int e = 0; e < m_; ++e) DecodeAction(n_ + e, enemy_actions[e]);
  std::copy(health_.begin(), health_.end(), health_before_.begin());

  const bool legacy = !config_.head_semantics;
  const float w = config_.map_width, h = config_.map_height,
              dt = config_.time_per_step;
  for (int tick = 0; tick < config_.world_steps_per_env_step; ++tick) {
    // 2.1: movement and shooting, all from the tick-start state.
    for (int u = 0; u < num_units_; ++u) {
      if (legacy || alive_[u]) {
        new_x_[u] = std::clamp(px_[u] + move_x_[u] * tick_move_[u], 0.f, w);
        new_y_[u] = std::clamp(py_[u] + move_y_[u] * tick_move_[u], 0.f, h);
      } else {
        new_x_[u] = px_[u];
        new_y_[u] = py_[u];
      }
      damage_in_[u] = 0.f;
    }
    for (int u = 0; u < num_units_; ++u) {
      const int t = attack_target_[u];
      bool valid =
          t >= 0 && t != u && alive_[u] && alive_[t] && cooldown_[u] <= 0.f;
      if (valid) {
        const float dx = px_[u] - px_[t], dy = py_[u] - py_[t];
        valid = std::sqrt(dx * dx + dy * dy) < range_[u];
      }
      if (valid) {
        damage_in_[t] += damage_[u];
        cooldown_[u] = base_cd_[u] + rng_.UniformFloat(-dt, 2.f * dt);
      } else {
        cooldown_[u] -= dt;
      }
    }
    // 2.2-2.4: damage, positions, walls, alive.
    for (int u = 0; u < num_units_; ++u) {
      float hp = std::max(health_[u] - damage_in_[u], 0.f);
      px_[u] = new_x_[u];
      py_[u] = new_y_[u];
      if (config_.walls_cause_death &&
          (px_[u] <= 0.f || py_[u] <= 0.f || px_[u] >= w || py_[u] >= h)) {
        hp = 0.f;
      }
      health_[u] = hp;
      alive_[u] = hp > 0.f;
    }
    // 2.5-2.6: push-apart, previous actions.
    PushApart();
  }
  for (int u = 0; u < num_units_; ++u) {
    prev_mx_[u] = move_x_[u];
    prev_my_[u] = move_y_[u];
    prev_attack_[u] = attack_id_[u];
  }

  bool allies_dead = true, enemies_dead = true;
  for (int i = 0; i < n_; ++i) allies_dead = allies_dead && !alive_[i];
  for (int e = n_; e < num_units_; ++e)
    enemies_dead = enemies_dead && !alive_[e];
  done_ = allies_dead || enemies_dead ||
          step_ >= config_.max_steps;  // before the increment
  ++step_;

  float damage_share = 0.f;
  for (int e = n_; e < num_units_; ++e) {
    damage_share += (health_[e] - health_before_[e]) / max_hp_[e];
  }
  float reward = std::abs(damage_share) / static_cast<float>(m_);
  if (enemies_dead && !allies_dead) reward += config_.won_battle_bonus;
  std::fill(rewards.begin(), rewards.end(), reward);

  terminated_ = allies_dead || enemies_dead;
  truncated_ = done_ && !terminated_;
  won_ = enemies_dead && !allies_dead;
  *result = StepResult{reward, terminated_, truncated_};
}

void SmaxEnv::ComputeHeuristicEnemyActions(absl::Span<int32_t> out) {
  MT_CHECK(static_cast<int>(out.size()) == m_);
  const float diag = std::sqrt(config_.map_width * config_.map_width +
                               config_.map_height * config_.map_height);
  const bool random_attack = config_.attack_mode == "random";
  for (int e = 0; e < m_; ++e) {
    const int u = n_ + e;
    // A dead enemy's observation is all zeros: own position (0, 0), type 0,
    // nothing visible (docs/envs-smax.md, 'Behaviour').
    const bool self_alive = alive_[u] != 0;
    const float ox = self_alive ? px_[u] : 0.f;
    const float oy = self_alive ? py_[u] : 0.f;
    const int type = self_alive ? type_[u] : 0;
    const float range = config_.unit_types[type].attack_range;
    const bool initial = default_tx_[e] == 0.f && default_ty_[e] == 0.f &&
                         last_attacked_[e] == -1;

    // Observed index k is ally n-1-k (the enemy view is reversed).
    int num_visible = 0, num_shootable = 0, closest = 0;
    float closest_dist = diag;
    for (int k = 0; k < n_; ++k) {
      const int a = n_ - 1 - k;
      shootable_[k] = 0;
      if (!self_alive || !alive_[a]) continue;
      const float dx = px_[a] - ox, dy = py_[a] - oy;
      const float dist = std::sqrt(dx * dx + dy * dy);
      if (!(dist < sight_[u])) continue;
      scratch_idx_[num_visible++] = a;
      if (dist < range) {
        shootable_[k] = 1;
        ++num_shootable;
        if (dist < closest_dist) {
          closest_dist = dist;
          closest = k;
        }
      }
    }
    int attack_k = closest;
    if (random_attack && num_shootable > 0) {
      int pick = static_cast<int>(rng_.Below(num_shootable));
      for (int k = 0; k < n_; ++k) {
        if (shootable_[k] && pick-- == 0) {
          attack_k = k;
          break;
        }
      }
    }
    if (last_attacked_[e] != -1 && shootable_[last_attacked_[e]])
      attack_k = last_attacked_[e];
    last_attacked_[e] = shootable_[attack_k] ? attack_k : -1;

    if (initial) {
      default_tx_[e] = config_.map_width - ox;
      default_ty_[e] = config_.map_height - oy;
    }
    float tx = default_tx_[e], ty = default_ty_[e];
    if (num_visible > 0) {
      const int a = scratch_idx_[rng_.Below(num_visible)];
      tx = px_[a];
      ty = py_[a];
    }
    const float vx = tx - ox, vy = ty - oy;
    int move = 0;
    float best = kMoveX[0] * vx + kMoveY[0] * vy;
    for (int d = 1; d < 4; ++d) {
      const float s = kMoveX[d] * vx + kMoveY[d] * vy;
      if (s > best) {
        best = s;
        move = d;
      }
    }
    out[e] = (num_shootable > 0 && config_.enemy_shoots)
                 ? kSmaxNumMoveActions + attack_k
                 : move;
  }
}

int SmaxEnv::enemy_sticky_target(int e) const {
  const int k = last_attacked_[e];
  return k < 0 ? -1 : n_ - 1 - k;
}

void SmaxEnv::WriteUnitObservationImpl(int i, float* out) const {
  const bool head = config_.head_semantics;
  const bool i_alive = alive_[i] != 0;
  const int i_team = i < n_ ? 0 : 1;
  const float sight = sight_[i];
  float* o = out;
  auto block = [&](int j) {
    std::fill(o, o + kSmaxUnitFeatures, 0.f);
    if (i_alive && alive_[j]) {
      const float dx = px_[j] - px_[i], dy = py_[j] - py_[i];
      if (std::sqrt(dx * dx + dy * dy) < sight) {
        o[0] = health_[j] / max_hp_[j];
        o[1] = dx / sight;
        o[2] = dy / sight;
        const bool see =
            (j < n_ ? 0 : 1) == i_team || config_.see_enemy_actions;
        if (see) {
          o[3] = prev_mx_[j];
          o[4] = prev_my_[j];
          const float max_action =
              static_cast<float>(kSmaxNumMoveActions + (j < n_ ? m_ : n_) - 1);
          o[5] = head ? static_cast<float>(prev_attack_[j]) / max_action
                      : static_cast<float>(prev_attack_[j]);
        }
        o[6] = head ? std::clamp(cooldown_[j] / base_cd_[j], 0.f, 1.f)
                    : cooldown_[j];
        o[7 + type_[j]] = 1.f;
      }
    }
    o += kSmaxUnitFeatures;
  };
  if (i < n_) {
    for (int j = 0; j < num_units_; ++j) {
      if (j != i) block(j);
    }
  } else {
    for (int j = num_units_ - 1; j >= 0; --j) {
      if (j != i) block(j);
    }
  }
  std::fill(o, o + kSmaxOwnFeatures, 0.f);
  if (i_alive) {
    o[0] = health_[i] / max_hp_[i];
    o[1] = px_[i] / config_.map_width;
    o[2] = py_[i] / config_.map_height;
    o[3] =
        head ? std::clamp(cooldown_[i] / base_cd_[i], 0.f, 1.f) : cooldown_[i];
    o[4 + type_[i]] = 1.f;
  }
}

void SmaxEnv::WriteUnitObservation(int unit, absl::Span<float> out) const {
  MT_CHECK(unit >= 0 && unit < num_units_);
  const int dim = kSmaxUnitFeatures * (num_units_ - 1) + kSmaxOwnFeatures;
  MT_CHECK(static_cast<int>(out.size()) == dim);
  WriteUnitObservationImpl(unit, out.data());
}

void SmaxEnv::WriteObservations(absl::Span<float> out) const {
  MT_CHECK(static_cast<int>(out.size()) == n_ * spec_.obs_dim);
  for (int i = 0; i < n_; ++i)
    WriteUnitObservationImpl(i, out.data() + i * spec_.obs_dim);
}

void SmaxEnv::WriteActionMasks(absl::Span<uint8_t> out) const {
  const int a = spec_.num_actions;
  MT_CHECK(static_cast<int>(out.size()) == n_ * a);
  for (int i = 0; i < n_; ++i) {
    uint8_t* row = out.data() + i * a;
    const uint8_t al = alive_[i];
    for (int d = 0; d < 4; ++d) row[d] = al;
    row[kSmaxStopAction] = 1;
    for (int k = 0; k < m_; ++k) {
      const int t = n_ + k;
      uint8_t ok = 0;
      if (al && alive_[t]) {
        const float dx = px_[t] - px_[i], dy = py_[t] - py_[i];
        ok = std::sqrt(dx * dx + dy * dy) < range_[i];
      }
      row[kSmaxNumMoveActions + k] = ok;
    }
  }
}

void SmaxEnv::WriteWorldState(absl::Span<float> out) const {
  MT_CHECK(static_cast<int>(out.size()) == world_state_dim());
  float* o = out.data();
  for (int u = 0; u < num_units_; ++u, o += kSmaxOwnFeatures) {
    std::fill(o, o + kSmaxOwnFeatures, 0.f);
    if (!alive_[u]) continue;
    o[0] = health_[u] / max_hp_[u];
    o[1] = px_[u];
    o[2] = py_[u];
    o[3] = cooldown_[u];
    o[4 + type_[u]] = 1.f;
  }
  for (int u = 0; u < num_units_; ++u) *o++ = u < n_ ? 0.f : 1.f;
  for (int u = 0; u < num_units_; ++u) *o++ = static_cast<float>(type_[u]);
}

EpisodeInfo SmaxEnv::episode_info() const {
  EpisodeInfo info;
  info.won = won_;
  return info;
}

nlohmann::json SmaxEnv::ToJson() const {
  nlohmann::json units = nlohmann::json::array();
  for (int u = 0; u < num_units_; ++u) {
    units.push_back({{"name", u < n_ ? absl::StrCat("ally_", u)
                                     : absl::StrCat("enemy_", u - n_)},
                     {"pos", Vec2(px_[u], py_[u])},
                     {"health", health_[u]},
                     {"alive", alive_[u] != 0},
                     {"type", type_[u]},
                     {"cooldown", cooldown_[u]},
                     {"prev_move", Vec2(prev_mx_[u], prev_my_[u])},
                     {"prev_attack", prev_attack_[u]}});
  }
  nlohmann::json heuristic = nlohmann::json::array();
  for (int e = 0; e < m_; ++e) {
    heuristic.push_back(
        {{"default_target", Vec2(default_tx_[e], default_ty_[e])},
         {"last_attacked", last_attacked_[e]}});
  }
  return {{"family", "smax"},
          {"config", SmaxConfigToJson(config_)},
          {"state",
           {{"step", step_},
            {"done", done_},
            {"rng", rng_.SerializeState()},
            {"units", units},
            {"heuristic", heuristic}}}};
}

absl::Status SmaxEnv::FromJson(const nlohmann::json& scenario) {
  namespace ju = json_util;
  RETURN_IF_ERROR(
      ju::CheckKeys(scenario, "", {"family", "task", "config", "state"}));
  std::string family, task;
  RETURN_IF_ERROR(ju::GetString(scenario, "", "family", &family));
  // "task" is informative (the common envelope); SMAX keeps its RNG in
  // state.rng.
  RETURN_IF_ERROR(ju::OptString(scenario, "", "task", &task));
  if (family != "smax") {
    return absl::InvalidArgumentError(absl::StrCat(
        "field 'family': expected \"smax\", got \"", family, "\""));
  }
  SmaxEnv next;
  if (scenario.contains("config") && !scenario["config"].is_null()) {
    ASSIGN_OR_RETURN(SmaxConfig config,
                     SmaxConfigFromJson(scenario["config"], "config"));
    next.Init(config);
  } else {
    next.Init(config_);
  }
  next.rng_ = rng_;
  const int n = next.n_, m = next.m_, total = next.num_units_;
  if (!scenario.contains("state")) {
    return absl::InvalidArgumentError(
        "field 'state': missing (expected an object)");
  }
  const nlohmann::json& st = scenario["state"];
  RETURN_IF_ERROR(ju::CheckKeys(st, "state",
                                {"step", "done", "rng", "units", "heuristic"}));
  RETURN_IF_ERROR(ju::OptInt(st, "state", "step", 0, 1000000000, &next.step_));
  RETURN_IF_ERROR(ju::OptBool(st, "state", "done", &next.done_));
  std::string rng_state;
  RETURN_IF_ERROR(ju::OptString(st, "state", "rng", &rng_state));
  if (!rng_state.empty()) {
    absl::Status s = next.rng_.RestoreState(rng_state);
    if (!s.ok()) {
      return absl::InvalidArgumentError(
          absl::StrCat("field 'state.rng': expected a state written by ToJson "
                       "(\"xoshiro256ss:...\"), got \"",
                       rng_state, "\": ", s.message()));
    }
  }
  if (!st.contains("units") || !st["units"].is_array() ||
      st["units"].size() != static_cast<size_t>(total)) {
    return absl::InvalidArgumentError(absl::StrCat(
        "field 'state.units': expected array of ", total, " units (", n,
        " allies then ", m, " enemies), got ",
        st.contains("units") ? ju::Describe(st["units"]) : "nothing"));
  }
  const float big = 1e6f;
  for (int u = 0; u < total; ++u) {
    const std::string w = ju::IndexPath("state.units", u);
    const nlohmann::json& o = st["units"][u];
    RETURN_IF_ERROR(ju::CheckKeys(o, w,
                                  {"name", "pos", "health", "alive", "type",
                                   "cooldown", "prev_move", "prev_attack"}));
    const std::string expected_name =
        u < n ? absl::StrCat("ally_", u) : absl::StrCat("enemy_", u - n);
    std::string name = expected_name;
    RETURN_IF_ERROR(ju::OptString(o, w, "name", &name));
    if (name != expected_name) {
      return absl::InvalidArgumentError(
          absl::StrCat("field '", w, ".name': expected \"", expected_name,
                       "\", got \"", name, "\""));
    }
    RETURN_IF_ERROR(
        ju::OptInt(o, w, "type", 0, kSmaxNumUnitTypes - 1, &next.type_[u]));
    const float max_hp = next.config_.unit_types[next.type_[u]].health;
    RETURN_IF_ERROR(
        ju::GetVec2(o, w, "pos", -big, big, &next.px_[u], &next.py_[u]));
    RETURN_IF_ERROR(ju::GetFloat(o, w, "health", 0, max_hp, &next.health_[u]));
    next.alive_[u] = next.health_[u] > 0.f;
    bool alive = next.alive_[u] != 0;
    RETURN_IF_ERROR(ju::OptBool(o, w, "alive", &alive));
    if (alive != (next.alive_[u] != 0)) {
      return absl::InvalidArgumentError(absl::StrCat(
          "field '", w, ".alive': expected ", next.alive_[u] ? "true" : "false",
          " (alive is health > 0), got ", alive ? "true" : "false"));
    }
    RETURN_IF_ERROR(
        ju::OptFloat(o, w, "cooldown", -big, big, &next.cooldown_[u]));
    RETURN_IF_ERROR(ju::OptVec2(o, w, "prev_move", -1, 1, &next.prev_mx_[u],
                                &next.prev_my_[u]));
    const int max_action = kSmaxNumMoveActions + (u < n ? m : n) - 1;
    RETURN_IF_ERROR(
        ju::OptInt(o, w, "prev_attack", 0, max_action, &next.prev_attack_[u]));
    if (next.prev_attack_[u] != 0 &&
        next.prev_attack_[u] < kSmaxNumMoveActions) {
      return absl::InvalidArgumentError(absl::StrCat(
          "field '", w, ".prev_attack': expected 0 or ", "integer in [5, ",
          max_action, "], got ", next.prev_attack_[u]));
    }
  }
  if (st.contains("heuristic") && !st["heuristic"].is_null()) {
    const nlohmann::json& hs = st["heuristic"];
    if (!hs.is_array() || hs.size() != static_cast<size_t>(m)) {
      return absl::InvalidArgumentError(
          absl::StrCat("field 'state.heuristic': expected array of ", m,
                       " enemy states, got ", ju::Describe(hs)));
    }
    for (int e = 0; e < m; ++e) {
      const std::string w = ju::IndexPath("state.heuristic", e);
      RETURN_IF_ERROR(
          ju::CheckKeys(hs[e], w, {"default_target", "last_attacked"}));
      RETURN_IF_ERROR(ju::OptVec2(hs[e], w, "default_target", -big, big,
                                  &next.default_tx_[e], &next.default_ty_[e]));
      RETURN_IF_ERROR(ju::OptInt(hs[e], w, "last_attacked", -1, n - 1,
                                 &next.last_attacked_[e]));
    }
  }
  next.RefreshUnitStats();
  bool allies_dead = true, enemies_dead = true;
  for (int i = 0; i < n; ++i) allies_dead = allies_dead && !next.alive_[i];
  for (int e = n; e < total; ++e)
    enemies_dead = enemies_dead && !next.alive_[e];
  next.terminated_ = next.done_ && (allies_dead || enemies_dead);
  next.truncated_ = next.done_ && !next.terminated_;
  next.won_ = next.done_ && enemies_dead && !allies_dead;
  *this = std::move(next);
  return absl::OkStatus();
}

std::string SmaxEnv::Render() const {
  // Map: one character per cell of a grid of at most 64 x 32 cells, y up.
  const int cols =
      std::min(64, std::max(1, static_cast<int>(std::ceil(config_.map_width))));
  const int rows = std::min(
      32, std::max(1, static_cast<int>(std::ceil(config_.map_height))));
  std::vector<std::string> grid(rows, std::string(cols, '.'));
  for (int u = 0; u < num_units_; ++u) {
    if (!alive_[u]) continue;
    int c = static_cast<int>(px_[u] / config_.map_width * cols);
    int r = static_cast<int>(py_[u] / config_.map_height * rows);
    c = std::clamp(c, 0, cols - 1);
    r = std::clamp(r, 0, rows - 1);
    char& cell = grid[rows - 1 - r][c];
    const char mark = u < n_ ? 'A' : 'E';
    cell = (cell == '.') ? mark : '*';
  }
  int allies_alive = 0, enemies_alive = 0;
  for (int u = 0; u < num_units_; ++u)
    (u < n_ ? allies_alive : enemies_alive) += alive_[u];
  std::ostringstream os;
  os << "smax " << n_ << "v" << m_ << " step " << step_ << "/"
     << config_.max_steps << (done_ ? (won_ ? " WON" : " DONE") : "")
     << "  allies alive " << allies_alive << "  enemies alive " << enemies_alive
     << "\n";
  os << "+" << std::string(cols, '-') << "+\n";
  for (const std::string& line : grid) os << "|" << line << "|\n";
  os << "+" << std::string(cols, '-') << "+\n";
  for (int u = 0; u < num_units_; ++u) {
    os << absl::StrFormat(
        "%-9s (%6.2f, %6.2f) hp %5.1f cd %5.2f%s\n",
        u < n_ ? absl::StrCat("ally_", u) : absl::StrCat("enemy_", u - n_),
        px_[u], py_[u], health_[u], cooldown_[u], alive_[u] ? "" : " dead");
  }
  return os.str();
}

}  // namespace mtmarl::envs

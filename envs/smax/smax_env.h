// File: envs/smax/smax_env.h
//
// SmaxEnv: the marine-only SMAX environment of JaxMARL's HeuristicEnemySMAX
// (docs/envs-smax.md, 'Behaviour') in C++. N allies are the agents; M enemies
// follow the built-in "closest" heuristic (docs/envs-smax.md, 'Behaviour').
// Continuous 32x32 map, coordinates (x, y), 8 world ticks per env step with
// simultaneous movement, shooting, wall deaths and push-apart. Legacy JaxMARL
// (<= v0.1.0) semantics by default, JaxMARL HEAD semantics with
// SmaxConfig::head_semantics (docs/envs-smax.md, 'Behaviour').
//
// Owns the full episode state, the heuristic enemies' state and its Rng; all
// buffers are sized at construction, so Step / Write* allocate nothing.
// Team reward (identical for every ally): damage share of the enemy team's
// max health plus won_battle_bonus on a win (docs/envs-smax.md, 'Behaviour').
//
// Thread-safety: not thread-safe; distinct instances are independent.
#ifndef MTMARL_ENVS_SMAX_SMAX_ENV_H_
#define MTMARL_ENVS_SMAX_SMAX_ENV_H_

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "absl/types/span.h"
#include "common/rng.h"
#include "envs/core/env.h"
#include "envs/smax/smax_config.h"

namespace mtmarl::envs {

// EnvSpec of a config: obs_dim 13(N-1) + 13M + 10, 5 + M actions, time_limit
// max_steps + 1 (the most env steps an episode can have, docs/envs-smax.md,
// 'Behaviour'), blocks "allies" (N-1 x 13), "enemies" (M x 13), "self" (1 x
// 10), zero pads.
EnvSpec MakeSmaxSpec(const SmaxConfig& config);

class SmaxEnv : public Env {
 public:
  // INVALID_ARGUMENT for an invalid config. The env is seeded (0, 0) and
  // Reset().
  static absl::StatusOr<std::unique_ptr<SmaxEnv>> Create(
      const SmaxConfig& config);

  const EnvSpec& spec() const override { return spec_; }
  void Seed(uint64_t seed, uint64_t instance) override;
  void Reset() override;
  // Enemies act by the heuristic, computed from the start-of-step state.
  void Step(absl::Span<const int32_t> actions, absl::Span<float> rewards,
            StepResult* result) override;
  void WriteObservations(absl::Span<float> out) const override;
  void WriteActionMasks(absl::Span<uint8_t> out) const override;
  int step_count() const override { return step_; }
  EpisodeInfo episode_info() const override;
  nlohmann::json ToJson() const override;
  absl::Status FromJson(const nlohmann::json& scenario) override;
  std::string Render() const override;
  std::unique_ptr<Env> Clone() const override {
    return std::make_unique<SmaxEnv>(*this);
  }

  // One env step with explicit enemy actions instead of the heuristic (for
  // hand-made scenarios and tests). `enemy_actions` has M entries in the
  // enemy action space (5 + N actions; 5 + k attacks ally N-1-k). The
  // heuristic's state (default targets, sticky targets) is left unchanged.
  // Out-of-range actions of either side are treated as stop (4).
  void StepWithEnemyActions(absl::Span<const int32_t> ally_actions,
                            absl::Span<const int32_t> enemy_actions,
                            absl::Span<float> rewards, StepResult* result);

  // The heuristic's actions for the current state, advancing its state and
  // drawing from the env RNG exactly as Step() would (Step = this + step).
  void ComputeHeuristicEnemyActions(absl::Span<int32_t> enemy_actions);

  // The "unit_list" observation of any unit u (allies 0..N-1, enemies
  // N..N+M-1) from that unit's own view (enemies see the reversed order).
  void WriteUnitObservation(int unit, absl::Span<float> out) const;
  // World state for a centralised critic, world_state_dim() = 12(N+M):
  // per unit [hp/maxhp, x, y, cooldown (raw), type one-hot] (zeros if dead),
  // then the team ids (0 ally, 1 enemy), then the type ids.
  int world_state_dim() const { return 12 * num_units_; }
  void WriteWorldState(absl::Span<float> out) const;

  // Read access to the state (experts, tests, tools). u in [0, N+M).
  const SmaxConfig& config() const { return config_; }
  int num_allies() const { return n_; }
  int num_enemies() const { return m_; }
  int num_units() const { return num_units_; }
  float x(int u) const { return px_[u]; }
  float y(int u) const { return py_[u]; }
  float health(int u) const { return health_[u]; }
  float max_health(int u) const { return max_hp_[u]; }
  bool alive(int u) const { return alive_[u] != 0; }
  float cooldown(int u) const { return cooldown_[u]; }
  int unit_type(int u) const { return type_[u]; }
  float attack_range(int u) const { return range_[u]; }
  float sight_range(int u) const { return sight_[u]; }
  int prev_attack(int u) const { return prev_attack_[u]; }
  // The ally that heuristic enemy e (0..M-1) attacked last and will keep
  // attacking while it is shootable, or -1.
  int enemy_sticky_target(int e) const;
  bool done() const { return done_; }

  // Constructs an unusable env; use Create(). Public for std::make_unique.
  SmaxEnv() = default;

 private:
  void Init(const SmaxConfig& config);
  void RefreshUnitStats();
  void PushApart();
  void StepInternal(absl::Span<const int32_t> ally_actions,
                    absl::Span<const int32_t> enemy_actions,
                    absl::Span<float> rewards, StepResult* result);
  void DecodeAction(int unit, int action);
  void WriteUnitObservationImpl(int unit, float* out) const;

  SmaxConfig config_;
  EnvSpec spec_;
  int n_ = 0, m_ = 0, num_units_ = 0;
  Rng rng_;

  // Unit state (index: allies then enemies).
  std::vector<float> px_, py_, health_, cooldown_, prev_mx_, prev_my_;
  std::vector<uint8_t> alive_;
  std::vector<int> type_, prev_attack_;
  // Per-unit stats looked up from the type (refreshed when types change).
  std::vector<float> tick_move_, range_, sight_, radius_, max_hp_, damage_,
      base_cd_;
  // Heuristic enemy state (index e = 0..M-1).
  std::vector<float> default_tx_, default_ty_;
  std::vector<int> last_attacked_;
  // Per-step scratch.
  std::vector<float> move_x_, move_y_, new_x_, new_y_, damage_in_, push_x_,
      push_y_, health_before_;
  std::vector<int> attack_id_, attack_target_, enemy_actions_, scratch_idx_;
  std::vector<uint8_t> shootable_;
  std::vector<int> sweep_order_;  // units by x, reused by PushApart
  float max_radius_ = 0.f;
  int step_ = 0;
  bool done_ = false;
  bool terminated_ = false;
  bool truncated_ = false;
  bool won_ = false;
};

}  // namespace mtmarl::envs

#endif  // MTMARL_ENVS_SMAX_SMAX_ENV_H_

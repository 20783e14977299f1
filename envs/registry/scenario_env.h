// File: envs/registry/scenario_env.h
//
// Family-level access to scenarios (docs/scenario-json.md) for tools that
// replay hand-written states (`mtenv reset/step/render`): build an env from
// any config its family accepts, not only a registered task's, and report
// the per-agent discounts the original environment would give.
//
// Stateless free functions; thread-safe (each call owns the env it builds).
#ifndef MTMARL_ENVS_REGISTRY_SCENARIO_ENV_H_
#define MTMARL_ENVS_REGISTRY_SCENARIO_ENV_H_

#include <memory>

#include "absl/status/statusor.h"
#include "absl/types/span.h"
#include "envs/core/env.h"
#include "nlohmann/json.hpp"

namespace mtmarl::envs {

// An env holding `scenario` (config and state), built by the family named in
// its "family" field with that family's own reader (LbfEnv::CreateFromScenario,
// RwareEnv::CreateFromJson, ConnectorEnv::CreateFromJson, SmaxEnv::FromJson
// on a default env). INVALID_ARGUMENT names the field and the expected value;
// an unknown or unbuilt family is an error on field 'family'.
absl::StatusOr<std::unique_ptr<Env>> CreateEnvFromScenario(
    const nlohmann::json& scenario);

// Per-agent discount of the last transition as the original environment
// reports it (docs/scenario-json.md, 'mtenv on scenarios'): LBF and RWARE
// (Jumanji) 0 for every agent once the episode ended, time limit included, else
// 1; Connector (Jumanji) 0 for all at the end, else 1 - done_k; SMAX (JaxMARL
// dones, Mava's discount) 0 for a dead ally or at the end, else 1. REQUIRES
// out.size() == num_agents.
void WriteUpstreamDiscounts(const Env& env, absl::Span<float> out);

// The scripted enemy side of an env (SMAX's heuristic enemies; none in the
// other families). Enemy e's actions are SMAX's enemy action space (0-3
// move, 4 stop, 5 + k attack ally N-1-k) and its observation is its own
// view (SmaxEnv::WriteUnitObservation of unit N + e).
int NumEnemies(const Env& env);       // 0 without an enemy side
int NumEnemyActions(const Env& env);  // 5 + N; 0 without an enemy side
int EnemyObservationDim(const Env& env);
// [NumEnemies, EnemyObservationDim] row-major.
void WriteEnemyObservations(const Env& env, absl::Span<float> out);

// In `enemy_actions`: "let the heuristic choose this enemy".
inline constexpr int32_t kHeuristicEnemyAction = -1;

// One step of an env with an enemy side, the enemies acting as
// `enemy_actions` says (NumEnemies entries, each an enemy action or
// kHeuristicEnemyAction). If any entry is kHeuristicEnemyAction the
// heuristic runs for every enemy exactly as in Env::Step (its state and RNG
// draws included) and the given entries replace its choices; with none, the
// heuristic's state is left unchanged. On return `enemy_actions` holds the
// actions applied (unchanged when the episode was already over).
// REQUIRES NumEnemies(env) > 0 and every entry valid.
void StepWithEnemyActions(Env& env, absl::Span<const int32_t> actions,
                          absl::Span<int32_t> enemy_actions,
                          absl::Span<float> rewards, StepResult* result);

}  // namespace mtmarl::envs

#endif  // MTMARL_ENVS_REGISTRY_SCENARIO_ENV_H_

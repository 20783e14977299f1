// File: envs/smax/smax_expert.h
//
// The scripted SMAX expert of spec envs.md §5.4, "hold, then focus fire": a
// centralised oracle over SmaxEnv's state (it downcasts the Env).
//   1. Hold (stop) until some enemy is within sight of some living ally.
//   2. Team target: the living enemy with the lowest (health, distance to the
//      allies' centroid).
//   3. Per ally: attack the team target if it is in range; else attack the
//      weakest enemy in range; else move in the cardinal direction that
//      closes on the team target.
//   4. Refinements: an ally with health <= retreat_health that a nearby
//      enemy is aiming at (the heuristic's sticky target) steps away from it
//      when its own weapon cannot fire during this step anyway; no move ends
//      within wall_margin of the border (walls kill).
// Deterministic (uses no randomness); every action is legal under the mask.
// Stateless across steps, so Reset() is a no-op. Not thread-safe (one per
// env instance, as every Policy).
#ifndef MTMARL_ENVS_SMAX_SMAX_EXPERT_H_
#define MTMARL_ENVS_SMAX_SMAX_EXPERT_H_

#include <memory>

#include "envs/core/policy.h"

namespace mtmarl::envs {

struct SmaxExpertConfig {
  bool retreat_hurt = true;    // refinement: hurt, targeted allies step back
  float retreat_health = 9.f;  // "hurt" = health <= this (one marine shot)
  float wall_margin = 2.f;     // never move to within this of the border
  bool advance = true;   // false: never move toward the target, only hold/shoot
  bool allocate = true;  // split ready shooters so that no shot is overkill
  bool pre_aim = false;  // aim at walking enemies about to enter range
};

// Acts STOP for every agent when the env is not a SmaxEnv.
std::unique_ptr<Policy> MakeSmaxExpert(const SmaxExpertConfig& config = {});

}  // namespace mtmarl::envs

#endif  // MTMARL_ENVS_SMAX_SMAX_EXPERT_H_

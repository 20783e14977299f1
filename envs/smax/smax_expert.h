// File: envs/smax/smax_expert.h
//
// The scripted SMAX expert (docs/envs-smax.md, 'Expert'), "hold, then focus
// fire": a centralised oracle over SmaxEnv's state (it downcasts the Env).
//   1. Hold until some enemy is within sight of some living ally; while
//      holding, allies further than gather_radius from the allies' centroid
//      step toward it (a tight ball engages with more shooters at once).
//   2. Team target: the living enemy with the lowest (health, distance to the
//      allies' centroid).
//   3. Per ally: attack the team target if it is in range; else attack the
//      weakest enemy in range; else move in the cardinal direction that
//      closes on the team target, as a line: an ally whose distance to the
//      target is within advance_slack of the closest ally's waits for the
//      others (unless all are that close), so nobody runs ahead alone. With
//      `allocate`, allies whose weapon fires during this step (cooldown <= 7
//      ticks) are split so that the shots planned on an enemy do not exceed its
//      health (no overkill, no idle shooter once the target dies mid-step).
//   4. Refinements (`retreat_hurt`): the expert predicts each heuristic
//      enemy's target this step (sticky target if still shootable, else the
//      closest shootable ally) and whether it can fire; an ally that is
//      aimed at steps directly away (cardinal) when (a) its health is
//      <= retreat_health and its own weapon cannot fire this step anyway, or
//      (b) the shots aimed at it would kill it and it can leave every
//      shooter's range before that shooter fires. No move ends within
//      wall_margin of the border (walls kill).
// Deterministic (uses no randomness); every action is legal under the mask.
// Stateless across steps, so Reset() is a no-op. Not thread-safe (one per
// env instance, as every Policy).
#ifndef MTMARL_ENVS_SMAX_SMAX_EXPERT_H_
#define MTMARL_ENVS_SMAX_SMAX_EXPERT_H_

#include <memory>

#include "envs/core/policy.h"

namespace mtmarl::envs {

struct SmaxExpertConfig {
  float gather_radius = 1.f;    // hold phase: close up to within this of the
                                // centroid (0 = plain stop)
  bool retreat_hurt = true;     // refinement: hurt, targeted allies step back
  float retreat_health = 27.f;  // "hurt" = health <= this (3 marine shots)
  float wall_margin = 2.f;      // never move to within this of the border
  bool advance = true;  // false: never move toward the target, only hold/shoot
  float advance_slack = 0.75f;  // advance as a line: the front rank (within
                                // this of the closest ally) waits (0 = off)
  bool allocate = true;  // split ready shooters so that no shot is overkill
  // Team-target rule (step 2). kWeakest: lowest (health, distance to the
  // allies' centroid), the rule of docs/envs-smax.md, 'Expert', and the
  // default. kClosest: lowest (distance, health). kMostInRange: most living
  // allies in range of it, then lowest (health, distance). The planner
  // (smax_planner.h) uses the other two as candidate variants.
  enum class TargetRule { kWeakest, kClosest, kMostInRange };
  TargetRule target_rule = TargetRule::kWeakest;
};

// Acts STOP for every agent when the env is not a SmaxEnv.
std::unique_ptr<Policy> MakeSmaxExpert(const SmaxExpertConfig& config = {});

}  // namespace mtmarl::envs

#endif  // MTMARL_ENVS_SMAX_SMAX_EXPERT_H_

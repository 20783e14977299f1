// File: envs/rware/rware_expert.h
//
// The scripted RWARE expert (docs/envs-rware.md, 'Expert'): a centralised
// oracle that assigns requested shelves to idle agents (greedy by distance) and
// plans each agent's whole delivery cycle -- walk under the shelf, TOGGLE_LOAD,
// drive to a goal, drive to a free shelf slot, TOGGLE_LOAD to drop, park there
// -- with prioritised space-time A* over (cell, direction, time) against a
// reservation table that holds every agent's future cells up to the time limit
// plus a "parked from t on, forever" mark at each plan's last cell.
//
// Safety rules (they make the plans collision-free under Jumanji's sequential
// semantics, docs/envs-rware.md, 'Rules'): an agent never enters a cell another
// agent occupies at the start of the step (no following, no swaps), nor one
// another agent occupies at the end of the step, and nobody may enter a cell
// right after its occupant leaves it. Loaded agents move only on highways plus
// their own pickup and drop slots (so FORWARD is never masked), and never NOOP
// on a shelf slot (they wait by turning, a quirk of docs/envs-rware.md,
// 'Rules').
//
// Deviations (e.g. the random actions of MakeQualityPolicy, or a state loaded
// from JSON) are detected by comparing every agent with its plan; a deviating
// agent is re-planned, and so is every agent whose reservation conflicts with
// it (cascade). Deterministic: no randomness is drawn.
//
// Owns its reservation table (about (T + 2) x H x W bytes) and search buffers.
// Not thread-safe; one expert per env instance.
#ifndef MTMARL_ENVS_RWARE_RWARE_EXPERT_H_
#define MTMARL_ENVS_RWARE_RWARE_EXPERT_H_

#include <memory>

#include "envs/core/policy.h"

namespace mtmarl::envs {

struct RwareExpertConfig {
  // Node expansions allowed per A* leg before it gives up (then the agent
  // waits and retries with exponential back-off).
  int max_expansions = 20000;
  // Planning horizon of one cycle in steps; 0 = 6 (H + W) + 60.
  int horizon = 0;
  // Largest back-off between retries of a failed plan, in steps.
  int max_backoff = 8;
  // Weighted A*: f = cost_weight * g + heuristic_weight * h. 1:1 (default)
  // finds a shortest plan; e.g. 2:3 expands about half the nodes on the dense
  // 32-agent maps for plans at most 1.5x longer (about 1-3% less return).
  int cost_weight = 1;
  int heuristic_weight = 1;
};

std::unique_ptr<Policy> MakeRwareExpert(const RwareExpertConfig& config = {});

}  // namespace mtmarl::envs

#endif  // MTMARL_ENVS_RWARE_RWARE_EXPERT_H_

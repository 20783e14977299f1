// File: envs/connector/connector_expert.h
//
// The scripted Connector expert (docs/envs-connector.md, 'Expert'):
// prioritised, vertex-disjoint shortest paths over the full state (a
// centralised oracle).
//
// Planning (at Reset, and again when the state leaves the plan):
//   1. Prioritised BFS: agents ordered by head-target Manhattan distance,
//      shortest first; each BFS avoids every head, trail, other agents'
//      targets and the cells reserved by earlier agents' paths.
//   2. If some agent gets no path: retry with the failed agent promoted to the
//      front (repeatedly), then a few deterministic shuffles; at step 0 the
//      generator's own walk solution is a further candidate (guaranteed
//      disjoint). The best candidate wins: most agents routed, then shortest
//      total length.
//   3. Improvement: each routed agent is re-routed by BFS around the others'
//      paths while that shortens it (and unrouted agents retry).
// Execution: every routed agent advances one cell along its path per step.
// Paths are disjoint, so no same-step conflicts happen. An agent left without
// a path walks itself into a dead end (never into a reserved cell) so that it
// becomes "done" and the episode can end early instead of running to T.
// If a move fails or an agent deviates (e.g. under MakeQualityPolicy), the
// deviating agents are re-routed around the others' plans; if that leaves one
// of them unrouted, a full re-plan is tried and kept if it routes more.
//
// The expert is a deterministic function of the env state: it never draws
// from the Rng passed to Act (its shuffles use a fixed internal seed).
// Not thread-safe; one expert per env instance.
#ifndef MTMARL_ENVS_CONNECTOR_CONNECTOR_EXPERT_H_
#define MTMARL_ENVS_CONNECTOR_CONNECTOR_EXPERT_H_

#include <cstdint>
#include <memory>
#include <vector>

#include "absl/types/span.h"
#include "common/rng.h"
#include "envs/connector/connector_env.h"
#include "envs/core/policy.h"

namespace mtmarl::envs {

struct ConnectorExpertConfig {
  // Orders tried when prioritised BFS leaves agents unrouted: promotions of
  // the first failed agent, then shuffled orders.
  int max_promotions = 16;
  int num_shuffles = 4;
  // Improvement rounds (re-route each agent around the others).
  int improvement_rounds = 3;
  // Use the generator's walk solution as a candidate at step 0.
  bool use_generator_solution = true;
};

class ConnectorExpert : public Policy {
 public:
  explicit ConnectorExpert(ConnectorExpertConfig config = {})
      : config_(config) {}

  void Reset(const Env& env) override;
  // REQUIRES: env is a ConnectorEnv (MT_CHECK).
  void Act(const Env& env, Rng& rng, absl::Span<int32_t> actions) override;

  // Introspection for tests: the planned path of `agent` from its current
  // head to its target (padded flat indices), empty when unrouted.
  std::vector<int> PlannedPath(int agent) const;
  int num_routed() const;
  int num_full_plans() const { return num_full_plans_; }

 private:
  struct Plan {
    std::vector<std::vector<int>>
        paths;  // per agent, head..target; empty = unrouted
    int routed = 0;
    int length = 0;  // total moves of routed agents
    bool BetterThan(const Plan& other) const {
      return routed != other.routed ? routed > other.routed
                                    : length < other.length;
    }
  };

  void Prepare(const ConnectorEnv& env);
  void FullPlan(const ConnectorEnv& env);
  // BFS from agent k's head to its target around real obstacles and cells
  // reserved by other agents. Fills `path` (head..target) on success.
  bool Route(const ConnectorEnv& env, int k, std::vector<int>* path);
  void Reserve(const std::vector<int>& path, int k);
  void Release(const std::vector<int>& path);
  Plan Prioritised(const ConnectorEnv& env, const std::vector<int>& order,
                   int* first_failed);
  void Improve(const ConnectorEnv& env, const std::vector<int>& order,
               Plan* plan);
  std::vector<int> ActiveByDistance(const ConnectorEnv& env) const;
  bool PlanStillValid(const ConnectorEnv& env, int k);
  int32_t TrapMove(const ConnectorEnv& env, int k) const;
  int32_t ActionTowards(const ConnectorEnv& env, int from, int to) const;

  ConnectorExpertConfig config_;
  int n_ = 0, cells_ = 0, last_step_ = -1;
  std::vector<std::vector<int>> paths_;  // current plan per agent
  std::vector<int> cursor_;              // index of the head in paths_[k]
  std::vector<int16_t> reserved_;  // padded; owner of a planned cell or -1
  std::vector<uint32_t> stamp_;    // BFS visited stamps
  std::vector<int> parent_, queue_;
  uint32_t generation_ = 0;
  int num_full_plans_ = 0;
};

std::unique_ptr<Policy> MakeConnectorExpert(ConnectorExpertConfig config = {});

}  // namespace mtmarl::envs

#endif  // MTMARL_ENVS_CONNECTOR_CONNECTOR_EXPERT_H_

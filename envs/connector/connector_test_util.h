// File: envs/connector/connector_test_util.h
//
// Test-only helpers for the Connector tests: the upstream conftest state
// (docs/envs-connector.md, 'Tests') as scenario JSON, and a uniform
// legal-action picker.
#ifndef MTMARL_ENVS_CONNECTOR_CONNECTOR_TEST_UTIL_H_
#define MTMARL_ENVS_CONNECTOR_CONNECTOR_TEST_UTIL_H_

#include <cstdint>
#include <vector>

#include "absl/types/span.h"
#include "common/rng.h"
#include "nlohmann/json.hpp"

namespace mtmarl::envs::testing {

// 6x6 grid, 3 agents, T = 5 (jumanji connector/conftest.py):
//   A0 head (1,2) target (0,2) trail (1,3),(1,4), start (1,4)
//   A1 head (3,2) target (3,0) trail (4,2),(5,2), start (5,2)
//   A2 head (2,4) target (2,3) trail (3,4),(4,4), start (4,4)
inline nlohmann::json ConftestScenario(float connected_reward = 1.0f) {
  return nlohmann::json{
      {"family", "connector"},
      {"config",
       {{"grid_size", 6},
        {"num_agents", 3},
        {"time_limit", 5},
        {"connected_reward", connected_reward},
        {"timestep_reward", -0.03}}},
      {"state",
       {{"step_count", 0},
        {"grid",
         {{0, 0, 3, 0, 0, 0},
          {0, 0, 2, 1, 1, 0},
          {0, 0, 0, 9, 8, 0},
          {6, 0, 5, 0, 7, 0},
          {0, 0, 4, 0, 7, 0},
          {0, 0, 4, 0, 0, 0}}},
        {"agents",
         {{{"start", {1, 4}}, {"position", {1, 2}}, {"target", {0, 2}}},
          {{"start", {5, 2}}, {"position", {3, 2}}, {"target", {3, 0}}},
          {{"start", {4, 4}}, {"position", {2, 4}}, {"target", {2, 3}}}}}}}};
}

// Uniform legal action per agent from a [N, A] mask.
inline void RandomLegalActions(absl::Span<const uint8_t> masks, int num_actions,
                               Rng& rng, absl::Span<int32_t> actions) {
  for (size_t k = 0; k < actions.size(); ++k) {
    int legal[16];
    int count = 0;
    for (int a = 0; a < num_actions; ++a) {
      if (masks[k * num_actions + a]) legal[count++] = a;
    }
    actions[k] = legal[rng.Below(count)];
  }
}

}  // namespace mtmarl::envs::testing

#endif  // MTMARL_ENVS_CONNECTOR_CONNECTOR_TEST_UTIL_H_

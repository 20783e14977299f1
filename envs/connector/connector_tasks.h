// File: envs/connector/connector_tasks.h
//
// The 21 Connector tasks of the paper (docs/envs-connector.md, 'Behaviour'): 10
// train and 11 test, each a ConnectorConfig with T = G²
// (docs/envs-connector.md, 'Config'), fov 2 (54 features), the
// RandomWalkGenerator, per-agent DenseRewardFn rewards whose mean is the team
// reward, HL-Gauss value support [-1, 1], and the expert of
// docs/envs-connector.md, 'Expert'. Task names are "connector/<G>x<G>x<N>a".
// The returned tasks are independent values; the registry (envs/registry) owns
// the shared copies. Thread-safe.
#ifndef MTMARL_ENVS_CONNECTOR_CONNECTOR_TASKS_H_
#define MTMARL_ENVS_CONNECTOR_CONNECTOR_TASKS_H_

#include <vector>

#include "envs/connector/connector_env.h"
#include "envs/core/task.h"

namespace mtmarl::envs {

// All 21 tasks in the scenario table's order (train first, then test).
std::vector<Task> ConnectorTasks();

// Builds one task from a config (used by ConnectorTasks and by tools that
// want an off-table Connector task). REQUIRES: config.Validate().ok().
Task MakeConnectorTask(const std::string& scenario, Split split,
                       const ConnectorConfig& config);

}  // namespace mtmarl::envs

#endif  // MTMARL_ENVS_CONNECTOR_CONNECTOR_TASKS_H_

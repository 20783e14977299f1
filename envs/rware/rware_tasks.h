// File: envs/rware/rware_tasks.h
//
// The 20 RWARE tasks of the paper (docs/envs-rware.md, 'Rules'): 8 train and 12
// test, in the scenario table's order. Every task has column height 8, sensor
// range 1 (observation width 66), Q = N, T = 500 and HL-Gauss value support
// [-20, 20]; its descriptor is {shelves, agents}. The registry joins this table
// with the other families'. Pure function of constants; thread-safe.
#ifndef MTMARL_ENVS_RWARE_RWARE_TASKS_H_
#define MTMARL_ENVS_RWARE_RWARE_TASKS_H_

#include <vector>

#include "envs/core/task.h"
#include "envs/rware/rware_env.h"

namespace mtmarl::envs {

// Config of a paper size name ("tiny", "small", "medium", "large", "xlarge",
// "giant", "colossal", "titanic") with N agents: Q = N, h = 8, r = 1, T = 500.
// REQUIRES: a known size name (MT_CHECK).
RwareConfig RwarePaperConfig(const char* size, int num_agents);

std::vector<Task> RwareTasks();

}  // namespace mtmarl::envs

#endif  // MTMARL_ENVS_RWARE_RWARE_TASKS_H_

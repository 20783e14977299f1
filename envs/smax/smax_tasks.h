// File: envs/smax/smax_tasks.h
//
// The 12 SMAX marine-only tasks of the paper (docs/envs-smax.md, 'Tasks'): 5
// train (3m, 6m, 5m_vs_6m, 10m, 7m_vs_8m) and 7 test (4m, 5m, 9m_vs_10m,
// 8m_vs_9m, 10m_vs_11m, 10m_vs_12m, 13m_vs_15m), in the table's order. Each
// task has legacy semantics, the standard spawn, heuristic enemies, descriptor
// {allies N, enemies M}, HL-Gauss support [-0.5, 2.5], and as expert the
// rollout planner (envs/smax/smax_planner.h, default config) over the
// hold-then-focus-fire heuristic (envs/smax/smax_expert.h).
// Returns fresh values; thread-safe.
#ifndef MTMARL_ENVS_SMAX_SMAX_TASKS_H_
#define MTMARL_ENVS_SMAX_SMAX_TASKS_H_

#include <vector>

#include "envs/core/task.h"
#include "envs/smax/smax_config.h"

namespace mtmarl::envs {

std::vector<Task> SmaxTasks();

// The Task of one config (used by SmaxTasks and by tools that build ad-hoc
// SMAX tasks, e.g. with head_semantics). REQUIRES: a valid config.
Task MakeSmaxTask(const std::string& scenario, Split split,
                  const SmaxConfig& config);

}  // namespace mtmarl::envs

#endif  // MTMARL_ENVS_SMAX_SMAX_TASKS_H_

// File: envs/lbf/lbf_tasks.h
//
// The 9 LBF tasks of the paper (docs/envs.md, 'LBF (`envs/lbf/`)'): 5 train, 4
// test, all with fov 2 (5x5 view), Lmax 2, force_coop false, T = 100
// (docs/envs.md, 'LBF (`envs/lbf/`)'). Descriptor
// {"max_level", Lmax}, {"agents", P}; HL-Gauss value support [-1, 1].
// Returns a fresh table on each call (the registry keeps one copy).
#ifndef MTMARL_ENVS_LBF_LBF_TASKS_H_
#define MTMARL_ENVS_LBF_LBF_TASKS_H_

#include <vector>

#include "envs/core/task.h"
#include "envs/lbf/lbf.h"

namespace mtmarl::envs {

std::vector<Task> LbfTasks();

namespace lbf {
// The Task for one config (used by LbfTasks, tests and tools).
Task MakeLbfTask(const std::string& scenario, Split split,
                 const LbfConfig& config);
// The same task with LbfConfig::grid_observation on, named
// "lbf/<scenario>-grid", variant "grid" (not in the registry's lists, which
// keep the paper's tasks; FindTask finds it). A FamilyLayout over such tasks
// pads rows to 3 (2 fov + 1)^2 (plus N_max agent-id columns when ids are on).
// REQUIRES task.family == "lbf".
Task GridObservationTask(const Task& task);
}  // namespace lbf

}  // namespace mtmarl::envs

#endif  // MTMARL_ENVS_LBF_LBF_TASKS_H_

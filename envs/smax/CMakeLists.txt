# SMAX marine-only (JaxMARL HeuristicEnemySMAX): env, tasks, expert.
set(_smax_deps mtmarl_common absl::status absl::statusor absl::strings absl::str_format
    absl::span nlohmann_json::nlohmann_json)
if(TARGET mtmarl_envs_core)
  list(APPEND _smax_deps mtmarl_envs_core)
endif()

mtmarl_cc_library(NAME mtmarl_envs_smax
  SRCS smax_config.cc smax_env.cc smax_expert.cc smax_planner.cc smax_tasks.cc
  HDRS smax_config.h smax_env.h smax_expert.h smax_planner.h smax_tasks.h
  DEPS ${_smax_deps})

mtmarl_cc_test(NAME smax_env_test SRCS smax_env_test.cc DEPS mtmarl_envs_smax LABELS unit)
mtmarl_cc_test(NAME smax_tasks_test SRCS smax_tasks_test.cc DEPS mtmarl_envs_smax LABELS unit)
mtmarl_cc_test(NAME smax_planner_test SRCS smax_planner_test.cc DEPS mtmarl_envs_smax LABELS unit)

# Expert / random evaluation over every task (numbers in docs/envs-smax.md).
mtmarl_cc_binary(NAME smax_expert_eval SRCS smax_expert_eval.cc DEPS mtmarl_envs_smax)

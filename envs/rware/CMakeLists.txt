# mtmarl_envs_rware: Jumanji RobotWarehouse, its 20 paper tasks and the
# scripted expert (docs/envs-rware.md, 'Rules' and 'Expert').
set(_rware_deps mtmarl_common absl::status absl::statusor absl::strings absl::span
    nlohmann_json::nlohmann_json)
if(TARGET mtmarl_envs_core)
  list(APPEND _rware_deps mtmarl_envs_core)
endif()
mtmarl_cc_library(NAME mtmarl_envs_rware
  SRCS rware_env.cc rware_expert.cc rware_tasks.cc
  HDRS rware_env.h rware_expert.h rware_tasks.h
  DEPS ${_rware_deps})

mtmarl_cc_test(NAME rware_test SRCS rware_test.cc DEPS mtmarl_envs_rware)

# The expert test and the evaluation tool use envs/core's random / quality
# policies.
if(TARGET mtmarl_envs_core)
  mtmarl_cc_test(NAME rware_expert_test SRCS rware_expert_test.cc DEPS mtmarl_envs_rware)
  mtmarl_cc_binary(NAME rware_expert_eval SRCS rware_expert_eval.cc DEPS mtmarl_envs_rware)
endif()

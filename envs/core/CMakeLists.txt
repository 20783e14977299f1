# mtmarl_envs_core: the Env interface, tasks, policies, family padding, VecEnv
# and shared JSON helpers used by every env family.
mtmarl_cc_library(NAME mtmarl_envs_core
  SRCS policy.cc task.cc family_layout.cc vec_env.cc json_util.cc
  HDRS env.h policy.h task.h family_layout.h vec_env.h vec_env_writer.h json_util.h canvas.h
  DEPS mtmarl_common absl::status absl::statusor absl::strings absl::span
       nlohmann_json::nlohmann_json Threads::Threads)

mtmarl_cc_test(NAME envs_core_test
  SRCS family_layout_test.cc vec_env_test.cc json_util_test.cc
  DEPS mtmarl_envs_core)

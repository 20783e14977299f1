# client/ctl: mtctl, the researcher's CLI. No LibTorch.
#   mtmarl_ctl_core: the local cluster's process management (mtctl up/down);
#   the results model is client/results (mtmarl_results).
mtmarl_cc_library(NAME mtmarl_ctl_core
  SRCS local_cluster.cc
  HDRS local_cluster.h
  DEPS mtmarl_results mtmarl_common absl::strings absl::status absl::statusor
       fmt::fmt nlohmann_json::nlohmann_json Threads::Threads)

mtmarl_cc_test(NAME ctl_local_cluster_test SRCS local_cluster_test.cc DEPS mtmarl_ctl_core)

# mtmarl_ctl_commands: every mtctl command as a function (commands/commands.h);
# the binary only wires CLI11 to them. They reach the coordinator through rpc/.
if(TARGET mtmarl_rpc)
  find_package(CLI11 REQUIRED)
  mtmarl_cc_library(NAME mtmarl_ctl_commands
    SRCS commands/session.cc commands/sweeps.cc commands/imports.cc commands/jobs.cc commands/analysis.cc
         commands/cluster.cc
    HDRS commands/session.h commands/commands.h
    DEPS mtmarl_ctl_core mtmarl_rpc mtmarl_sweep mtmarl_report mtmarl_coverage mtmarl_envs
         mtmarl_provenance fmt::fmt)
  mtmarl_cc_test(NAME ctl_commands_test SRCS commands/commands_test.cc DEPS mtmarl_ctl_commands)
  mtmarl_cc_binary(NAME mtctl SRCS main.cc DEPS mtmarl_ctl_commands CLI11::CLI11)
endif()

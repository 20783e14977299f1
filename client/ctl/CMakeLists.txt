# client/ctl: mtctl, the researcher's CLI. No LibTorch.
#   mtmarl_ctl_core: output formats, seed statistics, --where filters, results
#                    aggregation, the local cluster's process management.
mtmarl_cc_library(NAME mtmarl_ctl_core
  SRCS output.cc stats.cc where.cc results.cc local_cluster.cc
  HDRS output.h stats.h where.h results.h local_cluster.h
  DEPS mtmarl_common absl::strings absl::status absl::statusor fmt::fmt
       nlohmann_json::nlohmann_json Threads::Threads)

mtmarl_cc_test(NAME ctl_output_test SRCS output_test.cc DEPS mtmarl_ctl_core)
mtmarl_cc_test(NAME ctl_stats_test SRCS stats_test.cc DEPS mtmarl_ctl_core)
mtmarl_cc_test(NAME ctl_where_test SRCS where_test.cc DEPS mtmarl_ctl_core)
mtmarl_cc_test(NAME ctl_results_test SRCS results_test.cc DEPS mtmarl_ctl_core)
mtmarl_cc_test(NAME ctl_local_cluster_test SRCS local_cluster_test.cc DEPS mtmarl_ctl_core)

# The binary; it talks to the coordinator through rpc/ (mtmarl_rpc).
if(TARGET mtmarl_rpc)
  find_package(CLI11 REQUIRED)
  mtmarl_cc_binary(NAME mtctl SRCS main.cc
    DEPS mtmarl_ctl_core mtmarl_rpc mtmarl_sweep mtmarl_report mtmarl_coverage mtmarl_envs
         CLI11::CLI11)
endif()

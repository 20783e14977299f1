# client/results: the results model of mtctl and its reports: output formats
# (table / csv / json), seed statistics, --where filters, results rows and
# their aggregation. Below client/ctl and client/report, which both use it.
mtmarl_cc_library(NAME mtmarl_results
  SRCS output.cc stats.cc where.cc results.cc
  HDRS output.h stats.h where.h results.h
  DEPS mtmarl_common absl::strings absl::status absl::statusor fmt::fmt
       nlohmann_json::nlohmann_json)

mtmarl_cc_test(NAME ctl_output_test SRCS output_test.cc DEPS mtmarl_results)
mtmarl_cc_test(NAME ctl_stats_test SRCS stats_test.cc DEPS mtmarl_results)
mtmarl_cc_test(NAME ctl_where_test SRCS where_test.cc DEPS mtmarl_results)
mtmarl_cc_test(NAME ctl_results_test SRCS results_test.cc DEPS mtmarl_results)

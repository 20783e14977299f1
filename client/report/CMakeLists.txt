# client/report: the files of `mtctl report` (figures via gnuplot, tables,
# index.html). No LibTorch, no gRPC.
mtmarl_cc_library(NAME mtmarl_report
  SRCS report.cc
  HDRS report.h
  DEPS mtmarl_common mtmarl_coverage mtmarl_results absl::status absl::statusor absl::strings
       nlohmann_json::nlohmann_json)
mtmarl_cc_test(NAME report_test SRCS report_test.cc DEPS mtmarl_report)

# client/report: proxy coverage, the coverage planner, and the files of
# `mtctl report` (figures via gnuplot, tables, index.html). No LibTorch, no gRPC.
mtmarl_cc_library(NAME mtmarl_report
  SRCS coverage.cc report.cc
  HDRS coverage.h report.h
  DEPS mtmarl_common mtmarl_ctl_core absl::status absl::statusor absl::strings
       nlohmann_json::nlohmann_json)
mtmarl_cc_test(NAME coverage_test SRCS coverage_test.cc DEPS mtmarl_report)
mtmarl_cc_test(NAME report_test SRCS report_test.cc DEPS mtmarl_report)

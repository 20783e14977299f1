# client/report: proxy coverage, the coverage planner, and `mtctl report`
# outputs (figures, tables). No LibTorch, no gRPC.
mtmarl_cc_library(NAME mtmarl_report
  SRCS coverage.cc
  HDRS coverage.h
  DEPS mtmarl_common absl::status absl::statusor absl::strings)
mtmarl_cc_test(NAME coverage_test SRCS coverage_test.cc DEPS mtmarl_report)

# envs/coverage: proxy coverage over task descriptors (paper §"Proxy
# coverage") and the coverage planner. Used by mtctl, reports and sweeps.
mtmarl_cc_library(NAME mtmarl_coverage
  SRCS coverage.cc
  HDRS coverage.h
  DEPS mtmarl_common absl::status absl::statusor absl::strings)
mtmarl_cc_test(NAME coverage_test SRCS coverage_test.cc DEPS mtmarl_coverage)

# worker/runtime: process-wide settings for the programs that train and
# evaluate (mtworker, mttrain, mteval and their benches). No LibTorch.
mtmarl_cc_library(NAME mtmarl_worker_runtime
  SRCS allocator.cc
  HDRS allocator.h
  DEPS mtmarl_common absl::status)
mtmarl_cc_test(NAME allocator_test SRCS allocator_test.cc DEPS mtmarl_worker_runtime)

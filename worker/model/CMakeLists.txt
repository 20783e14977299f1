# worker/model: the Sable / Oryx network (docs/models.md, 'Network').
mtmarl_cc_library(NAME mtmarl_model TORCH
  SRCS device.cc retention.cc sable.cc sable_exec.cc
  HDRS device.h retention.h sable.h sable_exec.h
  DEPS mtmarl_jobspec mtmarl_common absl::statusor absl::strings)

# The executor's element-wise loops vectorise only without FP-trap semantics.
set_source_files_properties(sable_exec.cc PROPERTIES COMPILE_OPTIONS
  -fno-trapping-math)

mtmarl_cc_test(NAME retention_test TORCH SRCS retention_test.cc DEPS mtmarl_model)
mtmarl_cc_test(NAME sable_test TORCH SRCS sable_test.cc DEPS mtmarl_model)
mtmarl_cc_test(NAME sable_exec_test TORCH SRCS sable_exec_test.cc DEPS mtmarl_model)

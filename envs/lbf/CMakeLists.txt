# mtmarl_envs_lbf: Level-Based Foraging (docs/envs.md, 'LBF (`envs/lbf/`)'), its expert and tasks.
mtmarl_cc_library(NAME mtmarl_envs_lbf
  SRCS lbf.cc lbf_expert.cc lbf_tasks.cc
  HDRS lbf.h lbf_expert.h lbf_tasks.h
  DEPS mtmarl_envs_core absl::str_format)

mtmarl_cc_test(NAME lbf_test SRCS lbf_test.cc DEPS mtmarl_envs_lbf)

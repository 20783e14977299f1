# worker/algos: MT Oryx, MT CQL-Sable, MT BC-Sable losses and HL-Gauss.
mtmarl_cc_library(NAME mtmarl_algos TORCH
  SRCS algorithm.cc hl_gauss.cc oryx.cc cql.cc bc.cc
  HDRS algorithm.h hl_gauss.h
  DEPS mtmarl_model mtmarl_jobspec mtmarl_common)

mtmarl_cc_test(NAME algos_test TORCH SRCS algos_test.cc DEPS mtmarl_algos)

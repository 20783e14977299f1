# worker/eval: the batched 320-episode evaluator and mteval.
find_package(CLI11 REQUIRED)
mtmarl_cc_library(NAME mtmarl_eval TORCH
  SRCS evaluator.cc
  HDRS evaluator.h
  DEPS mtmarl_checkpoint mtmarl_algos mtmarl_model mtmarl_envs mtmarl_data_store
       mtmarl_common)

mtmarl_cc_binary(NAME mteval TORCH SRCS mteval.cc
  DEPS mtmarl_eval mtmarl_worker_runtime CLI11::CLI11)

mtmarl_cc_test(NAME evaluator_test TORCH SRCS evaluator_test.cc DEPS mtmarl_eval mtmarl_train)
mtmarl_cc_test(NAME train_resume_sampler_test TORCH SRCS train_resume_sampler_test.cc
  DEPS mtmarl_train mtmarl_data)

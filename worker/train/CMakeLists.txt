# worker/train: trainer, RunTraining, mttrain (the job config is jobspec's,
# the checkpoint format worker/checkpoint's).
find_package(CLI11 REQUIRED)
mtmarl_cc_library(NAME mtmarl_trainer TORCH
  SRCS trainer.cc
  HDRS trainer.h toy_source.h
  DEPS mtmarl_checkpoint mtmarl_algos mtmarl_model mtmarl_jobspec
       mtmarl_common)

mtmarl_cc_test(NAME trainer_test TORCH SRCS trainer_test.cc DEPS mtmarl_trainer)
mtmarl_cc_test(NAME learning_test TORCH SRCS learning_test.cc DEPS mtmarl_trainer)

# The full job (dataset sampler + periodic evaluation) and the mttrain CLI.
mtmarl_cc_library(NAME mtmarl_train TORCH
  SRCS run_training.cc
  HDRS run_training.h
  DEPS mtmarl_trainer mtmarl_eval mtmarl_data mtmarl_envs)

mtmarl_cc_binary(NAME mttrain TORCH SRCS mttrain.cc
  DEPS mtmarl_train mtmarl_worker_runtime CLI11::CLI11)
mtmarl_cc_test(NAME run_training_test TORCH SRCS run_training_test.cc DEPS mtmarl_train)

# worker/checkpoint: the Sable checkpoint file format (writing, reading,
# validation). Used by the trainer, the evaluator and mtworker; it does not
# depend on the trainer.
mtmarl_cc_library(NAME mtmarl_checkpoint TORCH
  SRCS checkpoint.cc
  HDRS checkpoint.h
  DEPS mtmarl_model mtmarl_jobspec mtmarl_common absl::status absl::statusor absl::strings
       nlohmann_json::nlohmann_json)

# Reads a file written by an earlier build and writes it back; the trainer
# makes the state it round-trips.
mtmarl_cc_test(NAME checkpoint_test TORCH SRCS checkpoint_test.cc
  DEPS mtmarl_checkpoint mtmarl_trainer)

# env_bench: env-steps/s and agent-steps/s per core for every registered train
# task (raw Env and VecEnv), random legal actions, observations written.
find_package(CLI11 REQUIRED)
mtmarl_cc_binary(NAME env_bench SRCS env_bench.cc
  DEPS mtmarl_envs mtmarl_envs_digest mtmarl_common CLI11::CLI11 absl::strings absl::str_format)

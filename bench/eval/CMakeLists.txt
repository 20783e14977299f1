# eval_bench: batched vs one-at-a-time evaluation throughput.
if(MTMARL_WITH_TORCH)
  find_package(CLI11 REQUIRED)
  mtmarl_cc_binary(NAME eval_bench TORCH SRCS eval_bench.cc
    DEPS mtmarl_eval mtmarl_train mtmarl_worker_runtime CLI11::CLI11 absl::strings)
endif()

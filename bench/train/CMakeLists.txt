# train_bench: Sable update time per embed size (CPU; CUDA when present).
if(MTMARL_WITH_TORCH)
  find_package(CLI11 REQUIRED)
  mtmarl_cc_binary(NAME train_bench TORCH SRCS train_bench.cc
    DEPS mtmarl_trainer mtmarl_worker_runtime CLI11::CLI11 absl::strings)
endif()

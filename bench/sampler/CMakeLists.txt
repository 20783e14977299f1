# sampler_bench: dataset collection (episodes/s) and sampler (sequences/s).
if(TARGET mtmarl_data)
  find_package(CLI11 REQUIRED)
  mtmarl_cc_binary(NAME sampler_bench SRCS sampler_bench.cc DEPS mtmarl_data CLI11::CLI11)
endif()

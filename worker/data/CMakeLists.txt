# Offline datasets (docs/datasets.md): Zarr v2 storage, collection, statistics,
# the multi-task sampler, and the mtdata CLI. No LibTorch, no gRPC.
find_package(zstd REQUIRED)
find_package(OpenSSL REQUIRED COMPONENTS Crypto)
find_package(CLI11 REQUIRED)

# Storage layer and statistics (no env dependency).
mtmarl_cc_library(NAME mtmarl_data_store
  SRCS zarr.cc dataset.cc stats.cc obs_standardise.cc
  HDRS zarr.h dataset.h stats.h batch.h obs_standardise.h
  DEPS mtmarl_common absl::str_format zstd::libzstd_shared OpenSSL::Crypto
       nlohmann_json::nlohmann_json)

mtmarl_cc_test(NAME data_store_test SRCS store_test.cc DEPS mtmarl_data_store LABELS unit)

# Collection and the sampler need the envs (tasks, experts, FamilyLayout).
if(TARGET mtmarl_envs)
  mtmarl_cc_library(NAME mtmarl_data
    SRCS collect.cc sampler.cc
    HDRS collect.h sampler.h
    DEPS mtmarl_data_store mtmarl_envs mtmarl_provenance Threads::Threads)

  mtmarl_cc_binary(NAME mtdata SRCS mtdata_main.cc DEPS mtmarl_data CLI11::CLI11)

  mtmarl_cc_test(NAME data_collect_test SRCS collect_test.cc DEPS mtmarl_data LABELS unit)
  mtmarl_cc_test(NAME data_sampler_test SRCS sampler_test.cc DEPS mtmarl_data LABELS unit)
  mtmarl_cc_test(NAME data_cli_test SRCS cli_test.cc DEPS mtmarl_data LABELS integration
    NEEDS mtdata)
endif()

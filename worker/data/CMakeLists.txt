# Offline datasets (docs/datasets.md): Zarr v2 storage, collection, statistics,
# the multi-task sampler, and the mtdata CLI. No LibTorch, no gRPC.
find_package(zstd REQUIRED)
find_package(OpenSSL REQUIRED COMPONENTS Crypto)
find_package(CLI11 REQUIRED)

# Storage layer only (no env dependency).
mtmarl_cc_library(NAME mtmarl_data_store
  SRCS zarr.cc dataset.cc
  HDRS zarr.h dataset.h batch.h
  DEPS mtmarl_common zstd::libzstd_shared OpenSSL::Crypto nlohmann_json::nlohmann_json)

mtmarl_cc_test(NAME data_store_test SRCS store_test.cc DEPS mtmarl_data_store LABELS unit)

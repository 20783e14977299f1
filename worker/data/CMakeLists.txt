# Offline datasets (docs/datasets.md): Zarr v2 storage, collection, statistics,
# the multi-task sampler, and the mtdata CLI. No LibTorch, no gRPC.
find_package(zstd REQUIRED)
find_package(OpenSSL REQUIRED COMPONENTS Crypto)
find_package(CLI11 REQUIRED)
# Flashbax vault codecs (worker/data/vault/): gzip chunks (zlib1g-dev) and
# blosc chunks (libblosc-dev, which links lz4 itself).
find_package(ZLIB REQUIRED)
find_package(PkgConfig REQUIRED)
pkg_check_modules(BLOSC REQUIRED IMPORTED_TARGET blosc)

# Storage layer and statistics (no env dependency).
mtmarl_cc_library(NAME mtmarl_data_store
  SRCS zarr.cc dataset.cc stats.cc obs_standardise.cc
  HDRS zarr.h dataset.h stats.h batch.h obs_standardise.h
  DEPS mtmarl_common absl::str_format zstd::libzstd_shared OpenSSL::Crypto
       nlohmann_json::nlohmann_json)

mtmarl_cc_test(NAME data_store_test SRCS store_test.cc DEPS mtmarl_data_store LABELS unit)

# Flashbax vault format: OCDBT key-value database + zarr v2 chunks (no env
# dependency; the fuzz target links only this).
mtmarl_cc_library(NAME mtmarl_vault_format
  SRCS vault/ocdbt.cc vault/ocdbt_store.cc vault/zarr_v2.cc
  HDRS vault/ocdbt.h vault/zarr_v2.h
  DEPS mtmarl_common absl::strings absl::str_format zstd::libzstd_shared ZLIB::ZLIB
       PkgConfig::BLOSC nlohmann_json::nlohmann_json)
mtmarl_cc_test(NAME vault_format_test SRCS vault/format_test.cc DEPS mtmarl_vault_format
  LABELS unit)

# Collection and the sampler need the envs (tasks, experts, FamilyLayout).
if(TARGET mtmarl_envs)
  mtmarl_cc_library(NAME mtmarl_data
    SRCS collect.cc sampler.cc
    HDRS collect.h sampler.h
    DEPS mtmarl_data_store mtmarl_envs mtmarl_provenance Threads::Threads)

  # Vault import / export (mtdata import-vault, export-vault).
  mtmarl_cc_library(NAME mtmarl_vault
    SRCS vault/vault.cc
    HDRS vault/vault.h
    DEPS mtmarl_vault_format mtmarl_data)

  mtmarl_cc_binary(NAME mtdata SRCS mtdata_main.cc DEPS mtmarl_data mtmarl_vault CLI11::CLI11)
  mtmarl_cc_test(NAME vault_test SRCS vault/vault_test.cc DEPS mtmarl_vault LABELS unit)
  mtmarl_cc_test(NAME vault_cli_test SRCS vault/cli_vault_test.cc DEPS mtmarl_common
    LABELS integration NEEDS mtdata)

  mtmarl_cc_test(NAME data_collect_test SRCS collect_test.cc DEPS mtmarl_data LABELS unit)
  mtmarl_cc_test(NAME data_sampler_test SRCS sampler_test.cc DEPS mtmarl_data LABELS unit)
  mtmarl_cc_test(NAME data_cli_test SRCS cli_test.cc DEPS mtmarl_data LABELS integration
    NEEDS mtdata)
endif()

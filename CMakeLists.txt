# mtmarl: offline multi-task multi-agent RL experiment service.
#
# Components (the main libraries; docs/architecture.md has the folders):
#   mtmarl_common          common/         status macros, logging, seeded RNG, file I/O (Abseil)
#   mtmarl_sha256          common/         SHA-256 content addressing (libcrypto)
#   mtmarl_envs_core       envs/core/      Env/Task API, FamilyLayout, VecEnv, policies
#   mtmarl_envs_{lbf,rware,connector,smax} envs/<family>/  the four environment families
#   mtmarl_envs            envs/registry/  task registry over the four families
#   mtmarl_coverage        envs/coverage/  proxy coverage over task descriptors
#   mtmarl_jobspec         jobspec/        the job vocabulary: collect/model/algorithm/train/
#                                          eval configs, their JSON form and validation
#   mtmarl_proto           proto/          gRPC + Protobuf API (mtmarl.v1)
#   mtmarl_grpc_status     proto/          grpc::Status <-> absl::Status
#   mtmarl_rpc             rpc/            the C++ client of mtcoord (mtctl, mtworker,
#                                          tests, benches)
#   mtmarl_worker_runtime  worker/runtime/ heap settings of the programs that train/evaluate
#   mtmarl_data            worker/data/    offline datasets: collection, Zarr store, sampler
#   mtmarl_model, mtmarl_algos, mtmarl_checkpoint, mtmarl_trainer, mtmarl_eval, mtmarl_train
#                          worker/         LibTorch training core (network, losses, trainer,
#                                          evaluator, training runs)
#   mtmarl_worker_process  worker/process/ mtworker's lease loop and cache
#   mtmarl_sweep           server/sweep/   sweep-file parser and expander
#   mtmarl_store, mtmarl_blobs, mtmarl_coord_service
#                          server/         the coordinator mtcoord (SQLite index, blobs, gRPC)
#   mtmarl_results, mtmarl_ctl_core, mtmarl_ctl_commands, mtmarl_report
#                          client/         mtctl and its reports
# Only targets created with TORCH link LibTorch; they share one precompiled header.
cmake_minimum_required(VERSION 3.25)
project(mtmarl LANGUAGES CXX C)

if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()
set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)

option(MTMARL_BUILD_TESTS "Build the GoogleTest suites" ON)
option(MTMARL_BUILD_BENCHMARKS "Build bench/ binaries" ON)
option(MTMARL_WITH_TORCH "Build the LibTorch training core and its users" ON)
option(MTMARL_FUZZ "Build only the libFuzzer targets (clang; tests/reliability/fuzz/run.sh)" OFF)
option(MTMARL_TRAINING_CORE_ONLY
       "Build only envs, datasets and the training core (for GPU machines without gRPC)" OFF)

option(MTMARL_UNITY_BUILD
       "Compile each target's sources as one translation unit per batch (faster cold builds)" ON)
if(MTMARL_UNITY_BUILD AND NOT MTMARL_FUZZ)
  # A library's sources share most of their headers and template
  # instantiations; compiling them together cuts the cold build's CPU time
  # (docs/architecture.md, 'Build'). Sources stay valid on their own: the
  # OFF build is the check.
  set(CMAKE_UNITY_BUILD ON)
  set(CMAKE_UNITY_BUILD_BATCH_SIZE 16)
endif()

find_program(CCACHE_PROGRAM ccache)
if(CCACHE_PROGRAM)
  set(CMAKE_CXX_COMPILER_LAUNCHER "${CCACHE_PROGRAM}")
  set(CMAKE_C_COMPILER_LAUNCHER "${CCACHE_PROGRAM}")
endif()

add_compile_options(-Wall -Wextra -Wno-unused-parameter -Wno-sign-compare)

find_package(Threads REQUIRED)
find_package(absl REQUIRED)
find_package(nlohmann_json REQUIRED)
find_package(fmt REQUIRED)
if(MTMARL_BUILD_TESTS)
  find_package(GTest REQUIRED)
  enable_testing()
endif()

if(MTMARL_WITH_TORCH)
  find_package(Torch REQUIRED)
  separate_arguments(TORCH_CXX_FLAGS_LIST UNIX_COMMAND "${TORCH_CXX_FLAGS}")
  # One precompiled header shared by every LibTorch target (REUSE_FROM).
  add_library(mtmarl_torch_pch OBJECT worker/runtime/torch_pch.cc)
  target_link_libraries(mtmarl_torch_pch PUBLIC ${TORCH_LIBRARIES})
  # -pthread everywhere: gRPC targets add it (it defines _REENTRANT), and a PCH
  # built without it would be rejected for them.
  target_compile_options(mtmarl_torch_pch PUBLIC ${TORCH_CXX_FLAGS_LIST} -pthread)
  target_precompile_headers(mtmarl_torch_pch PRIVATE <torch/torch.h>)
endif()

# mtmarl_cc_library(NAME name SRCS ... [HDRS ...] [DEPS ...] [TORCH])
# A static library rooted at the repository root for includes.
function(mtmarl_cc_library)
  cmake_parse_arguments(ARG "TORCH" "NAME" "SRCS;HDRS;DEPS" ${ARGN})
  if(ARG_SRCS)
    add_library(${ARG_NAME} STATIC ${ARG_SRCS} ${ARG_HDRS})
    target_include_directories(${ARG_NAME} PUBLIC ${PROJECT_SOURCE_DIR})
    target_link_libraries(${ARG_NAME} PUBLIC ${ARG_DEPS})
    _mtmarl_maybe_torch(${ARG_NAME} PUBLIC ${ARG_TORCH})
  else()
    add_library(${ARG_NAME} INTERFACE)
    target_include_directories(${ARG_NAME} INTERFACE ${PROJECT_SOURCE_DIR})
    target_link_libraries(${ARG_NAME} INTERFACE ${ARG_DEPS})
  endif()
endfunction()

# mtmarl_cc_binary(NAME name SRCS ... [DEPS ...] [TORCH])
function(mtmarl_cc_binary)
  cmake_parse_arguments(ARG "TORCH" "NAME" "SRCS;DEPS" ${ARGN})
  add_executable(${ARG_NAME} ${ARG_SRCS})
  target_include_directories(${ARG_NAME} PRIVATE ${PROJECT_SOURCE_DIR})
  target_link_libraries(${ARG_NAME} PRIVATE ${ARG_DEPS})
  _mtmarl_maybe_torch(${ARG_NAME} PRIVATE ${ARG_TORCH})
  set_target_properties(${ARG_NAME} PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${PROJECT_BINARY_DIR}/bin)
endfunction()

# mtmarl_cc_test(NAME name SRCS ... [DEPS ...] [LABELS unit|integration|slow] [TORCH]
#                [TIMEOUT seconds] [NEEDS program ...])
# One executable per *_test.cc, registered with CTest under its label. NEEDS
# names programs the test runs: they are built before it. A no-op when
# MTMARL_BUILD_TESTS is OFF, so callers need no guards.
function(mtmarl_cc_test)
  if(NOT MTMARL_BUILD_TESTS)
    return()
  endif()
  cmake_parse_arguments(ARG "TORCH" "NAME;TIMEOUT" "SRCS;DEPS;LABELS;NEEDS" ${ARGN})
  if(NOT ARG_LABELS)
    set(ARG_LABELS unit)
  endif()
  if(NOT ARG_TIMEOUT)
    set(ARG_TIMEOUT 600)
  endif()
  add_executable(${ARG_NAME} ${ARG_SRCS})
  target_include_directories(${ARG_NAME} PRIVATE ${PROJECT_SOURCE_DIR})
  target_link_libraries(${ARG_NAME} PRIVATE ${ARG_DEPS} mtmarl_testing GTest::gmock GTest::gtest_main)
  _mtmarl_maybe_torch(${ARG_NAME} PRIVATE ${ARG_TORCH})
  if(ARG_NEEDS)
    add_dependencies(${ARG_NAME} ${ARG_NEEDS})
  endif()
  set_target_properties(${ARG_NAME} PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${PROJECT_BINARY_DIR}/tests)
  add_test(NAME ${ARG_NAME} COMMAND ${ARG_NAME})
  set_tests_properties(${ARG_NAME} PROPERTIES LABELS "${ARG_LABELS}" TIMEOUT ${ARG_TIMEOUT}
    ENVIRONMENT "MTMARL_SOURCE_DIR=${PROJECT_SOURCE_DIR};MTMARL_BINARY_DIR=${PROJECT_BINARY_DIR}")
endfunction()

function(_mtmarl_maybe_torch TARGET SCOPE USE_TORCH)
  if(USE_TORCH)
    if(NOT MTMARL_WITH_TORCH)
      message(FATAL_ERROR "${TARGET} needs LibTorch but MTMARL_WITH_TORCH is OFF")
    endif()
    target_link_libraries(${TARGET} ${SCOPE} ${TORCH_LIBRARIES})
    target_compile_options(${TARGET} PRIVATE ${TORCH_CXX_FLAGS_LIST} -pthread)
    target_precompile_headers(${TARGET} REUSE_FROM mtmarl_torch_pch)
  endif()
endfunction()

if(MTMARL_FUZZ)
  # Instrument everything the fuzz targets link; build nothing else.
  add_compile_options(-fsanitize=fuzzer-no-link,address,undefined -fno-omit-frame-pointer)
  add_link_options(-fsanitize=address,undefined)
  add_subdirectory(common)
  add_subdirectory(envs)
  add_subdirectory(jobspec)
  add_subdirectory(worker/data)
  add_subdirectory(server/sweep)
  add_subdirectory(tests/reliability/fuzz)
  return()
endif()

add_subdirectory(common)
add_subdirectory(envs)
add_subdirectory(jobspec)
if(NOT MTMARL_TRAINING_CORE_ONLY)
  add_subdirectory(proto)
  add_subdirectory(rpc)
endif()
add_subdirectory(worker)
if(NOT MTMARL_TRAINING_CORE_ONLY)
  add_subdirectory(server)
  add_subdirectory(client)
endif()
add_subdirectory(tests)
if(MTMARL_BUILD_BENCHMARKS)
  add_subdirectory(bench)
endif()
# Every program prints its provenance with --version (common/provenance.h;
# tests/foundation/version_flag_test runs each).
set(programs_with_version "")
foreach(program mtcoord mtctl mtworker mtdata mttrain mteval mtenv)
  if(TARGET ${program})
    target_link_libraries(${program} PRIVATE mtmarl_provenance)
    list(APPEND programs_with_version ${program})
  endif()
endforeach()
if(programs_with_version)
  string(JOIN "," programs_csv ${programs_with_version})
  mtmarl_cc_test(NAME version_flag_test SRCS tests/foundation/version_flag_test.cc
    DEPS mtmarl_provenance absl::strings NEEDS ${programs_with_version})
  if(TARGET version_flag_test)
    target_compile_definitions(version_flag_test PRIVATE MTMARL_PROGRAMS="${programs_csv}")
  endif()
endif()

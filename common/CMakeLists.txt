mtmarl_cc_library(NAME mtmarl_common
  SRCS status_macros.cc logging.cc rng.cc file_util.cc progress.cc dir_archive.cc
  HDRS status_macros.h logging.h rng.h file_util.h progress.h dir_archive.h
  DEPS absl::status absl::statusor absl::strings nlohmann_json::nlohmann_json Threads::Threads)

if(MTMARL_BUILD_TESTS)
  # Test-only helpers (status matchers, the checkout's directory).
  mtmarl_cc_library(NAME mtmarl_testing HDRS status_matchers.h test_dirs.h
    DEPS mtmarl_common GTest::gmock)
endif()

mtmarl_cc_test(NAME common_test SRCS common_test.cc DEPS mtmarl_common)

# SHA-256 content addressing (libcrypto): sweep ids, blobs, artifact transfer.
find_package(OpenSSL REQUIRED COMPONENTS Crypto)
mtmarl_cc_library(NAME mtmarl_sha256
  SRCS sha256.cc
  HDRS sha256.h
  DEPS absl::status absl::statusor absl::strings OpenSSL::Crypto)
mtmarl_cc_test(NAME sha256_test SRCS sha256_test.cc DEPS mtmarl_sha256 mtmarl_common)

# Build provenance (provenance.h): build_info.cc is regenerated at every build
# by gen_build_info.cmake, rewritten only when the commit or dirty flag changed.
add_custom_target(mtmarl_build_info
  COMMAND ${CMAKE_COMMAND} -DSRC=${PROJECT_SOURCE_DIR}
          -DOUT=${CMAKE_CURRENT_BINARY_DIR}/build_info.cc
          -DBUILD_TYPE=${CMAKE_BUILD_TYPE}
          "-DCOMPILER=${CMAKE_CXX_COMPILER_ID} ${CMAKE_CXX_COMPILER_VERSION}"
          -P ${CMAKE_CURRENT_SOURCE_DIR}/gen_build_info.cmake
  BYPRODUCTS ${CMAKE_CURRENT_BINARY_DIR}/build_info.cc
  COMMENT "Provenance: git commit of the source tree"
  VERBATIM)
mtmarl_cc_library(NAME mtmarl_provenance
  SRCS provenance.cc ${CMAKE_CURRENT_BINARY_DIR}/build_info.cc
  HDRS provenance.h
  DEPS absl::strings nlohmann_json::nlohmann_json Threads::Threads)
add_dependencies(mtmarl_provenance mtmarl_build_info)
mtmarl_cc_test(NAME provenance_test SRCS provenance_test.cc DEPS mtmarl_provenance)

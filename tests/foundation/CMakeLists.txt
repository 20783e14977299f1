if(MTMARL_WITH_TORCH)
  mtmarl_cc_test(NAME blas_test SRCS blas_test.cc DEPS mtmarl_common TORCH)
endif()
if(NOT MTMARL_TRAINING_CORE_ONLY)
  mtmarl_cc_test(NAME proto_test SRCS proto_test.cc DEPS mtmarl_proto)
endif()
# Configures the other build shapes (training core only, no tests).
find_program(MTMARL_NINJA ninja)
if(MTMARL_NINJA)
  mtmarl_cc_test(NAME build_options_test SRCS build_options_test.cc
    DEPS mtmarl_common LABELS integration TIMEOUT 300)
endif()
if(MTMARL_BUILD_TESTS)
  find_package(Python3 COMPONENTS Interpreter REQUIRED)
  # The floors of docs/architecture.md: includes, links, folder cycles, file
  # sizes.
  add_test(NAME floors_test
    COMMAND Python3::Interpreter ${CMAKE_CURRENT_SOURCE_DIR}/floors_test.py
            ${PROJECT_SOURCE_DIR})
  set_tests_properties(floors_test PROPERTIES LABELS unit TIMEOUT 60)
endif()

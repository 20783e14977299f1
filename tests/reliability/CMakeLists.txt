# tests/reliability: the suite that breaks things (docs/reliability.md).
if(TARGET mtmarl_sweep)
  mtmarl_cc_test(NAME sweep_corpus_test SRCS sweep_corpus_test.cc DEPS mtmarl_sweep
    LABELS unit)
endif()
add_subdirectory(fuzz)

# Real-process suites (R1, R2, R5, R6, R7, disk): each executable is
# registered with label integration (CI-sized) and, where SLOW_TIMEOUT > 0,
# again as <name>_slow with label slow (MTMARL_REL_SCALE=slow: more trials,
# jobs and workers).
if(MTMARL_BUILD_TESTS AND TARGET mtctl AND TARGET mtcoord AND TARGET mtworker
   AND TARGET mtmarl_e2e_util)
  mtmarl_cc_library(NAME mtmarl_rel_util SRCS rel_util.cc HDRS rel_util.h
    DEPS mtmarl_e2e_util mtmarl_common)
  function(mtmarl_rel_test NAME CI_TIMEOUT SLOW_TIMEOUT)
    mtmarl_cc_test(NAME ${NAME} SRCS ${NAME}.cc DEPS mtmarl_rel_util ${ARGN}
      LABELS integration TIMEOUT ${CI_TIMEOUT} NEEDS mtctl mtcoord mtworker)
    if(SLOW_TIMEOUT GREATER 0)
      add_test(NAME ${NAME}_slow COMMAND ${NAME})
      set_tests_properties(${NAME}_slow PROPERTIES LABELS slow TIMEOUT ${SLOW_TIMEOUT}
        ENVIRONMENT "MTMARL_SOURCE_DIR=${PROJECT_SOURCE_DIR};MTMARL_BINARY_DIR=${PROJECT_BINARY_DIR};MTMARL_REL_SCALE=slow")
    endif()
  endfunction()
  mtmarl_rel_test(worker_kill_test 600 1800)
  # Whether this build's mtworker has the training core: then a train job
  # that is never leased fails the train/eval kill test instead of skipping.
  get_property(runs_train GLOBAL PROPERTY MTMARL_WORKER_RUNS_TRAIN)
  if(runs_train)
    set(runs_train 1)
  else()
    set(runs_train 0)
  endif()
  target_compile_definitions(worker_kill_test PRIVATE MTMARL_WORKER_RUNS_TRAIN=${runs_train})
  mtmarl_rel_test(coord_kill_test 300 1800)
  mtmarl_rel_test(worker_device_test 300 0)
  mtmarl_rel_test(reconnect_test 300 0)
  if(MTMARL_WITH_TORCH)  # needs an mtworker that trains
    mtmarl_rel_test(resume_test 300 0)
    mtmarl_rel_test(chaos_test 900 3600)
  endif()
  # disk_test and auth_tls_test speak raw gRPC; load_test and corrupt_test
  # use the client library.
  mtmarl_rel_test(disk_test 300 0 mtmarl_proto)
  mtmarl_rel_test(auth_tls_test 300 0 mtmarl_proto)
  mtmarl_rel_test(load_test 300 1800 mtmarl_rpc)
  mtmarl_rel_test(corrupt_test 300 0 mtmarl_rpc)
  target_compile_definitions(corrupt_test PRIVATE MTMARL_WORKER_RUNS_TRAIN=${runs_train})
endif()

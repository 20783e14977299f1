# tests/reliability: the suite that breaks things (docs/reliability.md).
if(TARGET mtmarl_sweep)
  mtmarl_cc_test(NAME sweep_corpus_test SRCS sweep_corpus_test.cc DEPS mtmarl_sweep
    LABELS unit)
endif()
add_subdirectory(fuzz)

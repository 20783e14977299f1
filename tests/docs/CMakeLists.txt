# tests/docs: checks of the figures that docs/ quotes and of the scripts that
# print them (Python 3, which deploy/install-deps.sh installs).
if(MTMARL_BUILD_TESTS)
  find_package(Python3 COMPONENTS Interpreter REQUIRED)
  # bench/summarize.py's one definition per verdict (the >= 30x evaluation target).
  add_test(NAME bench_summarize_test
    COMMAND Python3::Interpreter ${PROJECT_SOURCE_DIR}/bench/summarize_test.py)
  set_tests_properties(bench_summarize_test PROPERTIES LABELS unit TIMEOUT 60)
endif()

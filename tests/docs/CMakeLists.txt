# tests/docs: checks of the figures that docs/ quotes and of the scripts that
# print them (Python 3, which deploy/install-deps.sh installs).
if(MTMARL_BUILD_TESTS)
  find_package(Python3 COMPONENTS Interpreter REQUIRED)
  # bench/summarize.py's one definition per verdict (the >= 30x evaluation target).
  add_test(NAME bench_summarize_test
    COMMAND Python3::Interpreter ${PROJECT_SOURCE_DIR}/bench/summarize_test.py)
  set_tests_properties(bench_summarize_test PROPERTIES LABELS unit TIMEOUT 60)
endif()
if(MTMARL_BUILD_TESTS)
  # Every figure block of docs/performance.md and every docs/results/ record
  # names its commit and command.
  add_test(NAME docs_figures_test
    COMMAND Python3::Interpreter ${CMAKE_CURRENT_SOURCE_DIR}/docs_figures_test.py
            ${PROJECT_SOURCE_DIR})
  set_tests_properties(docs_figures_test PROPERTIES LABELS unit TIMEOUT 60)
endif()
if(MTMARL_BUILD_TESTS)
  # No tracked source or doc file cites the developers' specs (they do not
  # ship); the facts live in docs/.
  add_test(NAME no_spec_refs_test
    COMMAND Python3::Interpreter ${CMAKE_CURRENT_SOURCE_DIR}/no_spec_refs_test.py
            ${PROJECT_SOURCE_DIR})
  set_tests_properties(no_spec_refs_test PROPERTIES LABELS unit TIMEOUT 60)
endif()

# tests/e2e: real processes (mtctl, mtcoord, mtworker), real sockets on
# 127.0.0.1, real SQLite. Registered only when the programs are built; the
# pipeline and import suites also need an mtworker that runs train and eval
# jobs (the import suite also mtdata).
if(TARGET mtctl AND TARGET mtcoord AND TARGET mtworker)
  mtmarl_cc_library(NAME mtmarl_e2e_util SRCS e2e_util.cc HDRS e2e_util.h
    DEPS mtmarl_common nlohmann_json::nlohmann_json)
  mtmarl_cc_test(NAME e2e_local_cluster_test SRCS local_cluster_e2e_test.cc
    DEPS mtmarl_e2e_util mtmarl_ctl_core LABELS integration TIMEOUT 300
    NEEDS mtctl mtcoord mtworker)
  mtmarl_cc_test(NAME e2e_report_db_test SRCS report_db_e2e_test.cc
    DEPS mtmarl_e2e_util mtmarl_store mtmarl_sweep mtmarl_sha256 LABELS integration
    TIMEOUT 120 NEEDS mtctl mtcoord)
  # Headless Chromium on mtcoord's web console (skips without chromium).
  mtmarl_cc_test(NAME e2e_console_browser_test SRCS console_browser_e2e_test.cc
    DEPS mtmarl_e2e_util mtmarl_console_fixture LABELS integration TIMEOUT 300
    NEEDS mtctl mtcoord)
  get_property(runs_train GLOBAL PROPERTY MTMARL_WORKER_RUNS_TRAIN)
  if(runs_train)
    mtmarl_cc_test(NAME e2e_pipeline_test SRCS pipeline_e2e_test.cc
      DEPS mtmarl_e2e_util mtmarl_ctl_core LABELS integration TIMEOUT 600
      NEEDS mtctl mtcoord mtworker)
    if(TARGET mtdata)
      mtmarl_cc_test(NAME e2e_import_test SRCS import_e2e_test.cc
        DEPS mtmarl_e2e_util mtmarl_common LABELS integration TIMEOUT 300
        NEEDS mtctl mtcoord mtworker mtdata)
    endif()
  endif()
endif()

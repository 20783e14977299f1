# mtmarl_store: the coordinator's SQLite index + job state machine.
find_package(SQLite3 REQUIRED)
find_package(OpenSSL REQUIRED)

mtmarl_cc_library(NAME mtmarl_store
  SRCS db.cc schema.cc store.cc store_artifacts.cc store_backup.cc
       store_control.cc store_leases.cc store_queries.cc store_reports.cc
       store_results.cc store_submit.cc
  HDRS db.h schema.h store.h store_internal.h
  DEPS mtmarl_common mtmarl_proto mtmarl_sweep SQLite::SQLite3 OpenSSL::Crypto
       nlohmann_json::nlohmann_json absl::status absl::statusor absl::strings)

mtmarl_cc_test(NAME store_test SRCS store_test.cc DEPS mtmarl_store LABELS unit)

# coord_bench: mtcoord load benchmark (docs/coordinator.md, docs/performance.md).
find_package(CLI11 CONFIG REQUIRED)
find_package(SQLite3 REQUIRED)
mtmarl_cc_binary(NAME coord_bench SRCS coord_bench.cc
  DEPS mtmarl_coord_service mtmarl_coord_client CLI11::CLI11 SQLite::SQLite3)

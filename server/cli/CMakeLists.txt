# mtcoord: the coordinator binary.
find_package(CLI11 CONFIG REQUIRED)
mtmarl_cc_binary(NAME mtcoord SRCS mtcoord_main.cc
  DEPS mtmarl_coord_service mtmarl_console CLI11::CLI11 yaml-cpp absl::synchronization)

mtmarl_cc_test(NAME mtcoord_cli_test SRCS mtcoord_cli_test.cc DEPS mtmarl_rpc
  LABELS integration NEEDS mtcoord)
# /metrics over HTTP and grpc.health.v1 from another process (docs/coordinator.md "Operations").
mtmarl_cc_test(NAME mtcoord_endpoints_test SRCS mtcoord_endpoints_test.cc
  DEPS mtmarl_rpc LABELS integration TIMEOUT 120 NEEDS mtcoord)

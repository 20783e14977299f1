# rpc/: the one C++ client of mtcoord (mtctl, mtworker, tests, benches).
# May include proto/ and common/ only.
mtmarl_cc_library(NAME mtmarl_rpc
  SRCS client.cc resolve.cc retry.cc artifacts.cc
  HDRS client.h resolve.h retry.h artifacts.h
  DEPS mtmarl_common mtmarl_sha256 mtmarl_proto mtmarl_grpc_status absl::status
       absl::statusor absl::strings Threads::Threads)

mtmarl_cc_test(NAME rpc_test SRCS rpc_test.cc DEPS mtmarl_rpc)

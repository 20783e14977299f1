# mtmarl_coord_client: the C++ client of mtcoord (tests and coord_bench).
mtmarl_cc_library(NAME mtmarl_coord_client
  SRCS coord_client.cc
  HDRS coord_client.h
  DEPS mtmarl_common mtmarl_proto mtmarl_digest absl::status absl::statusor absl::strings)

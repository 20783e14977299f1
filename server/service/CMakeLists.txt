# mtmarl_coord_service: the gRPC services, auth, metrics and server lifecycle.
find_package(prometheus-cpp CONFIG REQUIRED)

mtmarl_cc_library(NAME mtmarl_coord_service
  SRCS server.cc auth.cc metrics.cc
  HDRS server.h auth.h metrics.h
  DEPS mtmarl_store mtmarl_blobs mtmarl_sweep mtmarl_grpc_server mtmarl_grpc_status prometheus-cpp::core
       prometheus-cpp::pull)

mtmarl_cc_test(NAME coord_service_test SRCS service_test.cc
  DEPS mtmarl_coord_service mtmarl_rpc LABELS integration)

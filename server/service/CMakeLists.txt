# mtmarl_coord_service: the gRPC services (one class each), their shared
# context, auth, metrics and the server lifecycle.
find_package(prometheus-cpp CONFIG REQUIRED)

mtmarl_cc_library(NAME mtmarl_coord_service
  SRCS server.cc service_context.cc coordinator_service.cc worker_service.cc
       artifact_service.cc auth.cc metrics.cc
  HDRS server.h server_config.h service_context.h coordinator_service.h
       worker_service.h artifact_service.h auth.h metrics.h
  DEPS mtmarl_store mtmarl_blobs mtmarl_sweep mtmarl_grpc_server mtmarl_grpc_status
       prometheus-cpp::core
       prometheus-cpp::pull)

mtmarl_cc_test(NAME coord_service_test SRCS service_test.cc
  DEPS mtmarl_coord_service mtmarl_rpc LABELS integration)

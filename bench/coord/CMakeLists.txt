# coord_bench: mtcoord load benchmark (docs/coordinator.md, docs/performance.md).
# Not in a training-core-only build (no gRPC there).
if(NOT TARGET mtmarl_coord_service)
  return()
endif()
find_package(CLI11 CONFIG REQUIRED)
find_package(SQLite3 REQUIRED)
find_package(gRPC CONFIG REQUIRED)
find_program(GRPC_CPP_PLUGIN grpc_cpp_plugin REQUIRED)

# Bench-only Ping service (the raw gRPC floor); generated into the build dir.
set(PING_GEN ${CMAKE_CURRENT_BINARY_DIR}/gen)
file(MAKE_DIRECTORY ${PING_GEN})
add_custom_command(
  OUTPUT ${PING_GEN}/ping.pb.cc ${PING_GEN}/ping.pb.h
         ${PING_GEN}/ping.grpc.pb.cc ${PING_GEN}/ping.grpc.pb.h
  COMMAND protobuf::protoc
    --proto_path=${CMAKE_CURRENT_SOURCE_DIR}
    --cpp_out=${PING_GEN}
    --grpc_out=${PING_GEN}
    --plugin=protoc-gen-grpc=${GRPC_CPP_PLUGIN}
    ${CMAKE_CURRENT_SOURCE_DIR}/ping.proto
  DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/ping.proto protobuf::protoc
  COMMENT "protoc bench ping.proto")
add_library(coord_bench_ping STATIC
  ${PING_GEN}/ping.pb.cc ${PING_GEN}/ping.grpc.pb.cc)
target_include_directories(coord_bench_ping PUBLIC ${PING_GEN})
target_compile_options(coord_bench_ping PRIVATE -w)
set_target_properties(coord_bench_ping PROPERTIES UNITY_BUILD OFF)  # protoc output
target_link_libraries(coord_bench_ping PUBLIC protobuf::libprotobuf gRPC::grpc++)

mtmarl_cc_binary(NAME coord_bench SRCS coord_bench.cc
  DEPS mtmarl_coord_service mtmarl_rpc coord_bench_ping CLI11::CLI11
       SQLite::SQLite3 absl::synchronization)

# All .proto files under proto/mtmarl/v1 compile into one library, mtmarl_proto,
# with messages (protoc) and services (grpc_cpp_plugin). Generated headers are
# included as "mtmarl/v1/<name>.pb.h" / ".grpc.pb.h".
find_package(Protobuf REQUIRED)
find_package(gRPC CONFIG REQUIRED)
find_program(GRPC_CPP_PLUGIN grpc_cpp_plugin REQUIRED)

file(GLOB MTMARL_PROTOS CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/mtmarl/v1/*.proto)
set(GEN_DIR ${CMAKE_CURRENT_BINARY_DIR}/gen)
file(MAKE_DIRECTORY ${GEN_DIR})
set(PROTO_SRCS)
set(PROTO_HDRS)
foreach(proto ${MTMARL_PROTOS})
  get_filename_component(name ${proto} NAME_WE)
  set(base ${GEN_DIR}/mtmarl/v1/${name})
  add_custom_command(
    OUTPUT ${base}.pb.cc ${base}.pb.h ${base}.grpc.pb.cc ${base}.grpc.pb.h
    COMMAND protobuf::protoc
      --proto_path=${CMAKE_CURRENT_SOURCE_DIR}
      --cpp_out=${GEN_DIR}
      --grpc_out=${GEN_DIR}
      --plugin=protoc-gen-grpc=${GRPC_CPP_PLUGIN}
      ${proto}
    DEPENDS ${proto} protobuf::protoc
    COMMENT "protoc ${name}.proto")
  list(APPEND PROTO_SRCS ${base}.pb.cc ${base}.grpc.pb.cc)
  list(APPEND PROTO_HDRS ${base}.pb.h ${base}.grpc.pb.h)
endforeach()

add_library(mtmarl_proto STATIC ${PROTO_SRCS} ${PROTO_HDRS})
target_include_directories(mtmarl_proto PUBLIC ${GEN_DIR})
target_compile_options(mtmarl_proto PRIVATE -w)
# protoc output defines file-level statics with the same names: one TU each.
set_target_properties(mtmarl_proto PROPERTIES UNITY_BUILD OFF)
target_link_libraries(mtmarl_proto PUBLIC protobuf::libprotobuf gRPC::grpc++)

# What every gRPC server binary links: health checking and reflection.
add_library(mtmarl_grpc_server INTERFACE)
target_link_libraries(mtmarl_grpc_server INTERFACE mtmarl_proto gRPC::grpc++_reflection)

# The one grpc::Status <-> absl::Status mapping (server and rpc/ client).
mtmarl_cc_library(NAME mtmarl_grpc_status
  SRCS grpc_status.cc
  HDRS grpc_status.h
  DEPS absl::status gRPC::grpc++)

// File: proto/grpc_status.h
//
// The one mapping between grpc::Status and absl::Status. The two code enums
// share their numbering (both follow google.rpc.Code), so the code is kept
// and the message carried over. The server answers with ToGrpcStatus; the
// client library (rpc/client.h) starts from FromGrpcStatus and rewrites
// connection and credential failures into readable lines. Thread-safe.
#ifndef MTMARL_PROTO_GRPC_STATUS_H_
#define MTMARL_PROTO_GRPC_STATUS_H_

#include "absl/status/status.h"
#include "grpcpp/support/status.h"

namespace mtmarl {

// Same code and message; OK maps to OK.
absl::Status FromGrpcStatus(const grpc::Status& status);
grpc::Status ToGrpcStatus(const absl::Status& status);

}  // namespace mtmarl

#endif  // MTMARL_PROTO_GRPC_STATUS_H_

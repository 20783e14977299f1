# mtmarl_blobs: content-addressed artifact storage (local disk backend).
mtmarl_cc_library(NAME mtmarl_blobs
  SRCS blob_store.cc
  HDRS blob_store.h
  DEPS mtmarl_common mtmarl_sha256 absl::status absl::statusor absl::strings)

// File: worker/model/device.h
//
// Which LibTorch device a network runs on, from the "device" a user writes
// (train config, --device). Stateless.
#ifndef MTMARL_WORKER_MODEL_DEVICE_H_
#define MTMARL_WORKER_MODEL_DEVICE_H_

#include <string>

#include "absl/status/statusor.h"

namespace mtmarl::model {

// Resolves "auto" | "cpu" | "cuda[:K]" to a device string ("cpu", "cuda:0").
// UNAVAILABLE if cuda is requested but LibTorch sees no CUDA device;
// INVALID_ARGUMENT for anything else.
absl::StatusOr<std::string> ResolveDevice(const std::string& requested);

}  // namespace mtmarl::model

#endif  // MTMARL_WORKER_MODEL_DEVICE_H_

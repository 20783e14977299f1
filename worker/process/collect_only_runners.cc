// MakeRunners for a build without the training core: collect jobs only, no
// CUDA. (torch_runners.cc is the other implementation; CMake links one.)
#include "worker/process/runners.h"

namespace mtmarl::worker {

bool CudaAvailable() { return false; }

std::map<mtmarl::v1::JobKind, JobRunner> MakeRunners() {
  return {{mtmarl::v1::COLLECT, RunCollect}};
}

}  // namespace mtmarl::worker

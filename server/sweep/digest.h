// File: server/sweep/digest.h
//
// Forwards to common/sha256.h, where the SHA-256 helpers now live (the RPC
// client needs them and may not include server/). Kept so that the server
// files reworked in parallel (sweep.cc, sweep_test.cc, service/server.cc,
// store/store_test.cc) build unchanged; include common/sha256.h instead and
// delete this header once they have moved.
#ifndef MTMARL_SERVER_SWEEP_DIGEST_H_
#define MTMARL_SERVER_SWEEP_DIGEST_H_

#include "common/sha256.h"

namespace mtmarl::sweep {

using ::mtmarl::ArtifactDigest;
using ::mtmarl::IsValidDigest;
using ::mtmarl::Sha256Hasher;
using ::mtmarl::Sha256Hex;
using ::mtmarl::ShortHash;

}  // namespace mtmarl::sweep

#endif  // MTMARL_SERVER_SWEEP_DIGEST_H_

#include "worker/runtime/allocator.h"

#include <malloc.h>

#include <algorithm>
#include <climits>
#include <cstdlib>
#include <cstring>

namespace mtmarl {

absl::Status ConfigureAllocator(const AllocatorConfig& config) {
  const char* defaults = std::getenv("MTMARL_MALLOC_DEFAULTS");
  if (defaults != nullptr && std::strcmp(defaults, "1") == 0) {
    return absl::OkStatus();
  }
  if (config.keep_large_blocks && mallopt(M_MMAP_MAX, 0) != 1) {
    return absl::InternalError("mallopt(M_MMAP_MAX, 0) was refused");
  }
  if (config.single_arena && mallopt(M_ARENA_MAX, 1) != 1) {
    return absl::InternalError("mallopt(M_ARENA_MAX, 1) was refused");
  }
  // mallopt takes an int: larger thresholds mean "about 2 GiB".
  const int trim =
      static_cast<int>(std::min<size_t>(config.trim_threshold_bytes, INT_MAX));
  if (mallopt(M_TRIM_THRESHOLD, trim) != 1) {
    return absl::InternalError("mallopt(M_TRIM_THRESHOLD) was refused");
  }
  return absl::OkStatus();
}

}  // namespace mtmarl

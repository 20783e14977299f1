// Process-wide heap settings for the programs that train and evaluate.
//
// Why: LibTorch allocates its large activations and gradients (tens of MB each
// at B = 480, T = 20) with malloc, and glibc serves blocks above its mmap
// threshold (at most 32 MB) with a fresh mmap that free() unmaps again. Every
// update then re-faults and zeroes gigabytes of pages: on the 2-core VM this
// was ~55 % of a BC update at embed 64 (kernel page faults and memset), and
// the update ran 2.2x slower than with the blocks kept. ConfigureAllocator
// serves every block from the heap and keeps freed memory for reuse (up to
// `trim_threshold_bytes` free at the top before it is returned to the OS).
// It also keeps one arena: a thread's own arena (mtworker trains in a job
// thread) lives in 64 MB mmap'd heaps and falls back to a per-block mmap for
// anything larger, whatever M_MMAP_MAX says.
// Peak RSS is unchanged (measured: 2.9 GB either way, Oryx embed 128).
//
// Call once at the start of main(), before other threads start. Not
// thread-safe; a no-op when MTMARL_MALLOC_DEFAULTS=1 is set (glibc defaults,
// e.g. to compare).
#ifndef MTMARL_WORKER_RUNTIME_ALLOCATOR_H_
#define MTMARL_WORKER_RUNTIME_ALLOCATOR_H_

#include <cstddef>

#include "absl/status/status.h"

namespace mtmarl {

struct AllocatorConfig {
  // Serve large blocks from the heap, never with per-block mmap.
  bool keep_large_blocks = true;
  // Every thread allocates from the main heap (M_ARENA_MAX = 1). The
  // programs that call this have a few threads and no allocation in their
  // hot loops, so the shared lock costs nothing measurable.
  bool single_arena = true;
  // Free memory at the top of the heap beyond this is returned to the OS
  // (capped at INT_MAX bytes, mallopt's limit).
  size_t trim_threshold_bytes = size_t{1} << 30;  // 1 GiB
};

// Applies `config` (mallopt). Returns an error if glibc refused a setting.
absl::Status ConfigureAllocator(const AllocatorConfig& config = {});

}  // namespace mtmarl

#endif  // MTMARL_WORKER_RUNTIME_ALLOCATOR_H_

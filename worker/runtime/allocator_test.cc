// ConfigureAllocator's effect, measured with the kernel's own count of minor
// page faults: a 64 MB block freed and allocated again costs ~16k faults per
// round with glibc's defaults (mmap + munmap each time) and none once the
// heap keeps it, also for a 100 MB block in another thread (a thread arena
// would mmap it whatever M_MMAP_MAX says). Its own executable: mallopt settings
// are process-wide.
#include "worker/runtime/allocator.h"

#include <sys/resource.h>

#include <cstdlib>
#include <cstring>
#include <thread>

#include "gtest/gtest.h"

namespace mtmarl {
namespace {

long MinorFaults() {
  rusage u;
  ::getrusage(RUSAGE_SELF, &u);
  return u.ru_minflt;
}

// Minor faults of `rounds` rounds of malloc + touch every page + free.
long FaultsOfReuse(size_t bytes, int rounds) {
  const long before = MinorFaults();
  for (int r = 0; r < rounds; ++r) {
    char* p = static_cast<char*>(std::malloc(bytes));
    if (p == nullptr) return -1;
    for (size_t i = 0; i < bytes; i += 4096) p[i] = static_cast<char>(r + i);
    // Keep the writes observable so they are not optimised away.
    volatile char sink = p[bytes / 2];
    (void)sink;
    std::free(p);
  }
  return MinorFaults() - before;
}

TEST(AllocatorTest, KeptLargeBlocksAreReusedWithoutPageFaults) {
  ::unsetenv("MTMARL_MALLOC_DEFAULTS");
  constexpr size_t kBytes = size_t{64} << 20;
  constexpr long kPages = kBytes / 4096;
  // glibc defaults: every round maps fresh pages.
  const long defaults = FaultsOfReuse(kBytes, 4);
  EXPECT_GT(defaults, 3 * kPages) << "glibc kept the block already";
  ASSERT_TRUE(ConfigureAllocator().ok());
  (void)FaultsOfReuse(kBytes, 1);  // grows the heap once
  const long kept = FaultsOfReuse(kBytes, 4);
  EXPECT_LT(kept, kPages / 10) << "defaults " << defaults;

  constexpr size_t kThreadBytes = size_t{100} << 20;
  long in_thread = -1;
  std::thread t([&] {
    (void)FaultsOfReuse(kThreadBytes, 1);
    in_thread = FaultsOfReuse(kThreadBytes, 4);
  });
  t.join();
  // getrusage(RUSAGE_SELF) counts every thread's faults.
  EXPECT_GE(in_thread, 0);
  EXPECT_LT(in_thread, kThreadBytes / 4096 / 10);
}

}  // namespace
}  // namespace mtmarl

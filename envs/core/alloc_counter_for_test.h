// File: envs/core/alloc_counter_for_test.h
//
// Test-only: replaces global operator new/delete to count heap allocations,
// so tests can assert "no allocation per step". Include in exactly ONE
// translation unit of a test binary. Counting is on only inside an
// AllocationCounter's lifetime (any thread).
#ifndef MTMARL_ENVS_CORE_ALLOC_COUNTER_FOR_TEST_H_
#define MTMARL_ENVS_CORE_ALLOC_COUNTER_FOR_TEST_H_

#include <atomic>
#include <cstdlib>
#include <new>

namespace mtmarl::envs::alloc_test {
inline std::atomic<bool> g_counting{false};
inline std::atomic<long> g_allocations{0};

class AllocationCounter {
 public:
  AllocationCounter() {
    g_allocations = 0;
    g_counting = true;
  }
  ~AllocationCounter() { g_counting = false; }
  long count() const { return g_allocations.load(); }
};
}  // namespace mtmarl::envs::alloc_test

// GCC warns that free() gets pointers from a "mismatched" operator new; with
// both replaced here, they are malloc's.
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wmismatched-new-delete"
void* operator new(std::size_t n) {
  if (mtmarl::envs::alloc_test::g_counting.load(std::memory_order_relaxed)) {
    mtmarl::envs::alloc_test::g_allocations.fetch_add(
        1, std::memory_order_relaxed);
  }
  if (void* p = std::malloc(n == 0 ? 1 : n)) return p;
  throw std::bad_alloc();
}
void* operator new[](std::size_t n) { return operator new(n); }
void operator delete(void* p) noexcept { std::free(p); }
void operator delete[](void* p) noexcept { std::free(p); }
void operator delete(void* p, std::size_t) noexcept { std::free(p); }
void operator delete[](void* p, std::size_t) noexcept { std::free(p); }
#pragma GCC diagnostic pop

#endif  // MTMARL_ENVS_CORE_ALLOC_COUNTER_FOR_TEST_H_

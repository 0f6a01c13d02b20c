// Interposes malloc/calloc/realloc for the test executables and counts calls made while an
// AllocationCounter is alive. Uses glibc's __libc_* entry points for the real work.
#include <cstddef>

#include "test_support.hpp"

extern "C" {
void* __libc_malloc(std::size_t);
void* __libc_calloc(std::size_t, std::size_t);
void* __libc_realloc(void*, std::size_t);
}

namespace {
thread_local int t_active = 0;
thread_local long t_count = 0;
}  // namespace

extern "C" void* malloc(std::size_t size) {
  if (t_active) ++t_count;
  return __libc_malloc(size);
}
extern "C" void* calloc(std::size_t n, std::size_t size) {
  if (t_active) ++t_count;
  return __libc_calloc(n, size);
}
extern "C" void* realloc(void* p, std::size_t size) {
  if (t_active) ++t_count;
  return __libc_realloc(p, size);
}

namespace rangeguard_test {
AllocationCounter::AllocationCounter() : start_(t_count) { ++t_active; }
AllocationCounter::~AllocationCounter() { --t_active; }
long AllocationCounter::count() const { return t_count - start_; }
}  // namespace rangeguard_test

// Counts heap allocations made while an AllocationCounter is alive. Plain builds interpose
// malloc/calloc/realloc (glibc's __libc_* entry points do the real work); AddressSanitizer builds
// (RANGEGUARD_SANITIZE=address,...), where ASan owns malloc, count through its allocation hook.
#include <cstddef>

#include "test_support.hpp"

#if defined(__SANITIZE_ADDRESS__)
#define RANGEGUARD_TEST_ASAN 1
#elif defined(__has_feature)
#if __has_feature(address_sanitizer)
#define RANGEGUARD_TEST_ASAN 1
#endif
#endif

namespace {
thread_local int t_active = 0;
thread_local long t_count = 0;
}  // namespace

#ifdef RANGEGUARD_TEST_ASAN
// From <sanitizer/allocator_interface.h> (not shipped with every compiler's headers).
extern "C" int __sanitizer_install_malloc_and_free_hooks(void (*malloc_hook)(const volatile void*, std::size_t),
                                                          void (*free_hook)(const volatile void*));

namespace {
void on_malloc(const volatile void*, std::size_t) {
  if (t_active) ++t_count;
}
void on_free(const volatile void*) {}
const int g_hooks_installed = __sanitizer_install_malloc_and_free_hooks(on_malloc, on_free);
}  // namespace
#else
extern "C" {
void* __libc_malloc(std::size_t);
void* __libc_calloc(std::size_t, std::size_t);
void* __libc_realloc(void*, std::size_t);
}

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

#endif

namespace rangeguard_test {
AllocationCounter::AllocationCounter() : start_(t_count) { ++t_active; }
AllocationCounter::~AllocationCounter() { --t_active; }
long AllocationCounter::count() const { return t_count - start_; }
}  // namespace rangeguard_test

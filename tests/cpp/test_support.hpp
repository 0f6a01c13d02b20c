#pragma once
// Shared helpers for the C++ tests: command-line count/seed and a heap-allocation counter.
#include <cstdint>

namespace rangeguard_test {

/// Number of random cases a randomized test should run: --count=N (default given by the test,
/// scaled by N / 1 when --count is passed: the value replaces the default).
int count(int default_count);
/// Seed for randomized tests: --seed=S (default 20261214).
std::uint64_t seed();

/// Counts malloc/calloc/realloc calls made by this thread while a guard is alive.
/// The counter interposes the C allocation functions, so it sees Eigen's and operator new's
/// allocations alike (glibc only).
class AllocationCounter {
 public:
  AllocationCounter();
  ~AllocationCounter();
  AllocationCounter(const AllocationCounter&) = delete;
  AllocationCounter& operator=(const AllocationCounter&) = delete;
  long count() const;

 private:
  long start_;
};

}  // namespace rangeguard_test

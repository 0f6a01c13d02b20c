#include <gtest/gtest.h>

#include <cstdlib>
#include <cstring>
#include <string>

#include "test_support.hpp"

namespace {
int g_count = -1;
std::uint64_t g_seed = 20261214u;
}  // namespace

namespace rangeguard_test {
int count(int default_count) { return g_count > 0 ? g_count : default_count; }
std::uint64_t seed() { return g_seed; }
}  // namespace rangeguard_test

int main(int argc, char** argv) {
  ::testing::InitGoogleTest(&argc, argv);
  for (int i = 1; i < argc; ++i) {
    if (std::strncmp(argv[i], "--count=", 8) == 0) g_count = std::atoi(argv[i] + 8);
    else if (std::strncmp(argv[i], "--seed=", 7) == 0) g_seed = std::strtoull(argv[i] + 7, nullptr, 10);
  }
  return RUN_ALL_TESTS();
}

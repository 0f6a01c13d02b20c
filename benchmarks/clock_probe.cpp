// Machine probe for docs/bench.md: what one steady_clock::now() costs (every solve_time_us and
// total_time_us contains about one), and the time of one dependent integer add (one cycle on any
// x86-64 core), i.e. the clock rate this process actually gets. Medians of ROUNDS rounds.
//
//   build/tests/benchmarks/clock_probe [ROUNDS=7]
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <vector>

#include "cli_args.hpp"

int main(int argc, char** argv) {
  long rounds = 7;
  if (argc > 2 || (argc > 1 && !rangeguard::bench::parse_int(argv[1], 1, 1000, rounds))) {
    std::fprintf(stderr, "usage: clock_probe [ROUNDS=7, 1..1000]\n");
    return 2;
  }
  using Clock = std::chrono::steady_clock;
  std::vector<double> now_ns, add_ns;
  for (int r = 0; r < rounds; ++r) {
    constexpr long kReads = 200000, kAdds = 50000000;
    auto t0 = Clock::now();
    Clock::time_point t{};
    for (long i = 0; i < kReads; ++i) t = Clock::now();
    auto t1 = Clock::now();
    now_ns.push_back(std::chrono::duration<double, std::nano>(t1 - t0).count() / kReads);
    long x = static_cast<long>(t.time_since_epoch().count() & 1);
    t0 = Clock::now();
    for (long i = 0; i < kAdds; ++i) {
      x += i;
      asm volatile("" : "+r"(x));  // one dependent add per iteration, kept by the compiler
    }
    t1 = Clock::now();
    add_ns.push_back(std::chrono::duration<double, std::nano>(t1 - t0).count() / kAdds);
    if (x == 42) std::printf(" ");
  }
  auto median = [](std::vector<double> v) {
    std::nth_element(v.begin(), v.begin() + v.size() / 2, v.end());
    return v[v.size() / 2];
  };
  const double add = median(add_ns);
  std::printf("steady_clock::now(): %.1f ns; dependent add: %.3f ns (%.2f GHz effective); medians of %d rounds\n",
              median(now_ns), add, 1.0 / add, static_cast<int>(rounds));
  return 0;
}

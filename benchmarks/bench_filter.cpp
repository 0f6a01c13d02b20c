// Google Benchmark: one SafetyFilter::filter call (SVD + QP assembly + solve) at the paper's
// sizes, with a wall, a sphere and joint-rate limits, on the smooth and random Jacobian
// sequences of filter_cases.hpp (the same cases `rangeguard bench` times through the Python
// extension). Besides Google Benchmark's own statistics each case reports the median and worst
// per-call time measured by the filter itself (total_time_us).
//
//   build/<dir>/benchmarks/bench_filter --benchmark_repetitions=5 --benchmark_report_aggregates_only=true
#include <benchmark/benchmark.h>

#include <algorithm>
#include <string>
#include <utility>
#include <vector>

#include "filter_cases.hpp"

namespace {

using namespace rangeguard;

void BM_SafetyFilter(benchmark::State& state) {
  const int m = static_cast<int>(state.range(0)), n = static_cast<int>(state.range(1));
  const auto mode = static_cast<FeasibilityMode>(state.range(2));
  const bool smooth = state.range(3) != 0;
  const auto decomposition = static_cast<Decomposition>(state.range(4));
  SafetyFilter filter = bench::make_benchmark_filter(m, n, mode, decomposition);
  FilterOutput out = filter.make_output();
  const bench::FilterCase c = bench::make_filter_case(m, n, smooth);
  std::vector<double> per_call;
  per_call.reserve(1 << 20);
  std::size_t k = 0;
  long failures = 0;
  for (auto _ : state) {
    const std::size_t i = k++ % bench::kSamples;
    const Status st = filter.filter(c.J[i], c.x[i], c.u_nom[i], out);
    benchmark::DoNotOptimize(out.qdot.data());
    if (!is_success(st)) ++failures;
    if (per_call.size() < per_call.capacity()) per_call.push_back(out.total_time_us);
  }
  std::sort(per_call.begin(), per_call.end());
  if (!per_call.empty()) {
    state.counters["median_call_us"] = per_call[per_call.size() / 2];
    state.counters["p99_call_us"] = per_call[static_cast<std::size_t>(0.99 * (per_call.size() - 1))];
    state.counters["max_call_us"] = per_call.back();
  }
  state.counters["failures"] = static_cast<double>(failures);
  state.SetLabel(std::string(to_string(mode)) + " " + to_string(decomposition) + (smooth ? " smooth" : " random"));
}

void sizes(benchmark::internal::Benchmark* b) {
  // Every mode with the SVD (decomposition 0), and range_space with the certified QR (1) as well.
  for (int smooth : {1, 0})
    for (auto [mode, dec] : {std::pair{3, 0}, std::pair{2, 0}, std::pair{1, 0}, std::pair{0, 0}, std::pair{3, 1}})
      for (auto mn : {std::pair{6, 5}, std::pair{6, 7}, std::pair{9, 7}})
        b->Args({mn.first, mn.second, mode, smooth, dec});
  b->ArgNames({"m", "n", "mode", "smooth", "decomposition"});
}

}  // namespace

BENCHMARK(BM_SafetyFilter)->Apply(sizes)->Unit(benchmark::kMicrosecond);
BENCHMARK_MAIN();

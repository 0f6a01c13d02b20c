// Google Benchmark: one SafetyFilter::filter call (SVD + QP assembly + solve) at the paper's
// sizes, with a wall, a sphere and joint-rate limits. Two input sequences:
//   random  - unrelated seeded Jacobians, every call decomposes a new matrix from scratch
//             (the SVD's warm start cannot help: the worst case);
//   smooth  - a closed smooth path J(k) = A cos(wk) + B sin(wk), w = 2π/2048, as a control loop
//             sees it (≈ 0.3 % change per sample), where the warm-started SVD needs ~2 sweeps. Besides Google Benchmark's own statistics each case
// reports the median and worst per-call time measured by the filter itself (total_time_us).
//
//   build/<dir>/benchmarks/bench_filter --benchmark_repetitions=5 --benchmark_report_aggregates_only=true
#include <benchmark/benchmark.h>

#include <Eigen/Core>
#include <algorithm>
#include <memory>
#include <cmath>
#include <random>
#include <string>
#include <vector>

#include "rangeguard/safety_filter.hpp"

namespace {

using namespace rangeguard;

struct Case {
  std::vector<Eigen::MatrixXd> J;
  std::vector<Eigen::VectorXd> x, u_nom;
};

// Task state: x[0:3] is a position block (wall and sphere act on it). Each sample is built so
// that both barriers hold at x (h > 0), and u_nom pushes towards the wall so rows become active.
constexpr int kSamples = 2048;

Case make_case(int m, int n, bool smooth, unsigned seed) {
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> N(0.0, 1.0);
  Case c;
  Eigen::MatrixXd A(m, n), B(m, n);
  for (int i = 0; i < m; ++i)
    for (int j = 0; j < n; ++j) {
      A(i, j) = N(rng);
      B(i, j) = N(rng);
    }
  for (int s = 0; s < kSamples; ++s) {
    Eigen::MatrixXd J(m, n);
    if (smooth) {
      const double w = 2.0 * 3.14159265358979323846 * s / kSamples;
      J = A * std::cos(w) + B * std::sin(w);
    } else {
      for (int i = 0; i < m; ++i)
        for (int j = 0; j < n; ++j) J(i, j) = N(rng);
    }
    Eigen::VectorXd x(m), u(m);
    for (int i = 0; i < m; ++i) {
      x(i) = 0.3 * N(rng);
      u(i) = N(rng);
    }
    x(2) = 0.05 + 0.05 * std::abs(N(rng));  // above the wall z >= 0
    x(0) = 0.6 + 0.1 * std::abs(N(rng));    // outside the sphere at the origin (radius 0.3)
    u(2) = -1.0;                            // towards the wall
    c.J.push_back(J);
    c.x.push_back(x);
    c.u_nom.push_back(u);
  }
  return c;
}

void BM_SafetyFilter(benchmark::State& state) {
  const int m = static_cast<int>(state.range(0)), n = static_cast<int>(state.range(1));
  const auto mode = static_cast<FeasibilityMode>(state.range(2));
  const bool smooth = state.range(3) != 0;
  SafetyFilterSettings s;
  s.task_dim = m;
  s.joint_dim = n;
  s.mode = mode;
  s.dt = 0.005;
  s.joint_velocity_limit = Eigen::VectorXd::Constant(n, 0.5);
  std::vector<BarrierPtr> barriers = {
      std::make_shared<HalfSpace>(Eigen::Vector3d(0, 0, 1), 0.0, 20.0, 0, "wall"),
      std::make_shared<SphereObstacle>(Eigen::Vector3d(0, 0, 0), 0.3, 20.0, 0, "sphere")};
  SafetyFilter filter(s, barriers);
  FilterOutput out = filter.make_output();
  const Case c = make_case(m, n, smooth, 7u);
  std::vector<double> per_call;
  per_call.reserve(1 << 20);
  std::size_t k = 0;
  long failures = 0;
  for (auto _ : state) {
    const std::size_t i = k++ % kSamples;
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
  state.SetLabel(std::string(to_string(mode)) + (smooth ? " smooth" : " random"));
}

void sizes(benchmark::internal::Benchmark* b) {
  for (int smooth : {1, 0})
    for (int mode : {3, 2, 1, 0})
      for (auto mn : {std::pair{6, 5}, std::pair{6, 7}, std::pair{9, 7}})
        b->Args({mn.first, mn.second, mode, smooth});
  b->ArgNames({"m", "n", "mode", "smooth"});
}

}  // namespace

BENCHMARK(BM_SafetyFilter)->Apply(sizes)->Unit(benchmark::kMicrosecond);
BENCHMARK_MAIN();

#include "filter_cases.hpp"

#include <chrono>
#include <cmath>
#include <memory>
#include <random>
#include <stdexcept>
#include <string>

namespace rangeguard::bench {

FilterCase make_filter_case(int m, int n, bool smooth, unsigned seed) {
  if (m < 3 || n < 1)
    throw std::invalid_argument("make_filter_case: need task_dim m >= 3 (a 3-D position block) and joint_dim n >= 1, got m = " +
                                std::to_string(m) + ", n = " + std::to_string(n));
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> N(0.0, 1.0);
  FilterCase c;
  c.J.reserve(kSamples);
  c.x.reserve(kSamples);
  c.u_nom.reserve(kSamples);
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

SafetyFilter make_benchmark_filter(int m, int n, FeasibilityMode mode, Decomposition decomposition) {
  SafetyFilterSettings s;
  s.rank.decomposition = decomposition;
  s.task_dim = m;
  s.joint_dim = n;
  s.mode = mode;
  s.dt = 0.005;
  s.joint_velocity_limit = Eigen::VectorXd::Constant(n, 0.5);
  std::vector<BarrierPtr> barriers = {
      std::make_shared<HalfSpace>(Eigen::Vector3d(0, 0, 1), 0.0, 20.0, 0, "wall"),
      std::make_shared<SphereObstacle>(Eigen::Vector3d(0, 0, 0), 0.3, 20.0, 0, "sphere")};
  return SafetyFilter(s, barriers);
}

FilterTiming time_filter_calls(int m, int n, FeasibilityMode mode, bool smooth, int calls, unsigned seed,
                               Decomposition decomposition) {
  if (calls < 1) throw std::invalid_argument("time_filter_calls: calls must be >= 1, got " + std::to_string(calls));
  const FilterCase c = make_filter_case(m, n, smooth, seed);
  SafetyFilter filter = make_benchmark_filter(m, n, mode, decomposition);
  FilterOutput out = filter.make_output();
  FilterTiming t;
  t.call_us.resize(static_cast<std::size_t>(calls));
  const auto start = std::chrono::steady_clock::now();
  for (int k = 0; k < calls; ++k) {
    const std::size_t i = static_cast<std::size_t>(k % kSamples);
    if (!is_success(filter.filter(c.J[i], c.x[i], c.u_nom[i], out))) ++t.failures;
    t.call_us[static_cast<std::size_t>(k)] = out.total_time_us;
  }
  t.loop_us_per_call = std::chrono::duration<double, std::micro>(std::chrono::steady_clock::now() - start).count() / calls;
  return t;
}

}  // namespace rangeguard::bench

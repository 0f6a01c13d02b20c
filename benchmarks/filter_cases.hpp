#pragma once
// The end-to-end filter benchmark cases, shared by the Google Benchmark binary bench_filter and
// the Python extension (rangeguard._core.time_filter_calls, which `rangeguard bench` and
// `rangeguard reproduce` call), so both time the same calls on the same inputs.
//
// One SafetyFilter::filter call (SVD + QP assembly + solve) at the paper's sizes, with a wall, a
// sphere and joint-rate limits |q̇| ≤ 0.5. Two Jacobian sequences:
//   random - unrelated seeded Jacobians: every call decomposes a new matrix from scratch
//            (the SVD's warm start cannot help: the worst case);
//   smooth - a closed smooth path J(k) = A cos(wk) + B sin(wk), w = 2π/2048, as a control loop
//            sees it (≈ 0.3 % change per sample).
#include <Eigen/Core>
#include <vector>

#include "rangeguard/safety_filter.hpp"

namespace rangeguard::bench {

/// Samples per sequence; the timing loop cycles through them.
inline constexpr int kSamples = 2048;

struct FilterCase {
  std::vector<Eigen::MatrixXd> J;
  std::vector<Eigen::VectorXd> x, u_nom;
};

/// The seeded input sequence for an m x n task (m >= 3: x[0:3] is the position block on which
/// the wall z >= 0 and the sphere |p| >= 0.3 act; every sample has h > 0 for both, and u_nom
/// pushes towards the wall so that rows become active). Throws std::invalid_argument for m < 3 or n < 1.
FilterCase make_filter_case(int m, int n, bool smooth, unsigned seed = 7u);

/// The filter of the benchmark: mode, Δt = 5 ms, |q̇| ≤ 0.5, the wall and the sphere (κ = 20), and the
/// range basis's decomposition (RankSettings::decomposition).
SafetyFilter make_benchmark_filter(int m, int n, FeasibilityMode mode, Decomposition decomposition = Decomposition::Svd);

/// Per-call times of `calls` consecutive filter calls over the case (cycling through it).
struct FilterTiming {
  std::vector<double> call_us;  ///< each call's own total_time_us (timed inside the C++ call)
  double loop_us_per_call = 0;  ///< wall time of the whole loop divided by calls
  long failures = 0;            ///< calls whose status was not a success
};

/// Runs the timing loop (not real-time code: it allocates its result once, before the loop).
FilterTiming time_filter_calls(int m, int n, FeasibilityMode mode, bool smooth, int calls, unsigned seed = 7u,
                               Decomposition decomposition = Decomposition::Svd);

}  // namespace rangeguard::bench

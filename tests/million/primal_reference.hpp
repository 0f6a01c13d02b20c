#pragma once
// An independent reference QP solver for the million-call run: the textbook primal active-set
// method (Nocedal & Wright, Algorithm 16.3) in long double, for
//     minimize ½ wᵀHw + gᵀw  subject to  A w ≤ b,  with H ≻ 0 and w = 0 feasible (b ≥ 0).
// It shares no code and no algorithm with the built-in dual (Goldfarb–Idnani) solver: it moves
// through primal-feasible points from w = 0, adding blocking constraints and dropping the one
// with the most negative multiplier, and solves each equality-constrained step through the full
// KKT matrix with a full-pivoting LU. Against cycling at degenerate vertices (several rows tight at
// once, as rate limits at a near-singular J make common), Bland's rule: after a step of length 0 the
// constraint dropped is the one of lowest index with a negative multiplier (the most negative
// otherwise), and ties in the ratio test go to the lowest index. Against rounding: a full step that
// nothing blocked ends on the working set's minimizer, so the next iteration takes it as stationary
// whatever the rounding left in p (at cond(J) = 1e8 the KKT solve leaves |p| ~ 1e-13, which the
// stationarity test alone cannot tell from a step); and a row blocks only if it grows along p by more
// than 1e-16 |a||p|, so that a row dependent on the working set (a·p = 0 exactly) never joins it, and
// a working set of n rows (a vertex) is stationary.
#include <Eigen/Dense>
#include <optional>
#include <vector>

namespace rangeguard_million {

using MatL = Eigen::Matrix<long double, Eigen::Dynamic, Eigen::Dynamic>;
using VecL = Eigen::Matrix<long double, Eigen::Dynamic, 1>;

struct PrimalResult {
  VecL w;
  int iterations = 0;
  int active = 0;
};

/// nullopt if the iteration limit is reached (reported by the caller, never silently passed).
inline std::optional<PrimalResult> primal_active_set(const MatL& H, const VecL& g, const MatL& A, const VecL& b,
                                                     int max_iterations = 500) {
  const int n = static_cast<int>(g.size()), k = static_cast<int>(b.size());
  VecL w = VecL::Zero(n);
  std::vector<int> work;  // working set (linearly independent by construction)
  const long double scale = 1.0L + H.cwiseAbs().maxCoeff() + g.cwiseAbs().maxCoeff();
  const long double g_size = g.cwiseAbs().maxCoeff();  // |g|: rounding of the steps is relative to it
  bool degenerate = false;  // the last step had length 0
  bool full_step = false;   // the last step was unblocked and of length 1
  for (int it = 0; it < max_iterations; ++it) {
    const int q = static_cast<int>(work.size());
    MatL K = MatL::Zero(n + q, n + q);
    VecL rhs = VecL::Zero(n + q);
    K.topLeftCorner(n, n) = H;
    for (int j = 0; j < q; ++j) {
      K.block(0, n + j, n, 1) = A.row(work[j]).transpose();
      K.block(n + j, 0, 1, n) = A.row(work[j]);
    }
    rhs.head(n) = -(H * w + g);
    const VecL sol = K.fullPivLu().solve(rhs);
    const VecL p = sol.head(n);
    const VecL lambda = sol.tail(q);
    if (full_step || q >= n || p.cwiseAbs().maxCoeff() <= 1e-15L * (1.0L + w.cwiseAbs().maxCoeff() + g_size)) {
      full_step = false;
      // Stationary on the working set: optimal if every multiplier is ≥ 0, else drop the most negative.
      int worst = -1;
      long double most_negative = -1e-15L * scale;
      for (int j = 0; j < q; ++j) {
        if (!(lambda(j) < -1e-15L * scale)) continue;
        const bool better = degenerate ? (worst < 0 || work[j] < work[worst]) : lambda(j) < most_negative;
        if (better) {
          most_negative = lambda(j);
          worst = j;
        }
      }
      if (worst < 0) return PrimalResult{w, it, q};
      work.erase(work.begin() + worst);
      continue;
    }
    // Longest feasible step along p, up to 1.
    long double alpha = 1.0L;
    int blocking = -1;
    const long double p_norm = p.norm();
    for (int i = 0; i < k; ++i) {
      bool in_work = false;
      for (int j : work) in_work = in_work || j == i;
      if (in_work) continue;
      const long double ap = A.row(i).dot(p);
      if (ap <= 1e-16L * A.row(i).norm() * p_norm) continue;
      const long double t = (b(i) - A.row(i).dot(w)) / ap;
      if (t < alpha) {
        alpha = t < 0.0L ? 0.0L : t;
        blocking = i;
      }
    }
    w += alpha * p;
    degenerate = blocking >= 0 && alpha == 0.0L;
    full_step = blocking < 0;
    if (blocking >= 0) work.push_back(blocking);
  }
  return std::nullopt;
}

}  // namespace rangeguard_million

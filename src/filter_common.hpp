#pragma once
// Internal helpers shared by SafetyFilter and JointSpaceFilter (not installed).
#include <Eigen/Core>
#include <algorithm>
#include <cmath>
#include <chrono>
#include <vector>

#include "rangeguard/safety_filter.hpp"
#include "sse2.hpp"

namespace rangeguard::detail {

/// Validates the barriers against the settings (size, Δt bound); returns the total row count.
int validate_barriers(const FilterSettings& settings, const std::vector<BarrierPtr>& barriers);

/// Evaluates every barrier at x into h (rows) and G = ∂h/∂x (rows x m). Returns the first failure:
/// BarrierCallbackFailed, BarrierNotFinite, or BarrierMagnitude (|h|, |κh| or a gradient entry above
/// kMaxInputMagnitude); None if all rows are usable. Every barrier is evaluated; rows of a barrier
/// that failed hold NaN in h.
InputError evaluate_barriers(const std::vector<BarrierPtr>& barriers, const Eigen::Ref<const Eigen::VectorXd>& x,
                             Eigen::Ref<Eigen::VectorXd> h, Eigen::Ref<Eigen::MatrixXd> G) noexcept;

/// Sizes every field of an output for m, n and the given barrier rows.
FilterOutput make_output(int m, int n, int barrier_rows, bool has_joint_limits, int configuration_rows = 0);

/// Writes the safe fallback (u = qdot = u_exec = 0, hdot = 0, no active rows), the status and the
/// input error (None unless status is InvalidInput).
void set_fallback(FilterOutput& out, Status status, InputError error = InputError::None) noexcept;

/// Scalars of an output that could not be written beyond them (mis-sized, or Busy).
void set_scalar_failure(FilterOutput& out, Status status, InputError error) noexcept;

/// True if every field of out has the sizes make_output gives for (m, n, barrier rows, limits).
bool output_matches(const FilterOutput& out, int m, int n, int barrier_rows, int limit_rows,
                    int configuration_rows = 0) noexcept;

/// Bounds of the barrier rows −∂h/∂x · v ≤ κ h: l = −∞, u = κ_i h_i (h in barrier order).
void set_barrier_bounds(const std::vector<BarrierPtr>& barriers, const Eigen::Ref<const Eigen::VectorXd>& h,
                        Eigen::Ref<Eigen::VectorXd> l, Eigen::Ref<Eigen::VectorXd> u) noexcept;

/// Active barrier rows, joint-rate rows (which follow them in the QP) and their count, from a result.
void report_active(const QpResult& result, int barrier_rows, int limit_rows, FilterOutput& out) noexcept;
/// Active configuration rows (which start at QP row `first`).
void report_configuration_active(const QpResult& result, int first, FilterOutput& out) noexcept;

/// Post-solve check of the configuration rows with the executed joint velocity q̇:
///   −∂c_i/∂q q̇ ≤ κ_i c_i + τ (1 + |κ_i c_i| + Σ_j |∂c_i/∂q_j q̇_j|) + min(τ, 64 ε) ‖r_i‖₁ request
///                 + max(τ, 10 tol_qp) ‖r_i‖ s
/// with r_i the row in the QP's variable and s the unit the QP was solved in (variable_scale; its
/// tolerance per unit-normalised row is in that unit): the task-barrier rule, in c's units.
bool verify_configuration(const FilterSettings& s, const Eigen::Ref<const Eigen::VectorXd>& kappa,
                          const Eigen::Ref<const Eigen::VectorXd>& c, const Eigen::Ref<const Eigen::MatrixXd>& G,
                          const Eigen::Ref<const Eigen::MatrixXd>& rows, const Eigen::Ref<const Eigen::VectorXd>& qdot,
                          double request, double variable_scale, const Eigen::VectorXd* bound_offset = nullptr) noexcept;

/// Message of build_problem's std::invalid_argument.
inline constexpr const char* kBuildProblemInputError =
    "build_problem: invalid input (J must be task_dim x joint_dim, x and u_nom of size task_dim, all finite, "
    "and every barrier value finite)";

/// One pass over a column-major matrix (rows x cols, column stride ld): true when every entry is
/// finite, and then max_abs = the largest magnitude. Neither result depends on the order: the sum of
/// x · 0 is 0 exactly when every x is finite (NaN propagates, inf · 0 is NaN), and the maximum of the
/// magnitudes is the same in any order. SSE2 pairs down each column.
inline bool scan_entries(const double* data, Eigen::Index rows, Eigen::Index cols, Eigen::Index ld,
                         double& max_abs) noexcept {
  double nonfinite = 0.0, amax = 0.0;
#if RANGEGUARD_SSE2
  const __m128d abs_mask = abs_mask_pd();
  __m128d nf2 = _mm_setzero_pd(), max2 = _mm_setzero_pd();
#endif
  for (Eigen::Index c = 0; c < cols; ++c) {
    const double* col = data + c * ld;
    Eigen::Index r = 0;
#if RANGEGUARD_SSE2
    for (; r + 1 < rows; r += 2) {
      const __m128d x = _mm_loadu_pd(col + r);
      nf2 = _mm_add_pd(nf2, _mm_mul_pd(x, _mm_setzero_pd()));
      max2 = _mm_max_pd(max2, _mm_and_pd(x, abs_mask));
    }
#endif
    for (; r < rows; ++r) {
      nonfinite += col[r] * 0.0;
      amax = std::max(amax, std::abs(col[r]));
    }
  }
#if RANGEGUARD_SSE2
  double lanes[2];
  _mm_storeu_pd(lanes, nf2);
  nonfinite += lanes[0] + lanes[1];
  _mm_storeu_pd(lanes, max2);
  amax = std::max(amax, std::max(lanes[0], lanes[1]));
#endif
  max_abs = amax;
  return nonfinite == 0.0;
}

/// Every entry finite and |v| <= kMaxInputMagnitude (the test check_inputs applies to J, x and u_nom).
bool within_input_magnitude(const Eigen::Ref<const Eigen::MatrixXd>& m) noexcept;

/// The largest magnitudes check_inputs found: max |J_ij| (for RangeBasis, which then need not scan J
/// again) and ‖u_nom‖∞ (the request the QP is scaled by).
struct InputMaxima {
  double jacobian = 0.0, nominal = 0.0;
};

/// The first failed check of the inputs (sizes, then finiteness, then magnitude, in the order J, x,
/// u_nom), or None. maxima (optional): written when every check passed.
InputError check_inputs(const FilterSettings& s, const Eigen::Ref<const Eigen::MatrixXd>& J,
                        const Eigen::Ref<const Eigen::VectorXd>& x, const Eigen::Ref<const Eigen::VectorXd>& u_nom,
                        InputMaxima* maxima = nullptr) noexcept;

/// Checks a new joint-velocity limit against the settings (the filter's current limits).
InputError check_joint_limit(const FilterSettings& s, const Eigen::Ref<const Eigen::VectorXd>& limit) noexcept;

/// Post-solve verification of FilterSettings::verification_tolerance. bound_offset (optional, one entry
/// per row): added to κ_i h_i, i.e. the row's bound is κh − μ + s (margin μ, slack s). barrier_rows: the QP rows of
/// the barriers in the QP's variable (for their norms); u_barrier: the task velocity the barrier rows
/// are checked with (u_exec, or u* in mode None); request: ‖u_nom‖∞, the size of the step's velocities
/// (rounding in the solution is relative to it, also where the solution itself is near zero);
/// variable_scale: the unit the QP was solved in (its tolerance per unit-normalised row is in it).
bool verify_step(const FilterSettings& s, const std::vector<BarrierPtr>& barriers,
                 const Eigen::Ref<const Eigen::VectorXd>& h, const Eigen::Ref<const Eigen::MatrixXd>& G,
                 const Eigen::Ref<const Eigen::MatrixXd>& barrier_rows,
                 const Eigen::Ref<const Eigen::VectorXd>& u_barrier, double request, double variable_scale,
                 const FilterOutput& out, const Eigen::VectorXd* bound_offset = nullptr) noexcept;

/// Variables of the least-violation QP of SafetyFilter (task_dim + soft rows), or 0 when the
/// settings' infeasible response is Stop (no recovery memory). src/recovery.cpp.
int relaxation_variables(const SafetyFilterSettings& s, int soft_rows) noexcept;

/// The power of two nearest a positive finite magnitude (1 for 0, negative or non-finite ones): the
/// unit a filter solves its QP in, so that the solver's absolute tolerances become relative. A power
/// of two scales without rounding.
double power_of_two_scale(double magnitude) noexcept;

/// The largest |bound| / ‖row‖ over the rows with a negative upper bound among the first `rows`
/// (barrier rows whose κh < 0: the velocity they demand), 0 if none.
double demanded_velocity(const Eigen::Ref<const Eigen::MatrixXd>& C, const Eigen::Ref<const Eigen::VectorXd>& upper,
                         int rows) noexcept;



/// Σ a_i b_i over len entries (kLen > 0: at compile time), even and odd rows in two sums (the two lanes of one SSE2 register).
template <int kLen>
inline double dot_pairs(const double* __restrict a, const double* __restrict b, int len_rt) noexcept {
  const int len = kLen > 0 ? kLen : len_rt;
  int i = 0;
  double s;
#if RANGEGUARD_SSE2
  __m128d acc = _mm_setzero_pd();
  for (; i + 1 < len; i += 2) acc = _mm_add_pd(acc, _mm_mul_pd(_mm_loadu_pd(a + i), _mm_loadu_pd(b + i)));
  s = _mm_cvtsd_f64(acc) + _mm_cvtsd_f64(_mm_unpackhi_pd(acc, acc));
#else
  double s0 = 0.0, s1 = 0.0;
  for (; i + 1 < len; i += 2) {
    s0 += a[i] * b[i];
    s1 += a[i + 1] * b[i + 1];
  }
  s = s0 + s1;
#endif
  if (i < len) s += a[i] * b[i];
  return s;
}

/// dot_pairs over a task-space vector of m entries, at compile-time length for the paper's m = 9, 7, 6.
inline double dot_task(const double* __restrict a, const double* __restrict b, int m) noexcept {
  switch (m) {
    case 9: return dot_pairs<9>(a, b, m);
    case 7: return dot_pairs<7>(a, b, m);
    case 6: return dot_pairs<6>(a, b, m);
    default: return dot_pairs<0>(a, b, m);
  }
}

/// y = A x by columns (y may not alias x). At the filters' sizes (m, n <= 12) this plain loop is
/// cheaper than Eigen's dynamic-size matrix-vector kernel, whose setup dominates such small products.
/// kRows > 0 fixes the row count (the sums stay in registers); every variant adds the same products in
/// the same order, so the results are identical. kUpper (with kRows > 0): A is upper triangular (zeros
/// below the diagonal) and column k adds to rows 0..k only (with SSE2 the row pairs up to the one
/// holding row k): each y_i is the full sum less the exact zero products A(i, k) x_k, k < i, the same
/// up to the sign of a zero.
template <int kRows, bool kUpper = false>
inline void matvec_columns(const double* A, Eigen::Index ld, Eigen::Index rows_rt, Eigen::Index cols, const double* x,
                           double* out) noexcept {
  static_assert(!kUpper || kRows > 0, "the triangular product has compile-time rows");
  if constexpr (kRows > 0) {
#if RANGEGUARD_SSE2
    // Rows in pairs, one register each (an odd last row on its own): each out[i] is still
    // 0 + A(i,0) x_0 + A(i,1) x_1 + …, every product rounded, added in the order k = 0, 1, …
    constexpr int kPairs = kRows / 2;
    __m128d s[kPairs > 0 ? kPairs : 1];
    for (int p = 0; p < kPairs; ++p) s[p] = _mm_setzero_pd();
    double last = 0.0;
    for (Eigen::Index k = 0; k < cols; ++k) {
      const double* a = A + k * ld;
      const __m128d w = _mm_set1_pd(x[k]);
      const int pairs = kUpper && k / 2 + 1 < kPairs ? static_cast<int>(k / 2 + 1) : kPairs;
      for (int p = 0; p < pairs; ++p) s[p] = _mm_add_pd(s[p], _mm_mul_pd(_mm_loadu_pd(a + 2 * p), w));
      if constexpr (kRows % 2 == 1)
        if (!kUpper || k >= kRows - 1) last += a[kRows - 1] * x[k];
    }
    for (int p = 0; p < kPairs; ++p) _mm_storeu_pd(out + 2 * p, s[p]);
    if constexpr (kRows % 2 == 1) out[kRows - 1] = last;
#else
    double s[kRows] = {};
    for (Eigen::Index k = 0; k < cols; ++k) {
      const double* a = A + k * ld;
      const double w = x[k];
      const int rows = kUpper && k + 1 < kRows ? static_cast<int>(k + 1) : kRows;
      for (int i = 0; i < rows; ++i) s[i] += a[i] * w;
    }
    for (int i = 0; i < kRows; ++i) out[i] = s[i];
#endif
  } else {
    for (Eigen::Index i = 0; i < rows_rt; ++i) out[i] = 0.0;
    for (Eigen::Index k = 0; k < cols; ++k) {
      const double* a = A + k * ld;
      const double w = x[k];
      for (Eigen::Index i = 0; i < rows_rt; ++i) out[i] += a[i] * w;
    }
  }
}
inline void small_matvec(const Eigen::Ref<const Eigen::MatrixXd>& A, const Eigen::Ref<const Eigen::VectorXd>& x,
                         Eigen::Ref<Eigen::VectorXd> y) noexcept {
  const Eigen::Index rows = A.rows(), cols = A.cols(), ld = A.outerStride();
  const double *a = A.data(), *xv = x.data();
  double* out = y.data();
  switch (rows) {  // the paper's arms: m = 9 or 6, n = 7 or 5
    case 9: matvec_columns<9>(a, ld, rows, cols, xv, out); break;
    case 7: matvec_columns<7>(a, ld, rows, cols, xv, out); break;
    case 6: matvec_columns<6>(a, ld, rows, cols, xv, out); break;
    default: matvec_columns<0>(a, ld, rows, cols, xv, out);
  }
}


/// ½ (u − u_nom)ᵀ W (u − u_nom), W = identity when weight is empty. work has size m.
double weighted_cost(const Eigen::MatrixXd& weight, const Eigen::Ref<const Eigen::VectorXd>& u,
                     const Eigen::Ref<const Eigen::VectorXd>& u_nom, Eigen::Ref<Eigen::VectorXd> work) noexcept;

/// Copies a QP held in (views of) work buffers into an owning QpProblem.
QpProblem copy_problem(const Eigen::Ref<const Eigen::MatrixXd>& H, const Eigen::Ref<const Eigen::VectorXd>& g,
                       const Eigen::Ref<const Eigen::MatrixXd>& A_eq, const Eigen::Ref<const Eigen::VectorXd>& b_eq,
                       const Eigen::Ref<const Eigen::MatrixXd>& C, const Eigen::Ref<const Eigen::VectorXd>& l,
                       const Eigen::Ref<const Eigen::VectorXd>& u);

using Clock = std::chrono::steady_clock;
inline double elapsed_us(Clock::time_point since) noexcept {
  return std::chrono::duration<double, std::micro>(Clock::now() - since).count();
}

}  // namespace rangeguard::detail

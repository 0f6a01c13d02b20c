// Dense strictly convex QP: dual active-set method of Goldfarb and Idnani (1983).
//
// Notation (internal). Every constraint is handled in the ">=" form  n^T x >= b  with a unit
// normal n (the row scaled by 1/||row||):
//   A_eq row i            n = +a_i/|a_i|, b = b_eq_i/|a_i|         (equality, always active)
//   C row j with l = u    n = +c_j/|c_j|, b = l_j/|c_j|            (equality, always active)
//   C row j, lower side   n = +c_j/|c_j|, b = l_j/|c_j|            side = +1
//   C row j, upper side   n = -c_j/|c_j|, b = -u_j/|c_j|           side = -1
// Internal stationarity is  H x + g = sum_k mult_k n_k  with mult_k >= 0 for inequalities, so the
// multiplier of the original row (convention H x + g + A_eq^T y + C^T z = 0) is -side*mult/|row|.
//
// Factorizations. H = L L^T, J = L^-T. With the q active normals N (columns), J^T N = Q [R; 0]
// is kept by Givens rotations applied to J itself (J <- J Q), so that J^T N = [R; 0]. Split
// J = [J1 J2] (q and n-q columns). For a candidate normal n+ with d = J^T n+:
//   primal step direction  z = J2 d2      (H^-1-projected onto the null space of the active normals)
//   dual step direction    r = R^-1 d1    (n+ = N r + H z)
// Adding a constraint rotates d2 onto its first entry (O(n(n-q))); dropping one restores R from
// Hessenberg to triangular form (O(n q)). No O(n^3) work happens after the initial factorization.
// H = I exactly (the range-space filter with W = I): J is orthogonal, J2 J2^T = I - J1 J1^T, so only
// J1 is kept: z = n+ - J1 J1^T n+ by Gram-Schmidt (twice), and the new column of J1 is z / ||z||.
//
// The solve (solve_impl) is a short driver over the steps below, in this order:
//   check_sizes, check_values      InvalidInput before anything is computed
//   scale_rows                     unit-norm rows, scaled bounds, row kinds (H = I: first scan too)
//   factorize                      P^T sym(H) P = L L^T, J = L^-T, x0 = -H^-1 g (H = I: nothing)
//   add_equalities                 every equality row, full steps, never dropped
//   add_violated_sides             scan C x, add the most violated side (partial steps drop
//                                  blocking rows; dependent sides are proven infeasible or skipped),
//                                  refine when the active rows drift, until no side is violated
//   certify                        refuse (NumericalError) what the final checks do not hold
//   write_solution                 x = P x~, objective, multipliers, active sides, warm-start set
// Every step returns Solved to go on, or the status the solve ends with.
#include "rangeguard/qp.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>
#include <sstream>
#include <stdexcept>
#include <string>

#include "simd/qp_kernels.hpp"

namespace rangeguard {

// One solve() call: its arguments, their sizes, and the counters its steps share.
struct QpSolver::Call {
  const Eigen::Ref<const Eigen::MatrixXd>& H;
  const Eigen::Ref<const Eigen::VectorXd>& g;
  const Eigen::Ref<const Eigen::MatrixXd>& A_eq;
  const Eigen::Ref<const Eigen::VectorXd>& b_eq;
  const Eigen::Ref<const Eigen::MatrixXd>& C;
  const Eigen::Ref<const Eigen::VectorXd>& l;
  const Eigen::Ref<const Eigen::VectorXd>& u;
  QpResult& result;
  const double* row_tolerance_factor;  // QpSolveOptions::row_tolerance_factor (nullptr: all 1)
  int n = 0, neq = 0, nin = 0;  // sizes, checked by check_sizes
  double tol = 0.0;             // settings_.feasibility_tolerance
  int max_it = 0;               // iteration limit of this problem
  int iterations = 0;           // constraints added plus dropped
  int refinements = 0;          // refine_active calls so far (at most kMaxRefinements)
  int num_skipped = 0;          // sides marked kSkipped in row_active_
  int num_equality_rows = 0;    // rows of C with l = u (nonzero rows: kEquality)
  int num_equal_bounds = 0;     // rows of C with l = u, zero rows included (reported active)
  // With H = I, scale_rows computes C x0 (cx_from_norms): cx_ then holds the first scan's values,
  // cx_bad is 0 exactly when all are finite, and (first_p, first_side) is that scan's pick.
  bool cx_from_norms = false;
  double cx_bad = 0.0;
  int first_p = -1, first_side = 0;
  bool equalities_checked = false;  // the final primal-feasible iterate passed check_equalities
};

namespace {

using simd::qp::add_squares;
using simd::qp::all_finite;
using simd::qp::all_finite_small;
using simd::qp::axpy;
using simd::qp::dot;
using simd::qp::givens;
using simd::qp::scaled_products;
using simd::qp::squares_and_products;

constexpr double kInf = std::numeric_limits<double>::infinity();
/// n+ counts as linearly dependent on the active normals when ||J2^T n+|| <= kDependenceTol ||J^T n+||,
/// i.e. when the H^-1-metric sine between n+ and the span of the active normals is below this.
constexpr double kDependenceTol = 1e-10;
/// Entries of the dual step r at or below kDualStepTol * max|r| are treated as zero (no blocking).
constexpr double kDualStepTol = 1e-12;
/// Row norms from a plain sum of squares are exact to rounding in [kSafeNormLow, kSafeNormHigh];
/// outside it the sum may have overflowed or underflowed and the norm is recomputed with scaling.
constexpr double kSafeNormLow = 1e-140, kSafeNormHigh = 1e140;

/// An equality row holds at Solved to this many feasibility tolerances (unit-normalised) plus rounding.
constexpr double kEqualityResidualFactor = 100.0;
enum RowKind : int { kIgnored = 0, kEquality = 1, kInequality = 2 };
/// row_active_ value of a side satisfied to rounding but dependent on the active set (see add_side).
constexpr int kSkipped = 2;
/// A skipped side holds at Solved to at most this relative distance, kSkippedSideCap (1 + Σ|c_j x_j|/‖c‖)
/// (QpResult::dependent_slack).
constexpr double kSkippedSideCap = 1e-6;
/// Refinements of the active set per solve (refine_active), at most.
constexpr int kMaxRefinements = 4;
constexpr double kEps = std::numeric_limits<double>::epsilon();

// all_finite of an Eigen block (plain loops over the columns, no early exit).
template <typename Derived>
bool all_finite(const Eigen::DenseBase<Derived>& m) noexcept {
  return all_finite(m.derived().data(), m.rows(), m.cols(), m.derived().outerStride());
}

// Rotates columns j0 and j1 of the top n rows of M: col0 <- c col0 + s col1, col1 <- -s col0 + c col1.
inline void rotate_columns(Eigen::MatrixXd& M, int n, int j0, int j1, double c, double s) noexcept {
  simd::qp::rotate_columns(M.col(j0).data(), M.col(j1).data(), n, c, s);
}

// One row of the violation scan: the lower side's violation v_lo, then the upper side's v_hi; a side
// strictly worse than `worst` becomes the pick (p, side +1 lower / -1 upper).
inline void pick_worse_side(int j, double v_lo, double v_hi, double& worst, int& p, int& side) noexcept {
  if (v_lo < worst) {
    worst = v_lo;
    p = j;
    side = +1;
  }
  if (v_hi < worst) {
    worst = v_hi;
    p = j;
    side = -1;
  }
}

// True when H is exactly the identity (then P^T sym(H) P = L L^T has P = L = I). A diagonal entry other
// than 1 ends the test at once (the common general H). Then a sum of absolute values of the
// off-diagonal entries: 0 exactly when every term is (no cancellation; a subnormal stays nonzero, NaN
// and inf are not 0, -0 is accepted), and unlike a chain of compares it vectorizes. With contiguous
// columns the entries between two diagonal entries form one run of n.
bool is_identity(const Eigen::Ref<const Eigen::MatrixXd>& H) noexcept {
  const int n = static_cast<int>(H.rows());
  const double* d = H.data();
  const std::ptrdiff_t stride = H.outerStride();
  for (int j = 0; j < n; ++j)
    if (!(d[j * (stride + 1)] == 1.0)) return false;  // NaN compares false
  double off = 0.0;
  if (stride == n) {
    for (int j = 0; j + 1 < n; ++j) {
      const double* run = d + j * (n + 1) + 1;
      for (int i = 0; i < n; ++i) off += std::abs(run[i]);
    }
  } else {
    for (int j = 0; j < n; ++j) {
      const double* c = d + j * stride;
      for (int i = 0; i < j; ++i) off += std::abs(c[i]);
      for (int i = j + 1; i < n; ++i) off += std::abs(c[i]);
    }
  }
  return off == 0.0;
}

// acc[i] = Σ_k M(i, k)² over the first n columns, for the first `rows` rows (summed in k order).
template <typename Matrix>
void sum_squares(const Matrix& M, int n, double* acc, int rows) noexcept {
  if (n == 0) {
    for (int i = 0; i < rows; ++i) acc[i] = 0.0;
    return;
  }
  const double* c0 = M.col(0).data();
  for (int i = 0; i < rows; ++i) acc[i] = c0[i] * c0[i];
  for (int k = 1; k < n; ++k) add_squares(M.col(k).data(), acc, rows);
}

// The norm of row `row` of M (n columns) from its sum of squares `sum`. A norm in [kSafeNormLow,
// kSafeNormHigh] comes from finite entries only. Outside it (an inf or NaN entry, or a sum that
// overflowed for entries above ~1e154 or underflowed below ~1e-162, which would turn the row into a
// zero or ignored row) the row's entries are checked for finiteness and its norm is computed again
// with scaling by the largest entry (exact in the result's precision). Rows whose norm is below the
// smallest normal double cannot be scaled to unit norm. Returns the norm, or -1 for InvalidInput.
template <typename Matrix>
double checked_norm(const Matrix& M, int n, int row, double sum) noexcept {
  const double v = std::sqrt(sum);
  if (v >= kSafeNormLow && v <= kSafeNormHigh) return v;
  double amax = 0.0;
  for (int k = 0; k < n; ++k) {
    const double e = M(row, k);
    if (!std::isfinite(e)) return -1.0;
    amax = std::max(amax, std::abs(e));
  }
  if (amax == 0.0) return 0.0;
  double ss = 0.0;
  for (int k = 0; k < n; ++k) {
    const double e = M(row, k) / amax;
    ss += e * e;
  }
  const double r = amax * std::sqrt(ss);
  return r >= std::numeric_limits<double>::min() && std::isfinite(r) ? r : -1.0;
}

std::string describe(double v) {
  std::ostringstream os;
  os << v;
  return os.str();
}

}  // namespace

// ------------------------------------------------------------------------------------------------
// Settings and result

void QpSettings::validate() const {
  if (max_iterations < 0)
    throw std::invalid_argument("QpSettings::max_iterations must be >= 0 (0 = automatic), got " +
                                std::to_string(max_iterations));
  if (!(std::isfinite(feasibility_tolerance) && feasibility_tolerance > 0.0))
    throw std::invalid_argument("QpSettings::feasibility_tolerance must be finite and > 0, got " +
                                describe(feasibility_tolerance));
  if (!(std::isfinite(pd_tolerance) && pd_tolerance > 0.0 && pd_tolerance < 1.0))
    throw std::invalid_argument("QpSettings::pd_tolerance must be in (0, 1), got " + describe(pd_tolerance));
}

QpResult::QpResult(int max_variables, int max_equalities, int max_inequalities) {
  if (max_variables < 0 || max_equalities < 0 || max_inequalities < 0)
    throw std::invalid_argument("QpResult: maximum sizes must be >= 0, got (" + std::to_string(max_variables) +
                                ", " + std::to_string(max_equalities) + ", " + std::to_string(max_inequalities) +
                                ")");
  storage.x = Eigen::VectorXd::Zero(max_variables);
  storage.y_eq = Eigen::VectorXd::Zero(max_equalities);
  storage.z = Eigen::VectorXd::Zero(max_inequalities);
  storage.active = Eigen::VectorXi::Zero(max_inequalities);
  storage.dependent_slack = Eigen::VectorXd::Zero(max_inequalities);
}

// ------------------------------------------------------------------------------------------------
// Solver: construction and the public calls

QpSolver::QpSolver(int max_variables, int max_equalities, int max_inequalities, QpSettings settings)
    : settings_(settings), max_n_(max_variables), max_eq_(max_equalities), max_in_(max_inequalities) {
  if (max_variables < 0 || max_equalities < 0 || max_inequalities < 0)
    throw std::invalid_argument("QpSolver: maximum sizes must be >= 0, got (" + std::to_string(max_variables) +
                                ", " + std::to_string(max_equalities) + ", " + std::to_string(max_inequalities) +
                                ")");
  settings_.validate();
  const int n = max_n_;
  // Each buffer is its own allocation: a chained assignment copies the zeros into each.
  L_ = J_ = R_ = Eigen::MatrixXd::Zero(n, n);
  x_ = d_ = step_ = r_ = normal_ = mult_ = active_bound_ = Eigen::VectorXd::Zero(n);
  row_norm_ = inv_norm_ = Eigen::VectorXd::Zero(max_eq_ + max_in_);
  lo_scaled_ = hi_scaled_ = skip_slack_ = cx_ = Eigen::VectorXd::Zero(max_in_);
  active_id_ = perm_ = active_side_ = warm_row_ = warm_side_ = Eigen::VectorXi::Zero(n);
  row_kind_ = row_active_ = Eigen::VectorXi::Zero(max_in_);
}

QpResult QpSolver::make_result() const { return QpResult(max_n_, max_eq_, max_in_); }

void QpSolver::set_pivot_floor(double floor) noexcept { pivot_floor_ = floor > 0.0 && std::isfinite(floor) ? floor : 0.0; }

void QpSolver::reset_warm_start() noexcept {
  warm_count_ = 0;
  warm_n_ = warm_eq_ = warm_in_ = -1;
}

Status QpSolver::solve(const QpProblem& p, QpResult& result, const QpSolveOptions& options) noexcept {
  return solve(p.H, p.g, p.A_eq, p.b_eq, p.C, p.l, p.u, result, options);
}

Status QpSolver::solve(const Eigen::Ref<const Eigen::MatrixXd>& H, const Eigen::Ref<const Eigen::VectorXd>& g,
                       const Eigen::Ref<const Eigen::MatrixXd>& A_eq, const Eigen::Ref<const Eigen::VectorXd>& b_eq,
                       const Eigen::Ref<const Eigen::MatrixXd>& C, const Eigen::Ref<const Eigen::VectorXd>& l,
                       const Eigen::Ref<const Eigen::VectorXd>& u, QpResult& result,
                       const QpSolveOptions& options) noexcept {
  const auto t0 = options.start_time ? *options.start_time : std::chrono::steady_clock::now();
  Call call{H, g, A_eq, b_eq, C, l, u, result, options.row_tolerance_factor};
  const Status status = solve_impl(call, options.hessian_is_identity);
  result.status = status;
  if (status != Status::Solved) {
    // Documented failure output: x = 0, multipliers 0, nothing active.
    result.storage.x.head(result.num_variables).setZero();
    result.storage.y_eq.head(result.num_equalities).setZero();
    result.storage.z.head(result.num_inequalities).setZero();
    result.storage.active.head(result.num_inequalities).setZero();
    result.storage.dependent_slack.head(result.num_inequalities).setZero();
    result.num_active = 0;
    result.objective = 0.0;
  }
  const auto t1 = std::chrono::steady_clock::now();
  result.solve_time_us = std::chrono::duration<double, std::micro>(t1 - t0).count();
  return status;
}

// ------------------------------------------------------------------------------------------------
// The driver

// The steps are separate functions for the reader; `flatten` has the compiler inline all of them (and
// what they call, where it can) into this one body, so that calls and reloads of the shared state
// cost nothing per solve. Inlining changes no floating-point
// operation or its order (the build enables no reassociation, and the x86-64 baseline target has no
// FMA to contract into), so the results are bitwise those of the out-of-line steps.
#if defined(__GNUC__)
#define RANGEGUARD_QP_FLATTEN __attribute__((flatten))
#else
#define RANGEGUARD_QP_FLATTEN
#endif
RANGEGUARD_QP_FLATTEN Status QpSolver::solve_impl(Call& c, bool hessian_is_identity) noexcept {
  if (const Status s = check_sizes(c); s != Status::Solved) return s;
  if (const Status s = check_values(c, hessian_is_identity); s != Status::Solved) return s;
  if (const Status s = scale_rows(c); s != Status::Solved) return s;
  if (c.n == 0) return solve_without_variables(c);
  if (const Status s = factorize(c); s != Status::Solved) return s;
  active_count_ = 0;
  Status status = add_equalities(c);
  if (status == Status::Solved) status = add_violated_sides(c);
  c.result.iterations = c.iterations;
  if (status != Status::Solved) return status;
  if (const Status s = certify(c); s != Status::Solved) return s;
  return write_solution(c);
}

// ------------------------------------------------------------------------------------------------
// Input checks and row scaling

// Resets the result's counters and checks that the result can hold this solver's maxima and that the
// argument sizes agree and fit (else InvalidInput, with the result's sizes 0). Then records the sizes
// in the result, zeroes its equality multipliers, and sets the tolerance and iteration limit.
Status QpSolver::check_sizes(Call& c) noexcept {
  QpResult& result = c.result;
  result.iterations = 0;
  result.num_active = 0;
  result.objective = 0.0;
  result.num_variables = result.num_equalities = result.num_inequalities = 0;
  // A result too small for this solver (e.g. default-constructed) cannot be written without
  // allocating: InvalidInput. make_result() gives a result of the right size.
  QpResult::Storage& out = result.storage;
  if (out.x.size() < max_n_ || out.y_eq.size() < max_eq_ || out.z.size() < max_in_ || out.active.size() < max_in_ ||
      out.dependent_slack.size() < max_in_)
    return Status::InvalidInput;

  const Eigen::Index n_ = c.g.size(), neq_ = c.b_eq.size(), nin_ = c.l.size();
  const bool sizes_ok = n_ <= max_n_ && neq_ <= max_eq_ && nin_ <= max_in_ && c.H.rows() == n_ && c.H.cols() == n_ &&
                        c.A_eq.rows() == neq_ && (c.A_eq.cols() == n_ || neq_ == 0) && c.C.rows() == nin_ &&
                        (c.C.cols() == n_ || nin_ == 0) && c.u.size() == nin_;
  if (!sizes_ok) return Status::InvalidInput;  // sizes stay 0: x() is empty
  const int n = static_cast<int>(n_), neq = static_cast<int>(neq_), nin = static_cast<int>(nin_);
  result.num_variables = c.n = n;
  result.num_equalities = c.neq = neq;
  result.num_inequalities = c.nin = nin;
  // Entries the output step does not write stay zero (x is written in full at Solved, and solve()
  // zeroes everything on failure); z, active and dependent_slack are zeroed in scale_rows.
  // Plain loops: Eigen's setZero on a dynamic head calls memset.
  for (int i = 0; i < neq; ++i) out.y_eq[i] = 0.0;
  c.tol = settings_.feasibility_tolerance;
  c.max_it = settings_.max_iterations > 0 ? settings_.max_iterations : 3 * (n + neq + 2 * nin) + 10;
  return Status::Solved;
}

// Chooses the path (H = I, by the caller's flag or by the exact test, takes the factorization-free one)
// and checks H, g and b_eq for finite values (InvalidInput); A_eq and C are checked with their row
// norms in scale_rows, l and u in its classification loop. With H = I it also sets P = I and the
// unconstrained optimum x0 = -g (checking g on the way), which scale_rows' first scan reads.
Status QpSolver::check_values(Call& c, bool hessian_is_identity) noexcept {
  const int n = c.n;
  const bool identity_hessian = hessian_is_identity || is_identity(c.H);
  identity_hessian_ = identity_hessian;
  if (identity_hessian) {  // the unconstrained optimum x0 = -g, in the identity order (P = I)
    int* __restrict perm = perm_.data();
    double* __restrict x0 = x_.data();
    const auto& g = c.g;
    double g_bad = 0.0;  // 0 exactly when every g_i is finite (as all_finite)
    for (int i = 0; i < n; ++i) {
      perm[i] = i;
      x0[i] = -g[i];
      g_bad += g[i] * 0.0;
    }
    if (g_bad != 0.0) return Status::InvalidInput;
  } else if (!all_finite(c.H) || !all_finite(c.g)) {
    return Status::InvalidInput;
  }
  if (c.neq > 0 && !all_finite(c.b_eq)) return Status::InvalidInput;
  return Status::Solved;
}

// Scales every row to unit norm (violations in distance units, unit internal normals): inv_norm_ holds
// 1/‖row‖ (0 for an all-zero row), lo_scaled_ / hi_scaled_ the scaled bounds of C's rows, row_kind_ their
// kind, and row_active_, z, active and dependent_slack are zeroed. Returns InvalidInput for a non-finite
// entry of A_eq or C, a NaN bound, l > u, l = +inf, u = -inf or an unscalable row (checked for every
// row first), then Infeasible for an all-zero row whose bounds exclude 0.
// With H = I the unconstrained optimum x0 = -g is known before any factorization, so C x0 (the first
// violation scan's values) is summed in the same pass over C as the squared row norms: the same
// products in the same order as the scan (cx = x0_0 c_0, then += x0_k c_k), scaled by 1/‖c_j‖ in the
// row loop, where the first scan's pick is made too (rows ascending, lower side first, strictly worse
// replaces, as in pick_violated_side).
Status QpSolver::scale_rows(Call& c) noexcept {
  const int n = c.n, neq = c.neq, nin = c.nin;
  const double tol = c.tol;
  const auto& A_eq = c.A_eq;
  const auto& b_eq = c.b_eq;
  const auto& C = c.C;
  const auto& l = c.l;
  const auto& u = c.u;
  QpResult& result = c.result;
  double* norms = row_norm_.data();
  double* cx = cx_.data();
  const bool cx_from_norms = identity_hessian_ && n > 0 && nin > 0;
  if (neq > 0) sum_squares(A_eq, n, norms, neq);
  if (cx_from_norms) {
    squares_and_products(C.data(), C.outerStride(), x_.data(), n, nin, norms + neq, cx);
  } else if (nin > 0) {
    sum_squares(C, n, norms + neq, nin);
  }
  bool infeasible = false;  // reported only after all of l and u have been validated
  for (int i = 0; i < neq; ++i) {
    const double v = checked_norm(A_eq, n, i, norms[i]);
    if (v < 0.0) return Status::InvalidInput;
    norms[i] = v;
    inv_norm_[i] = v > 0.0 ? 1.0 / v : 0.0;
    if (v == 0.0 && std::abs(b_eq[i]) > tol) infeasible = true;  // 0 = b with b != 0
  }
  int num_equality_rows = 0;
  int num_equal_bounds = 0;
  double cx_bad = 0.0;
  double first_worst = -tol;
  int first_p = -1, first_side = 0;
  // Raw pointers: stores through double* could alias the vectors' own data pointers, which the
  // compiler would otherwise reload from the object on every row.
  double* __restrict z_out = result.storage.z.data();
  int* __restrict active_out = result.storage.active.data();
  double* __restrict slack_out = result.storage.dependent_slack.data();
  int* __restrict row_active = row_active_.data();
  int* __restrict row_kind = row_kind_.data();
  double* __restrict lo_s = lo_scaled_.data();
  double* __restrict hi_s = hi_scaled_.data();
  double* __restrict inv_norms = inv_norm_.data() + neq;
  double* __restrict c_norms = norms + neq;
  for (int j = 0; j < nin; ++j) {
    const double lo = l[j], hi = u[j];
    z_out[j] = 0.0;
    active_out[j] = 0;
    slack_out[j] = 0.0;
    row_active[j] = 0;
    double nrm = std::sqrt(c_norms[j]), inv;
    if (nrm >= kSafeNormLow && nrm <= kSafeNormHigh && lo < hi) {
      // The common row: a norm from finite entries and l < u, which excludes NaN, l = +inf and
      // u = -inf. A free row (-inf, +inf) is kept as an inequality here: its scaled bounds are
      // infinite (inv > 0), so against a finite C x (checked before every scan) it is never
      // violated, never active and never a warm-start candidate.
      inv = 1.0 / nrm;
      row_kind[j] = kInequality;
      lo_s[j] = lo * inv;
      hi_s[j] = hi * inv;
    } else {
      nrm = checked_norm(C, n, j, c_norms[j]);
      if (nrm < 0.0) return Status::InvalidInput;
      inv = nrm > 0.0 ? 1.0 / nrm : 0.0;
      if (std::isnan(lo) || std::isnan(hi) || lo > hi || lo == kInf || hi == -kInf) return Status::InvalidInput;
      num_equal_bounds += lo == hi;
      // Scaled bounds used by the violation scan; rows never scanned get (-inf, +inf).
      lo_s[j] = -kInf;
      hi_s[j] = kInf;
      if (lo == -kInf && hi == kInf) {
        row_kind[j] = kIgnored;
      } else if (nrm == 0.0) {
        if (lo > tol || hi < -tol) infeasible = true;  // l <= 0 <= u fails
        row_kind[j] = kIgnored;
      } else if (lo == hi) {
        row_kind[j] = kEquality;
        ++num_equality_rows;
      } else {
        row_kind[j] = kInequality;
        lo_s[j] = lo * inv;
        hi_s[j] = hi * inv;
      }
    }
    if (c.row_tolerance_factor) {
      // Row j held to t_j tol: the row scaled by 1 / (t_j ‖c_j‖), so that its violations (and C x,
      // its bounds, its multiplier's scaling) are in units of t_j times the unit-normalised row's.
      const double t = c.row_tolerance_factor[j];
      if (!(t > 0.0 && t <= 1.0)) return Status::InvalidInput;
      inv /= t;
      lo_s[j] /= t;
      hi_s[j] /= t;
    }
    inv_norms[j] = inv;  // (the norms of C's rows are not needed after this loop)
    if (cx_from_norms) {
      const double cxs = cx[j] * inv;
      cx[j] = cxs;
      cx_bad += cxs * 0.0;
      pick_worse_side(j, cxs - lo_s[j], hi_s[j] - cxs, first_worst, first_p, first_side);
    }
  }
  if (infeasible) return Status::Infeasible;
  c.num_equality_rows = num_equality_rows;
  c.num_equal_bounds = num_equal_bounds;
  c.cx_from_norms = cx_from_norms;
  c.cx_bad = cx_bad;
  c.first_p = first_p;
  c.first_side = first_side;
  return Status::Solved;
}

// The problem without variables (n = 0): every row is zero and scale_rows has checked it, so the
// empty x is optimal. Rows with finite l = u are reported active; the warm-start set becomes empty.
Status QpSolver::solve_without_variables(Call& c) noexcept {
  const int nin = c.nin;
  QpResult& result = c.result;
  for (int j = 0; j < nin; ++j)
    if (c.l[j] == c.u[j] && std::isfinite(c.l[j])) result.storage.active[j] = 1;
  result.num_active = 0;
  for (int j = 0; j < nin; ++j) result.num_active += result.storage.active[j] != 0;
  warm_count_ = 0;
  warm_n_ = c.n;
  warm_eq_ = c.neq;
  warm_in_ = nin;
  return Status::Solved;
}

// ------------------------------------------------------------------------------------------------
// Factorization

// Cholesky with diagonal pivoting, P^T sym(H) P = L L^T, then J = L^-T and the unconstrained
// minimum x~0 = -H~^-1 g~ in x_. Returns NotPositiveDefinite for a pivot at or below the threshold,
// NumericalError when x0 leaves the double range (e.g. H = 1e-300, g = 1e10).
// Everything after the factorization works in the permuted coordinates x~ = P^T x (x_ holds x~,
// normals are assembled with columns in pivot order); x = P x~ is restored by write_solution.
// H = I exactly (the range-space filter with W = I): the factorization would give P = I, L = I, J = I
// and x~0 = -g exactly (every pivot is 1, every off-diagonal product 0), so it is skipped (check_values
// set perm_ and x_). J then stays orthogonal, and the active-set updates keep only J1 (compute_steps,
// add_to_active): O(n q) per step instead of rotating all n columns of J.
Status QpSolver::factorize(Call& c) noexcept {
  if (identity_hessian_) return Status::Solved;
  if (const Status s = pivoted_cholesky(c); s != Status::Solved) return s;
  invert_factor(c.n);
  unconstrained_minimum(c);
  if (!all_finite(x_.data(), c.n)) return Status::NumericalError;
  return Status::Solved;
}

// P^T sym(H) P = L L^T in L_ (lower), P in perm_, 1 / L(j, j) in step_ (free until the active-set
// phase). Only the symmetric part of H enters the objective, so sym(H) = (H + H^T)/2 is factorized.
// Diagonal pivoting makes the pivot test reliable: without it, the last pivot of a singular matrix
// such as J^T J (J 6x7) can be as large as 1e-8 * max diag after rounding; with it, the pivots of a
// rank-r matrix fall to roundoff level (~1e-15 relative) after r steps. A pivot at or below
// pd_tolerance * max diag(H) (or, with a pivot floor, below the smaller of the two) is
// NotPositiveDefinite.
Status QpSolver::pivoted_cholesky(const Call& c) noexcept {
  const int n = c.n;
  const auto& H = c.H;
  double max_diag = 0.0;
  for (int i = 0; i < n; ++i) {
    perm_[i] = i;
    r_[i] = H(i, i);  // running Schur-complement diagonal
    max_diag = std::max(max_diag, H(i, i));
  }
  if (!(max_diag > 0.0)) return Status::NotPositiveDefinite;
  double pivot_min = settings_.pd_tolerance * max_diag;
  if (pivot_floor_ > 0.0) pivot_min = std::min(pivot_min, pivot_floor_);  // caller knows H ⪰ 2 floor I
  auto inv_diag = step_.head(n);
  for (int j = 0; j < n; ++j) {
    int b = j;
    for (int i = j + 1; i < n; ++i)
      if (r_[i] > r_[b]) b = i;
    if (b != j) {
      std::swap(perm_[j], perm_[b]);
      std::swap(r_[j], r_[b]);
      for (int k = 0; k < j; ++k) std::swap(L_(j, k), L_(b, k));
    }
    const double djj = r_[j];
    if (!(djj > pivot_min)) return Status::NotPositiveDefinite;
    const double ljj = std::sqrt(djj), inv = 1.0 / ljj;
    L_(j, j) = ljj;
    inv_diag[j] = inv;
    const int pj = perm_[j];
    for (int i = j + 1; i < n; ++i) {
      const int pi = perm_[i];
      double v = 0.5 * (H(pi, pj) + H(pj, pi));
      for (int k = 0; k < j; ++k) v -= L_(i, k) * L_(j, k);
      v *= inv;
      L_(i, j) = v;
      r_[i] -= v * v;
    }
  }
  return Status::Solved;
}

// J = L^-T (upper triangular) from L_ and the inverse diagonal in step_, by rows from the bottom: row i
// needs rows i+1.. only, and the entries of one row are independent dot products (no division chains).
void QpSolver::invert_factor(int n) noexcept {
  const auto inv_diag = step_.head(n);
  for (int i = n - 1; i >= 0; --i) {
    const double inv = inv_diag[i];
    J_(i, i) = inv;
    for (int j = i + 1; j < n; ++j) {
      J_(j, i) = 0.0;
      J_(i, j) = -inv * L_.col(i).segment(i + 1, j - i).dot(J_.col(j).segment(i + 1, j - i));
    }
  }
}

// x~0 = -H~^-1 g~ = -J (J^T g~) in x_, with g~ = P^T g (assembled in normal_, free until the first
// constraint is added).
void QpSolver::unconstrained_minimum(const Call& c) noexcept {
  const int n = c.n;
  for (int k = 0; k < n; ++k) normal_[k] = c.g[perm_[k]];
  x_.head(n).setZero();
  for (int j = 0; j < n; ++j) {
    const double dj = J_.col(j).head(j + 1).dot(normal_.head(j + 1));
    x_.head(j + 1) -= dj * J_.col(j).head(j + 1);
  }
}

// ------------------------------------------------------------------------------------------------
// Active-set steps: directions, add, drop

// Largest residual of a dependent side (with bound `bound`, dual step in r_) explained by tolerance and
// rounding. n+ = sum_k r_k n_k. Evaluating n_k^T x - b_k in floating point errs by about
// eps (|b_k| + ‖n_k‖ |x|) per row (‖n_k‖ = 1, or 1 / t_k for a row held to t_k tol by
// QpSolveOptions::row_tolerance_factor), so the residual of n+ can reach
// eps sum_k |r_k| (|b_k| + ‖n_k‖ |x|) from rounding alone; x itself carries the rounding of earlier
// steps, hence a margin factor of 1e3. `p`: the side's row of C (-1: an equality row).
double QpSolver::dependent_residual_bound(const Call& c, int p, double bound) const noexcept {
  const double xn = x_.head(c.n).norm();
  const double* t = c.row_tolerance_factor;
  const auto normal_norm = [&](int j) { return t && j >= 0 ? 1.0 / t[j] : 1.0; };  // j: row of C
  double acc = std::abs(bound) + normal_norm(p) * xn;
  for (int k = 0; k < active_count_; ++k)
    acc += std::abs(r_[k]) * (std::abs(active_bound_[k]) + normal_norm(active_id_[k] - c.neq) * xn);
  return settings_.feasibility_tolerance + 1e3 * kEps * acc;
}

double QpSolver::compute_steps(int n, bool& dependent) noexcept {
  const int q = active_count_;
  if (identity_hessian_) {
    // H = I: J is orthogonal and only J1 (an orthonormal basis of the active normals) is kept.
    // d1 = J1ᵀ n+, z = n+ − J1 d1 (classical Gram–Schmidt, twice: the second pass restores the
    // orthogonality the first loses when n+ is nearly in the span), ‖d2‖ = ‖z‖ since J2 J2ᵀ = I − J1 J1ᵀ.
    double* __restrict z = step_.data();
    const double* __restrict nv = normal_.data();
    double* __restrict d1 = d_.data();
    double* __restrict r = r_.data();
    for (int i = 0; i < n; ++i) z[i] = nv[i];
    for (int k = 0; k < q; ++k) d1[k] = 0.0;
    if (q > 0) {
      for (int pass = 0; pass < 2; ++pass) {
        for (int k = 0; k < q; ++k) {
          const double c = dot(J_.col(k).data(), z, n);
          d1[k] += c;
          r[k] = c;  // scratch: this pass's coefficients
        }
        for (int k = 0; k < q; ++k) axpy(-r[k], J_.col(k).data(), z, n);
      }
    }
    // q = n active normals (independent, else they would not be active) span everything: n+ is
    // dependent. Exact here as in the factorized form (whose J2 then has no columns), rather than
    // left to the rounding of z, so that add_to_active never writes column n of J.
    const double d2 = q < n ? dot(z, z, n) : 0.0;
    const double dd = dot(nv, nv, n);
    for (int i = q - 1; i >= 0; --i) {  // r = R^-1 d1
      double v = d1[i];
      for (int k = i + 1; k < q; ++k) v -= R_(i, k) * r[k];
      r[i] = v / R_(i, i);
    }
    dependent = !(d2 > kDependenceTol * kDependenceTol * dd);
    return d2;
  }
  double dd = 0.0, d2 = 0.0;
  for (int j = 0; j < n; ++j) {
    // Eigen's dot here, not the two-sum kernel `dot`: with the latter (a different but equally
    // accurate summation order) one nearly-parallel case of QpRandom.NearlyParallelActiveRowsAreSolved
    // (seed 20261274919033, n = 7, 19 rows) ends in NumericalError. That case sits at the rounding
    // edge of the dependence test below, and the test is kept as it is.
    const double v = J_.col(j).head(n).dot(normal_.head(n));
    d_[j] = v;
    dd += v * v;
    if (j >= q) d2 += v * v;
  }
  // z = J2 d2
  double* z = step_.data();
  for (int i = 0; i < n; ++i) z[i] = 0.0;
  for (int j = q; j < n; ++j) axpy(d_[j], J_.col(j).data(), z, n);
  // r = R^-1 d1 (back substitution)
  for (int i = q - 1; i >= 0; --i) {
    double v = d_[i];
    for (int k = i + 1; k < q; ++k) v -= R_(i, k) * r_[k];
    r_[i] = v / R_(i, i);
  }
  dependent = !(d2 > kDependenceTol * kDependenceTol * dd);
  return d2;
}

void QpSolver::add_to_active(int n, int id, int side, double bound, double multiplier, double d2) noexcept {
  const int q = active_count_;
  if (identity_hessian_) {
    // H = I: the new column of J1 is z/‖z‖ (z = step_ from compute_steps), R's new column [d1; ‖z‖].
    // d2 = ‖z‖² as compute_steps returned it (n+ independent, z unchanged since).
    const double h = std::sqrt(d2), inv = 1.0 / h;
    double* __restrict jq = J_.col(q).data();
    const double* __restrict z = step_.data();
    for (int i = 0; i < n; ++i) jq[i] = z[i] * inv;
    d_[q] = h;
  }
  // Rotate d2 = d[q..n-1] onto d[q], applying the same rotations to the columns of J.
  for (int j = identity_hessian_ ? q : n - 1; j > q; --j) {  // (H = I: nothing to rotate)
    if (d_[j] == 0.0) continue;
    double c, s, h;
    givens(d_[j - 1], d_[j], c, s, h);
    d_[j - 1] = h;
    d_[j] = 0.0;
    rotate_columns(J_, n, j - 1, j, c, s);
  }
  for (int i = 0; i <= q; ++i) R_(i, q) = d_[i];
  active_id_[q] = id;
  active_side_[q] = side;
  mult_[q] = multiplier;
  active_bound_[q] = bound;
  ++active_count_;
}

void QpSolver::drop_from_active(int n, int k) noexcept {
  const int q = active_count_;
  // Remove column k of R; columns k+1.. shift left and R becomes upper Hessenberg from column k.
  for (int i = k; i < q - 1; ++i) {
    for (int row = 0; row <= i + 1; ++row) R_(row, i) = R_(row, i + 1);
    active_id_[i] = active_id_[i + 1];
    active_side_[i] = active_side_[i + 1];
    mult_[i] = mult_[i + 1];
    active_bound_[i] = active_bound_[i + 1];
  }
  // Restore triangular form with rotations on rows (i, i+1), mirrored on columns (i, i+1) of J.
  for (int i = k; i < q - 1; ++i) {
    const double b = R_(i + 1, i);
    if (b == 0.0) continue;
    double c, s, h;
    givens(R_(i, i), b, c, s, h);
    R_(i, i) = h;
    R_(i + 1, i) = 0.0;
    for (int col = i + 1; col < q - 1; ++col) {
      const double a0 = R_(i, col), a1 = R_(i + 1, col);
      R_(i, col) = c * a0 + s * a1;
      R_(i + 1, col) = -s * a0 + c * a1;
    }
    rotate_columns(J_, n, i, i + 1, c, s);
  }
  --active_count_;
}

// Sides skipped as dependent (kSkipped) become scannable again: x moved, or the active set lost a row
// that may have made them dependent.
void QpSolver::unskip_sides(Call& c) noexcept {
  if (c.num_skipped == 0) return;
  for (int j = 0; j < c.nin; ++j)
    if (row_active_[j] == kSkipped) row_active_[j] = 0;
  c.num_skipped = 0;
}

// ------------------------------------------------------------------------------------------------
// Equalities

// Adds every equality row (A_eq, then the rows of C with l = u) with a full step, in row order; they
// are never dropped. A row dependent on the active ones is skipped when consistent and is Infeasible
// otherwise; MaxIterations when the limit is reached first.
Status QpSolver::add_equalities(Call& c) noexcept {
  const int n = c.n, neq = c.neq, nin = c.nin;
  const int num_eq_total = neq > 0 || c.num_equality_rows > 0 ? neq + nin : 0;
  for (int id = 0; id < num_eq_total; ++id) {
    double bnd;
    if (id < neq) {
      if (row_norm_[id] == 0.0) continue;
      const double inv = inv_norm_[id];
      for (int k = 0; k < n; ++k) normal_[k] = c.A_eq(id, perm_[k]) * inv;
      bnd = c.b_eq[id] * inv;
    } else {
      const int j = id - neq;
      if (row_kind_[j] != kEquality) continue;
      const double inv = inv_norm_[id];
      for (int k = 0; k < n; ++k) normal_[k] = c.C(j, perm_[k]) * inv;
      bnd = c.l[j] * inv;
    }
    const double s = dot(normal_.data(), x_.data(), n) - bnd;
    bool dependent;
    const double d2 = compute_steps(n, dependent);
    if (dependent) {
      // n+ = N r lies in the span of the active equality normals: consistent (skip) or
      // contradictory. Nearly parallel rows give large r and residuals at the rounding level of
      // that combination, which must not count as a contradiction.
      if (std::abs(s) > dependent_residual_bound(c, id - neq, bnd)) return Status::Infeasible;
      continue;
    }
    if (c.iterations >= c.max_it) return Status::MaxIterations;
    const double t = -s / d2;
    const int q = active_count_;
    axpy(t, step_.data(), x_.data(), n);
    for (int k = 0; k < q; ++k) mult_[k] -= t * r_[k];
    add_to_active(n, id, +1, bnd, t, d2);
    if (id >= neq) row_active_[id - neq] = +1;
    ++c.iterations;
  }
  return Status::Solved;
}

// Equality rows (A_eq and l = u rows of C): +1 if one misses its bound by more than
// kEqualityResidualFactor tolerances plus the rounding of its evaluation, -1 if a bound b/‖a‖ is
// beyond the double range, else 0.
int QpSolver::check_equalities(const Call& c) const noexcept {
  const int n = c.n, neq = c.neq, nin = c.nin;
  for (int id = 0; id < neq + nin; ++id) {
    const bool eq_row = id < neq;
    if (eq_row ? row_norm_[id] == 0.0 : row_kind_[id - neq] != kEquality) continue;
    const double inv = inv_norm_[id];
    const double bnd = (eq_row ? c.b_eq[id] : c.l[id - neq]) * inv;
    if (!std::isfinite(bnd)) return -1;
    double value = 0.0, magnitude = std::abs(bnd);
    for (int k = 0; k < n; ++k) {
      const double e = (eq_row ? c.A_eq(id, perm_[k]) : c.C(id - neq, perm_[k])) * inv * x_[k];
      value += e;
      magnitude += std::abs(e);
    }
    if (std::abs(value - bnd) > kEqualityResidualFactor * c.tol + 1e3 * n * kEps * magnitude) return 1;
  }
  return 0;
}

// ------------------------------------------------------------------------------------------------
// Refinement

// One refinement step on the active set: the least-H-norm correction that puts every active
// constraint back on its bound, with the multipliers that keep stationarity. With res = b − Nᵀx and
// N = H J1 R (from Jᵀ N = [R; 0]): Δx = J1 R⁻ᵀ res gives Nᵀ Δx = res, and H Δx = N R⁻¹ R⁻ᵀ res.
// Steps taken while nearly parallel rows are active leave rounding in the directions they were
// meant to keep fixed (an equality off by 2.8e-6 after three nearly parallel active rows, seen with
// clang builds); the refined x is then scanned again like any other iterate. Active inequality
// multipliers stay >= 0; sides skipped at the old x are scanned again.
void QpSolver::refine_active(Call& c) noexcept {
  const int n = c.n, neq = c.neq;
  const int q = active_count_;
  double* w = d_.data();
  for (int k = 0; k < q; ++k) {
    const int id = active_id_[k];
    const double inv = active_side_[k] * inv_norm_[id];
    double v = 0.0;
    for (int j = 0; j < n; ++j) v += (id < neq ? c.A_eq(id, perm_[j]) : c.C(id - neq, perm_[j])) * inv * x_[j];
    w[k] = active_bound_[k] - v;
  }
  for (int i = 0; i < q; ++i) {  // w = R⁻ᵀ res (forward substitution with Rᵀ)
    double v = w[i];
    for (int k = 0; k < i; ++k) v -= R_(k, i) * w[k];
    w[i] = v / R_(i, i);
  }
  for (int k = 0; k < q; ++k) axpy(w[k], J_.col(k).data(), x_.data(), n);
  for (int i = q - 1; i >= 0; --i) {  // mult += R⁻¹ w (back substitution)
    double v = w[i];
    for (int k = i + 1; k < q; ++k) v -= R_(i, k) * r_[k];
    r_[i] = v / R_(i, i);
    mult_[i] += r_[i];
    const int id = active_id_[i];  // an active inequality's multiplier stays >= 0
    if (id >= neq && row_kind_[id - neq] == kInequality && mult_[i] < 0.0) mult_[i] = 0.0;
  }
  unskip_sides(c);
  ++c.refinements;
}

// True when an active constraint (equality, or inequality side) is off its bound, either way, by more
// than the rounding of its evaluation (1e3 n eps Σ|terms|, the allowance of the final checks without
// their tol). cx_ holds C x of this scan for every row of C, active ones included. A step from a far
// iterate (|x| = 1e7 onto x <= 0.3) or with H⁻¹ ill-conditioned leaves rounding of eps |x_before| cond
// in the rows it makes or keeps active: outward on an inequality that is a violation the final check
// refuses, inward an x off the optimum by as much (complementarity lost), on an equality an error the
// equality check accepts up to 100 tol. Measured against rounding rather than tol, because tol is
// absolute: bounds of 1e-8 (a filter whose request is 1e8 times its rate limits, scaled by the
// request) would otherwise be held only to 1 %. This only asks for a refinement (at most
// kMaxRefinements); what is refused after the last one is decided as before.
bool QpSolver::active_rows_off(const Call& c) const noexcept {
  const int n = c.n, neq = c.neq;
  for (int k = 0; k < active_count_; ++k) {
    const int id = active_id_[k];
    // A row of C at its bound to rounding in this scan's C x (cx_, all rows) needs no second
    // evaluation: Σ|terms| ≥ |value| ≈ |bound|.
    if (id >= neq &&
        std::abs(active_side_[k] * cx_[id - neq] - active_bound_[k]) <= 1e3 * n * kEps * std::abs(active_bound_[k]))
      continue;
    const double inv = active_side_[k] * inv_norm_[id];
    double value = 0.0, magnitude = 0.0;
    for (int j = 0; j < n; ++j) {
      const double e = (id < neq ? c.A_eq(id, perm_[j]) : c.C(id - neq, perm_[j])) * inv * x_[j];
      value += e;
      magnitude += std::abs(e);
    }
    if (std::abs(value - active_bound_[k]) > 1e3 * n * kEps * magnitude) return true;
  }
  return false;
}

// ------------------------------------------------------------------------------------------------
// Inequalities: the main loop

// Until no inequality side is violated by more than tol: evaluate C x, pick the most violated side,
// add it (add_side). At a primal-feasible iterate the equality rows are checked and the active set
// refined when they, or the active rows, drifted off their bounds (at most kMaxRefinements times).
// Returns Solved at the optimum (c.equalities_checked says whether the equality rows held there), or
// the failure: NumericalError (C x or an equality bound beyond the double range, a NaN step),
// Infeasible, MaxIterations.
Status QpSolver::add_violated_sides(Call& c) noexcept {
  const bool use_warm =
      settings_.warm_start && warm_count_ > 0 && warm_n_ == c.n && warm_eq_ == c.neq && warm_in_ == c.nin;
  // C x0 from the row-norm pass (H = I) is the first scan's, unless an equality step moved x.
  bool cx_current = c.cx_from_norms && c.iterations == 0;
  for (;;) {
    bool first_scan;
    if (const Status s = evaluate_rows(c, cx_current, first_scan); s != Status::Solved) return s;
    cx_current = false;
    int side = 0;
    const int p = pick_violated_side(c, use_warm, first_scan, side);
    if (p < 0) {  // primal feasible: optimal once the equality rows hold (else refined, scanned again)
      const int state = c.neq > 0 || c.num_equality_rows > 0 ? check_equalities(c) : 0;
      if ((state == 1 || (state == 0 && active_rows_off(c))) && c.refinements < kMaxRefinements) {
        refine_active(c);
        continue;
      }
      if (state == -1) return Status::NumericalError;
      c.equalities_checked = state == 0;
      return Status::Solved;
    }
    if (const Status s = add_side(c, p, side); s != Status::Solved) return s;
  }
}

// C x per unit-normalised row in cx_, for every row of C. `cx_current`: cx_ already holds the scan of
// this x (the row-norm pass, H = I); `first_scan` is then set when that pass's pick holds (every value
// finite). Rows of huge entries (up to ~1e308, scaled by their largest entry at setup) times a large x
// overflow in C x itself; a NaN or inf there would never look violated (found by fuzz_qp: rows of
// 1.8e300, x ~ 4e8, Solved with violations of 5e7). Those rows are evaluated again, already scaled; one
// whose value is still not finite is NumericalError.
Status QpSolver::evaluate_rows(const Call& c, bool cx_current, bool& first_scan) noexcept {
  const int n = c.n, neq = c.neq, nin = c.nin;
  bool cx_finite = true;
  first_scan = false;
  if (cx_current) {
    cx_finite = c.cx_bad == 0.0;
    first_scan = cx_finite;  // the row loop's scan holds (no row was evaluated again)
  } else if (nin > 0) {  // (without rows, C may have any number of columns; nothing is then scanned)
    cx_finite = scaled_products(c.C.data(), c.C.outerStride(), perm_.data(), x_.data(), n, nin,
                                inv_norm_.data() + neq, cx_.data());
  }
  for (int j = 0; !cx_finite && j < nin; ++j) {
    if (std::isfinite(cx_[j])) continue;
    const double inv = inv_norm_[neq + j];
    double v = 0.0;
    for (int k = 0; k < n; ++k) v += (c.C(j, perm_[k]) * inv) * x_[k];
    if (!std::isfinite(v)) return Status::NumericalError;  // x beyond the double range, or a row value that is
    cx_[j] = v;
  }
  return Status::Solved;
}

// The most violated inactive inequality side (violation beyond tol): its row, or -1 when there is none,
// and its side in `side` (+1 lower, -1 upper). With warm start, the sides active at the last Solved
// solve are tried first; else the first scan's pick from scale_rows when it holds; else every row in
// order (lower side first, strictly worse replaces). Rows with infinite scaled bounds are never picked.
int QpSolver::pick_violated_side(const Call& c, bool use_warm, bool first_scan, int& side) const noexcept {
  int p = -1, p_side = 0;
  double worst = -c.tol;
  if (use_warm) {
    for (int w = 0; w < warm_count_; ++w) {
      const int j = warm_row_[w];
      if (row_kind_[j] != kInequality || row_active_[j] != 0) continue;
      const double cxs = cx_[j];
      const double v = warm_side_[w] > 0 ? cxs - lo_scaled_[j] : hi_scaled_[j] - cxs;
      if (v < worst) {  // an infinite bound gives +inf, never chosen
        worst = v;
        p = j;
        p_side = warm_side_[w];
      }
    }
  }
  if (p < 0 && first_scan) {
    p = c.first_p;
    p_side = c.first_side;
  } else if (p < 0) {
    for (int j = 0; j < c.nin; ++j) {
      if (row_active_[j] != 0) continue;
      // (+inf for l = -inf, u = +inf, or a row that is not scanned)
      pick_worse_side(j, cx_[j] - lo_scaled_[j], hi_scaled_[j] - cx_[j], worst, p, p_side);
    }
  }
  side = p_side;
  return p;
}

// Adds side `side` of C row p (violated at x_): steps along the primal and dual directions, dropping
// every active inequality whose multiplier a step would make negative (partial steps), until the side
// is active (full step). A side dependent on the active rows is either proven infeasible (Infeasible),
// or, when its violation is within the rounding of that combination, marked kSkipped (after a
// refinement if the violation is large). Returns Solved when the side was added or skipped, or
// MaxIterations / Infeasible / NumericalError.
Status QpSolver::add_side(Call& c, int p, int side) noexcept {
  const int n = c.n, neq = c.neq;
  set_normal(c, p, side);
  const double bnd = side > 0 ? lo_scaled_[p] : -hi_scaled_[p];
  double u_plus = 0.0;  // the multiplier n+ has accumulated in partial steps
  for (;;) {
    if (c.iterations >= c.max_it) return Status::MaxIterations;
    const double s = dot(normal_.data(), x_.data(), n) - bnd;
    bool dependent;
    const double d2 = compute_steps(n, dependent);
    int k_drop;
    const double t1 = blocking_step(c, k_drop);
    // Full (primal) step length: makes the new constraint active.
    const double t2 = dependent ? kInf : -s / d2;
    if (k_drop < 0 && dependent) {
      // n+ = N r with r <= 0 on every active inequality: for all feasible x, n+^T x <= the value
      // it has now, so the violation s proves infeasibility -- unless s is within the rounding
      // error of evaluating that combination (nearly parallel active rows give large r). Such a
      // side is skipped until the active set next loses a constraint (while the rows spanning n+
      // stay active, steps keep n+^T x constant). A skip is possible only before any dual step
      // for n+ (u_plus = 0); afterwards the multipliers already carry n+.
      const double skip_bound = dependent_residual_bound(c, p, bnd);
      // A violation beyond half the cap that a skipped side is held to at the end is first checked
      // against a refined x: drift of the active rows along n+ (rounding of steps taken with nearly
      // parallel rows active) shows up here as violation.
      if (u_plus == 0.0 && -s <= skip_bound && -s > 0.5 * kSkippedSideCap * (1.0 + std::abs(bnd)) &&
          c.refinements < kMaxRefinements) {
        refine_active(c);
        continue;
      }
      if (u_plus == 0.0 && -s <= skip_bound) {
        row_active_[p] = kSkipped;
        skip_slack_[p] = skip_bound;
        ++c.num_skipped;
        return Status::Solved;
      }
      return Status::Infeasible;
    }
    if (k_drop < 0 && !(t2 <= t1)) {
      // No blocking constraint (t1 = inf) and no full step: t2 is NaN because the violation s is
      // (an earlier step took x beyond the double range). Without this the partial step below
      // would drop active entry -1 (found by fuzz_qp: a heap read before active_id_).
      return Status::NumericalError;
    }
    const int q = active_count_;
    if (t2 <= t1) {  // full step: n+ becomes active
      axpy(t2, step_.data(), x_.data(), n);
      for (int k = 0; k < q; ++k) mult_[k] -= t2 * r_[k];
      add_to_active(n, neq + p, side, bnd, u_plus + t2, d2);
      row_active_[p] = side;
      ++c.iterations;
      return Status::Solved;
    }
    // Partial step, then drop the blocking constraint and retry n+.
    if (!dependent) axpy(t1, step_.data(), x_.data(), n);
    for (int k = 0; k < q; ++k) {
      mult_[k] -= t1 * r_[k];
      const int id = active_id_[k];
      if (id >= neq && row_kind_[id - neq] == kInequality && mult_[k] < 0.0) mult_[k] = 0.0;
    }
    u_plus += t1;
    row_active_[active_id_[k_drop] - neq] = 0;
    drop_from_active(n, k_drop);
    ++c.iterations;
    unskip_sides(c);  // the rows that made skipped sides dependent may be gone: rescan them
  }
}

// normal_ = the unit normal n+ of side `side` of C row p (">=" form: side * c_p / ‖c_p‖), with its
// entries in pivot order (P = I with H = I).
void QpSolver::set_normal(const Call& c, int p, int side) noexcept {
  const double inv = side * inv_norm_[c.neq + p];
  const double* __restrict cp = c.C.data() + p;
  const std::ptrdiff_t cs = c.C.outerStride();
  const int* __restrict perm = perm_.data();
  double* __restrict nv = normal_.data();
  const int n = c.n;
  if (identity_hessian_) {  // P = I
    for (int k = 0; k < n; ++k, cp += cs) nv[k] = *cp * inv;
  } else {
    for (int k = 0; k < n; ++k) nv[k] = cp[perm[k] * cs] * inv;
  }
}

// Ratio test of the partial (dual) step: the step length t1 at which the first active inequality
// multiplier reaches zero along the dual direction r_, and that entry in k_drop; +inf and -1 when no
// multiplier decreases (entries of r at or below kDualStepTol max|r| count as zero; equalities never
// block).
double QpSolver::blocking_step(const Call& c, int& k_drop) const noexcept {
  const int q = active_count_, neq = c.neq;
  double r_max = 0.0;
  for (int k = 0; k < q; ++k) r_max = std::max(r_max, std::abs(r_[k]));
  const double r_tol = kDualStepTol * r_max;
  double t1 = kInf;
  k_drop = -1;
  for (int k = 0; k < q; ++k) {
    if (active_id_[k] < neq || row_kind_[active_id_[k] - neq] == kEquality) continue;
    if (r_[k] > r_tol) {
      const double ratio = mult_[k] / r_[k];
      if (ratio < t1) {
        t1 = ratio;
        k_drop = k;
      }
    }
  }
  return t1;
}

// ------------------------------------------------------------------------------------------------
// Certificate and output

// The final checks at the optimum x, refusing (NumericalError) rather than returning Solved:
// - x or a multiplier is not finite (without a step x is x0, already checked; without an active
//   constraint there is no multiplier);
// - an equality row misses its bound. Equalities are added first and never rescanned: a later step
//   can only keep them in exact arithmetic, but the step that made one active can lose it to
//   cancellation when the unconstrained minimum is far away (H = 4e-16, g = -4, x = 1e16 - 4 * 2.5e15
//   = 0 instead of 1 for the row x = 1), and steps with nearly parallel active rows leave rounding in
//   it. Each primal-feasible iterate checked them (check_equalities) and refined the active set up to
//   kMaxRefinements times; one that still misses its bound is refused. The bound leaves room for
//   nearly parallel equality rows, whose residuals carry their conditioning.
// - an active side, or a side skipped as dependent, misses its bound (side_holds). Those are not
//   rescanned either: an active side lost to the same cancellation (H = 1e-299, g = 2.1,
//   row -3.8 x <= -4: x = 0), or a skipped one whose "rounding" was in fact a violation (rows of norm
//   1e-304 against 4, x = 1e304). Skipped sides get their dependent_slack here.
Status QpSolver::certify(Call& c) noexcept {
  if ((c.iterations > 0 && !all_finite_small(x_.data(), c.n)) ||
      (active_count_ > 0 && !all_finite_small(mult_.data(), active_count_)))
    return Status::NumericalError;
  if (!c.equalities_checked) return Status::NumericalError;
  const int neq = c.neq;
  if (c.num_skipped > 0) {  // active and skipped sides, by row
    for (int j = 0; j < c.nin; ++j)
      if (row_kind_[j] == kInequality && row_active_[j] != 0 && !side_holds(c, j)) return Status::NumericalError;
  } else {  // active sides only: the active set lists them
    for (int k = 0; k < active_count_; ++k) {
      const int j = active_id_[k] - neq;
      if (j >= 0 && row_kind_[j] == kInequality && !side_holds(c, j)) return Status::NumericalError;
    }
  }
  return Status::Solved;
}

// False when row j of C misses its side by more than the rounding of its evaluation (plus tol; for a
// skipped side, the skip-time bound, which carries the conditioning of nearly parallel rows, capped at
// kSkippedSideCap). A skipped side that holds gets that distance as its dependent_slack.
bool QpSolver::side_holds(Call& c, int j) const noexcept {
  const int n = c.n;
  const double inv = inv_norm_[c.neq + j];
  double value = 0.0, magnitude = 0.0;
  for (int k = 0; k < n; ++k) {
    const double e = c.C(j, perm_[k]) * inv * x_[k];
    value += e;
    magnitude += std::abs(e);
  }
  const double slack =
      std::max(c.tol + 1e3 * n * kEps * magnitude,
               row_active_[j] == kSkipped ? std::min(2.0 * skip_slack_[j], kSkippedSideCap * (1.0 + magnitude)) : 0.0);
  if (value < lo_scaled_[j] - slack || value > hi_scaled_[j] + slack) return false;
  // (reported for the unit-normalised row: a row held to t_j tol is scaled by 1 / t_j here)
  if (row_active_[j] == kSkipped)
    c.result.storage.dependent_slack[j] = c.row_tolerance_factor ? slack * c.row_tolerance_factor[j] : slack;
  return true;
}

// Writes the solution: x = P x~ (P = I with H = I) and the objective ½xᵀHx + gᵀx summed in the order
// of x; the multipliers in the original rows' convention (y_eq, z), the active sides (rows with l = u
// always active), and the active inequality sides as the next warm start. NumericalError when x is
// representable but the objective is not.
Status QpSolver::write_solution(Call& c) noexcept {
  const int n = c.n, neq = c.neq, nin = c.nin;
  QpResult& result = c.result;
  QpResult::Storage& out = result.storage;
  const auto& g = c.g;
  double* __restrict x_out = out.x.data();
  double obj = 0.0;
  if (identity_hessian_) {
    for (int k = 0; k < n; ++k) {
      const double xk = x_[k];
      x_out[k] = xk;
      obj += xk * (0.5 * xk + g[k]);
    }
  } else {
    for (int k = 0; k < n; ++k) x_out[perm_[k]] = x_[k];
    const auto xo = out.x.head(n);
    for (int j = 0; j < n; ++j) obj += xo[j] * (0.5 * c.H.col(j).dot(xo) + g[j]);
  }
  const int q = active_count_;
  int warm = 0;
  for (int k = 0; k < q; ++k) {
    const int id = active_id_[k];
    const int side = active_side_[k];
    double m = mult_[k];
    if (id < neq) {
      out.y_eq[id] = -m * inv_norm_[id];
      continue;
    }
    const int j = id - neq;
    if (row_kind_[j] == kInequality) {
      if (m < 0.0) m = 0.0;
      out.active[j] = -side;  // side +1 = lower bound = reported -1
      warm_row_[warm] = j;
      warm_side_[warm] = side;
      ++warm;
    }
    out.z[j] = -side * m * inv_norm_[id];
  }
  int num_active = warm;  // the active inequality rows; rows with l = u are reported active too
  if (c.num_equal_bounds > 0) {
    num_active = 0;
    for (int j = 0; j < nin; ++j) {
      if (c.l[j] == c.u[j]) out.active[j] = out.z[j] >= 0.0 ? 1 : -1;  // both sides active
      num_active += out.active[j] != 0;
    }
  }
  result.num_active = num_active;
  if (!std::isfinite(obj)) return Status::NumericalError;  // x representable, ½xᵀHx + gᵀx not
  result.objective = obj;
  warm_count_ = warm;
  warm_n_ = n;
  warm_eq_ = neq;
  warm_in_ = nin;
  return Status::Solved;
}

}  // namespace rangeguard

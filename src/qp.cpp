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
#include "rangeguard/qp.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstring>
#include <limits>
#include <sstream>
#include <stdexcept>
#include <string>

#include "sse2.hpp"

namespace rangeguard {
namespace {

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
/// row_active_ value of a side satisfied to rounding but dependent on the active set (see below).
constexpr int kSkipped = 2;
/// A skipped side holds at Solved to at most this relative distance, kSkippedSideCap (1 + Σ|c_j x_j|/‖c‖)
/// (QpResult::dependent_slack).
constexpr double kSkippedSideCap = 1e-6;

inline void givens(double a, double b, double& c, double& s, double& h) noexcept {
  // Plain sqrt instead of std::hypot: several times faster, and the entries here (entries of
  // J = L^-T Q and of J^T n with |n| = 1) are far from overflow.
  h = std::sqrt(a * a + b * b);
  c = a / h;
  s = b / h;
}

// Rotates columns j0 and j1 of the top n rows of M: col0 <- c col0 + s col1, col1 <- -s col0 + c col1.
inline void rotate_columns(Eigen::MatrixXd& M, int n, int j0, int j1, double c, double s) noexcept {
  double* p = M.col(j0).data();
  double* q = M.col(j1).data();
  for (int i = 0; i < n; ++i) {
    const double a = p[i], b = q[i];
    p[i] = c * a + s * b;
    q[i] = -s * a + c * b;
  }
}

// x * 0 is 0 for finite x and NaN for +-inf and NaN, so the sum is 0 exactly when all entries are
// finite. Plain loops over the columns (no early exit): at the filter's sizes (n <= 12) Eigen's
// dynamic-size reductions spend more on alignment peeling than on the arithmetic.
// Four independent sums: one chain of dependent additions would cost an add latency per entry.
bool all_finite(const double* v, Eigen::Index n) noexcept {
  double a0 = 0.0, a1 = 0.0, a2 = 0.0, a3 = 0.0;
  Eigen::Index i = 0;
  for (; i + 3 < n; i += 4) {
    a0 += v[i] * 0.0;
    a1 += v[i + 1] * 0.0;
    a2 += v[i + 2] * 0.0;
    a3 += v[i + 3] * 0.0;
  }
  for (; i < n; ++i) a0 += v[i] * 0.0;
  return (a0 + a1) + (a2 + a3) == 0.0;
}
template <typename Derived>
bool all_finite(const Eigen::DenseBase<Derived>& m) noexcept {
  const Eigen::Index rows = m.rows(), cols = m.cols(), stride = m.derived().outerStride();
  const double* d = m.derived().data();
  if (stride == rows || cols <= 1) return all_finite(d, rows * cols);  // contiguous
  bool ok = true;
  for (Eigen::Index j = 0; j < cols; ++j) ok &= all_finite(d + j * stride, rows);
  return ok;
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

// all_finite for the short vectors of the active-set phase (n, q <= 12): one sum, inlined.
inline bool all_finite_small(const double* v, int n) noexcept {
  double a = 0.0;
  for (int i = 0; i < n; ++i) a += v[i] * 0.0;
  return a == 0.0;
}

// Small dense kernels on raw pointers (n <= 12 here, see above). dot: two partial sums, even and odd.
inline double dot(const double* __restrict a, const double* __restrict b, int n) noexcept {
  double s0 = 0.0, s1 = 0.0;
  int i = 0;
  for (; i + 1 < n; i += 2) {
    s0 += a[i] * b[i];
    s1 += a[i + 1] * b[i + 1];
  }
  if (i < n) s0 += a[i] * b[i];
  return s0 + s1;
}
inline void axpy(double alpha, const double* __restrict x, double* __restrict y, int n) noexcept {
  for (int i = 0; i < n; ++i) y[i] += alpha * x[i];
}
inline void add_squares(const double* __restrict x, double* __restrict acc, int n) noexcept {
  for (int i = 0; i < n; ++i) acc[i] += x[i] * x[i];
}
// For rows j < rows of the column-major M (n >= 1 columns, outer stride `stride`):
// acc[j] = Σ_k M(j,k)² and y[j] = Σ_k x[k] M(j,k), both summed in k order from the k = 0 product
// (the same operations as acc = M(:,0)², y = x[0] M(:,0), then += column by column), with the row
// pair in registers across the columns.
void squares_and_products(const double* M, std::ptrdiff_t stride, const double* x, int n, int rows,
                          double* __restrict acc, double* __restrict y) noexcept {
  int j = 0;
#if RANGEGUARD_SSE2
  for (; j + 3 < rows; j += 4) {  // two row pairs share each broadcast of x[k]
    __m128d c = _mm_loadu_pd(M + j), e = _mm_loadu_pd(M + j + 2), xk = _mm_set1_pd(x[0]);
    __m128d a = _mm_mul_pd(c, c), b = _mm_mul_pd(e, e);
    __m128d v = _mm_mul_pd(xk, c), w = _mm_mul_pd(xk, e);
    for (int k = 1; k < n; ++k) {
      c = _mm_loadu_pd(M + k * stride + j);
      e = _mm_loadu_pd(M + k * stride + j + 2);
      xk = _mm_set1_pd(x[k]);
      a = _mm_add_pd(a, _mm_mul_pd(c, c));
      b = _mm_add_pd(b, _mm_mul_pd(e, e));
      v = _mm_add_pd(v, _mm_mul_pd(xk, c));
      w = _mm_add_pd(w, _mm_mul_pd(xk, e));
    }
    _mm_storeu_pd(acc + j, a);
    _mm_storeu_pd(acc + j + 2, b);
    _mm_storeu_pd(y + j, v);
    _mm_storeu_pd(y + j + 2, w);
  }
  for (; j + 1 < rows; j += 2) {
    __m128d c = _mm_loadu_pd(M + j);
    __m128d a = _mm_mul_pd(c, c);
    __m128d v = _mm_mul_pd(_mm_set1_pd(x[0]), c);
    for (int k = 1; k < n; ++k) {
      c = _mm_loadu_pd(M + k * stride + j);
      a = _mm_add_pd(a, _mm_mul_pd(c, c));
      v = _mm_add_pd(v, _mm_mul_pd(_mm_set1_pd(x[k]), c));
    }
    _mm_storeu_pd(acc + j, a);
    _mm_storeu_pd(y + j, v);
  }
#endif
  for (; j < rows; ++j) {
    double c = M[j];
    double a = c * c, v = x[0] * c;
    for (int k = 1; k < n; ++k) {
      c = M[k * stride + j];
      a += c * c;
      v += x[k] * c;
    }
    acc[j] = a;
    y[j] = v;
  }
}

// y[j] = (Σ_k x[k] M(j, perm[k])) * scale[j] for j < rows (n >= 1; the sum from the k = 0 product in
// k order, as cx = x[0] M(:,perm[0]), then += column by column), the row pair in registers. Returns
// whether every y[j] is finite (a sum of y * 0, as all_finite).
bool scaled_products(const double* M, std::ptrdiff_t stride, const int* perm, const double* x, int n, int rows,
                     const double* scale, double* __restrict y) noexcept {
  int j = 0;
  double bad = 0.0;
#if RANGEGUARD_SSE2
  __m128d bad2 = _mm_setzero_pd();
  for (; j + 3 < rows; j += 4) {  // two row pairs share each broadcast of x[k]
    const double* m0 = M + perm[0] * stride + j;
    __m128d xk = _mm_set1_pd(x[0]);
    __m128d v = _mm_mul_pd(xk, _mm_loadu_pd(m0)), w = _mm_mul_pd(xk, _mm_loadu_pd(m0 + 2));
    for (int k = 1; k < n; ++k) {
      const double* mk = M + perm[k] * stride + j;
      xk = _mm_set1_pd(x[k]);
      v = _mm_add_pd(v, _mm_mul_pd(xk, _mm_loadu_pd(mk)));
      w = _mm_add_pd(w, _mm_mul_pd(xk, _mm_loadu_pd(mk + 2)));
    }
    v = _mm_mul_pd(v, _mm_loadu_pd(scale + j));
    w = _mm_mul_pd(w, _mm_loadu_pd(scale + j + 2));
    _mm_storeu_pd(y + j, v);
    _mm_storeu_pd(y + j + 2, w);
    bad2 = _mm_add_pd(bad2, _mm_add_pd(_mm_mul_pd(v, _mm_setzero_pd()), _mm_mul_pd(w, _mm_setzero_pd())));
  }
  for (; j + 1 < rows; j += 2) {
    __m128d v = _mm_mul_pd(_mm_set1_pd(x[0]), _mm_loadu_pd(M + perm[0] * stride + j));
    for (int k = 1; k < n; ++k) v = _mm_add_pd(v, _mm_mul_pd(_mm_set1_pd(x[k]), _mm_loadu_pd(M + perm[k] * stride + j)));
    v = _mm_mul_pd(v, _mm_loadu_pd(scale + j));
    _mm_storeu_pd(y + j, v);
    bad2 = _mm_add_pd(bad2, _mm_mul_pd(v, _mm_setzero_pd()));
  }
  bad = _mm_cvtsd_f64(bad2) + _mm_cvtsd_f64(_mm_unpackhi_pd(bad2, bad2));
#endif
  for (; j < rows; ++j) {
    double v = x[0] * M[perm[0] * stride + j];
    for (int k = 1; k < n; ++k) v += x[k] * M[perm[k] * stride + j];
    v *= scale[j];
    y[j] = v;
    bad += v * 0.0;
  }
  return bad == 0.0;
}

// True when H is exactly the identity (then P^T sym(H) P = L L^T has P = L = I). First, for contiguous
// H, a byte comparison with the identity (`identity`, n × n column-major; memcmp is a few vector
// compares at these sizes); when that fails, the exact test below, which also accepts -0 entries. A sum of absolute
// values is 0 exactly when every term is (no cancellation; a subnormal stays nonzero, NaN and inf
// are not 0), and unlike a chain of compares it vectorizes. With contiguous columns the entries
// between two diagonal entries form one run of n.
bool is_identity(const Eigen::Ref<const Eigen::MatrixXd>& H, const double* identity) noexcept {
  const int n = static_cast<int>(H.rows());
  const double* d = H.data();
  const std::ptrdiff_t stride = H.outerStride();
  if (n > 0 && stride == n && std::memcmp(d, identity, sizeof(double) * static_cast<std::size_t>(n) * n) == 0) return true;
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
  x_ = Eigen::VectorXd::Zero(max_variables);
  y_eq_ = Eigen::VectorXd::Zero(max_equalities);
  z_ = Eigen::VectorXd::Zero(max_inequalities);
  active_ = Eigen::VectorXi::Zero(max_inequalities);
  dependent_slack_ = Eigen::VectorXd::Zero(max_inequalities);
}

// ------------------------------------------------------------------------------------------------
// Solver

QpSolver::QpSolver(int max_variables, int max_equalities, int max_inequalities, QpSettings settings)
    : settings_(settings), max_n_(max_variables), max_eq_(max_equalities), max_in_(max_inequalities) {
  if (max_variables < 0 || max_equalities < 0 || max_inequalities < 0)
    throw std::invalid_argument("QpSolver: maximum sizes must be >= 0, got (" + std::to_string(max_variables) +
                                ", " + std::to_string(max_equalities) + ", " + std::to_string(max_inequalities) +
                                ")");
  settings_.validate();
  const int n = max_n_;
  L_ = Eigen::MatrixXd::Zero(n, n);
  J_ = Eigen::MatrixXd::Zero(n, n);
  R_ = Eigen::MatrixXd::Zero(n, n);
  x_ = Eigen::VectorXd::Zero(n);
  d_ = Eigen::VectorXd::Zero(n);
  step_ = Eigen::VectorXd::Zero(n);
  r_ = Eigen::VectorXd::Zero(n);
  normal_ = Eigen::VectorXd::Zero(n);
  mult_ = Eigen::VectorXd::Zero(n);
  active_bound_ = Eigen::VectorXd::Zero(n);
  row_norm_ = Eigen::VectorXd::Zero(max_eq_ + max_in_);
  inv_norm_ = Eigen::VectorXd::Zero(max_eq_ + max_in_);
  lo_scaled_ = Eigen::VectorXd::Zero(max_in_);
  hi_scaled_ = Eigen::VectorXd::Zero(max_in_);
  skip_slack_ = Eigen::VectorXd::Zero(max_in_);
  cx_ = Eigen::VectorXd::Zero(max_in_);
  active_id_ = Eigen::VectorXi::Zero(n);
  perm_ = Eigen::VectorXi::Zero(n);
  active_side_ = Eigen::VectorXi::Zero(n);
  row_kind_ = Eigen::VectorXi::Zero(max_in_);
  row_active_ = Eigen::VectorXi::Zero(max_in_);
  warm_row_ = Eigen::VectorXi::Zero(n);
  warm_side_ = Eigen::VectorXi::Zero(n);
  identity_ = Eigen::VectorXd::Zero(static_cast<Eigen::Index>(n) * n);
  for (int i = 0; i < n; ++i) identity_[i * (n + 1)] = 1.0;
  identity_n_ = n;
}

QpResult QpSolver::make_result() const { return QpResult(max_n_, max_eq_, max_in_); }

void QpSolver::set_pivot_floor(double floor) noexcept { pivot_floor_ = floor > 0.0 && std::isfinite(floor) ? floor : 0.0; }

void QpSolver::reset_warm_start() noexcept {
  warm_count_ = 0;
  warm_n_ = warm_eq_ = warm_in_ = -1;
}

Status QpSolver::solve(const QpProblem& p, QpResult& result) noexcept {
  return solve(p.H, p.g, p.A_eq, p.b_eq, p.C, p.l, p.u, result);
}

Status QpSolver::solve(const Eigen::Ref<const Eigen::MatrixXd>& H, const Eigen::Ref<const Eigen::VectorXd>& g,
                       const Eigen::Ref<const Eigen::MatrixXd>& A_eq, const Eigen::Ref<const Eigen::VectorXd>& b_eq,
                       const Eigen::Ref<const Eigen::MatrixXd>& C, const Eigen::Ref<const Eigen::VectorXd>& l,
                       const Eigen::Ref<const Eigen::VectorXd>& u, QpResult& result) noexcept {
  return solve_started(std::chrono::steady_clock::now(), H, g, A_eq, b_eq, C, l, u, result);
}

Status QpSolver::solve_started(std::chrono::steady_clock::time_point t0, const Eigen::Ref<const Eigen::MatrixXd>& H,
                               const Eigen::Ref<const Eigen::VectorXd>& g, const Eigen::Ref<const Eigen::MatrixXd>& A_eq,
                               const Eigen::Ref<const Eigen::VectorXd>& b_eq, const Eigen::Ref<const Eigen::MatrixXd>& C,
                               const Eigen::Ref<const Eigen::VectorXd>& l, const Eigen::Ref<const Eigen::VectorXd>& u,
                               QpResult& result) noexcept {
  const Status status = solve_impl(H, g, A_eq, b_eq, C, l, u, result);
  result.status = status;
  if (status != Status::Solved) {
    // Documented failure output: x = 0, multipliers 0, nothing active.
    result.x_.head(result.num_variables).setZero();
    result.y_eq_.head(result.num_equalities).setZero();
    result.z_.head(result.num_inequalities).setZero();
    result.active_.head(result.num_inequalities).setZero();
    result.dependent_slack_.head(result.num_inequalities).setZero();
    result.num_active = 0;
    result.objective = 0.0;
  }
  const auto t1 = std::chrono::steady_clock::now();
  result.solve_time_us = std::chrono::duration<double, std::micro>(t1 - t0).count();
  return status;
}

double QpSolver::dependent_residual_bound(int n, double bound) const noexcept {
  // n+ = sum_k r_k n_k. Evaluating n_k^T x - b_k in floating point errs by about
  // eps (|b_k| + |x|) per row (unit normals), so the residual of n+ can reach
  // eps sum_k |r_k| (|b_k| + |x|) from rounding alone; x itself carries the rounding of earlier
  // steps, hence a margin factor of 1e3.
  constexpr double eps = std::numeric_limits<double>::epsilon();
  const double xn = x_.head(n).norm();
  double acc = std::abs(bound) + xn;
  for (int k = 0; k < active_count_; ++k) acc += std::abs(r_[k]) * (std::abs(active_bound_[k]) + xn);
  return settings_.feasibility_tolerance + 1e3 * eps * acc;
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
    // Eigen's dot here, not the two-sum loop below: with the latter one nearly-parallel case of
    // QpRandom.NearlyParallelActiveRowsAreSolved (seed 20261274919033) ends in NumericalError. The
    // dependence test on d is at the rounding edge there; see docs/bench.md.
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

Status QpSolver::solve_impl(const Eigen::Ref<const Eigen::MatrixXd>& H, const Eigen::Ref<const Eigen::VectorXd>& g,
                            const Eigen::Ref<const Eigen::MatrixXd>& A_eq,
                            const Eigen::Ref<const Eigen::VectorXd>& b_eq, const Eigen::Ref<const Eigen::MatrixXd>& C,
                            const Eigen::Ref<const Eigen::VectorXd>& l, const Eigen::Ref<const Eigen::VectorXd>& u,
                            QpResult& result) noexcept {
  result.iterations = 0;
  result.num_active = 0;
  result.objective = 0.0;
  result.num_variables = result.num_equalities = result.num_inequalities = 0;
  // A result too small for this solver (e.g. default-constructed) cannot be written without
  // allocating: InvalidInput. make_result() gives a result of the right size.
  if (result.x_.size() < max_n_ || result.y_eq_.size() < max_eq_ || result.z_.size() < max_in_ ||
      result.active_.size() < max_in_ || result.dependent_slack_.size() < max_in_)
    return Status::InvalidInput;

  // ---- sizes -------------------------------------------------------------------------------
  const Eigen::Index n_ = g.size(), neq_ = b_eq.size(), nin_ = l.size();
  const bool sizes_ok = n_ <= max_n_ && neq_ <= max_eq_ && nin_ <= max_in_ && H.rows() == n_ && H.cols() == n_ &&
                        A_eq.rows() == neq_ && (A_eq.cols() == n_ || neq_ == 0) && C.rows() == nin_ &&
                        (C.cols() == n_ || nin_ == 0) && u.size() == nin_;
  if (!sizes_ok) return Status::InvalidInput;  // sizes stay 0: x() is empty
  const int n = static_cast<int>(n_), neq = static_cast<int>(neq_), nin = static_cast<int>(nin_);
  result.num_variables = n;
  result.num_equalities = neq;
  result.num_inequalities = nin;
  // Entries the output loop does not write stay zero (x is written in full at Solved, and solve()
  // zeroes everything on failure); z, active and dependent_slack are zeroed in the row loop below.
  // Plain loops: Eigen's setZero on a dynamic head calls memset.
  for (int i = 0; i < neq; ++i) result.y_eq_[i] = 0.0;

  // ---- values ------------------------------------------------------------------------------
  // H = I (checked exactly) takes the factorization-free path below; it is finite.
  if (n != identity_n_) {  // another size than the last solve: the n × n identity, column-major
    for (int i = 0; i < n * n; ++i) identity_[i] = 0.0;
    for (int i = 0; i < n; ++i) identity_[i * (n + 1)] = 1.0;
    identity_n_ = n;
  }
  const bool identity_hessian = is_identity(H, identity_.data());
  identity_hessian_ = identity_hessian;
  if (identity_hessian) {  // the unconstrained optimum x0 = -g, in the identity order (P = I)
    int* __restrict perm = perm_.data();
    double* __restrict x0 = x_.data();
    double g_bad = 0.0;  // 0 exactly when every g_i is finite (as all_finite)
    for (int i = 0; i < n; ++i) {
      perm[i] = i;
      x0[i] = -g[i];
      g_bad += g[i] * 0.0;
    }
    if (g_bad != 0.0) return Status::InvalidInput;
  } else if (!all_finite(H) || !all_finite(g)) {
    return Status::InvalidInput;
  }
  if (neq > 0 && !all_finite(b_eq)) return Status::InvalidInput;
  // A_eq and C are checked with their row norms below, l and u in the classification loop.

  const double tol = settings_.feasibility_tolerance;
  const int max_it =
      settings_.max_iterations > 0 ? settings_.max_iterations : 3 * (n + neq + 2 * nin) + 10;

  // ---- row norms, scaled bounds and classification ---------------------------------------------
  // Rows are scaled to unit norm: violations are measured in distance units and the internal
  // normals are unit vectors. inv_norm_ is 0 for all-zero rows.
  // With H = I the unconstrained optimum x0 = -g is known before any factorization, so C x0 (the
  // first violation scan's values) is summed in the same pass over C as the squared row norms: the
  // same products in the same order as the scan (cx = x0_0 c_0, then += x0_k c_k), scaled by 1/‖c_j‖
  // in the row loop below.
  double* norms = row_norm_.data();
  double* cx = cx_.data();
  const bool cx_from_norms = identity_hessian && n > 0 && nin > 0;
  auto sum_squares = [n](const auto& M, double* acc, int rows) noexcept {  // acc = Σ_k M(:, k)²
    if (n == 0) {
      for (int i = 0; i < rows; ++i) acc[i] = 0.0;
      return;
    }
    const double* c0 = M.col(0).data();
    for (int i = 0; i < rows; ++i) acc[i] = c0[i] * c0[i];
    for (int k = 1; k < n; ++k) add_squares(M.col(k).data(), acc, rows);
  };
  if (neq > 0) sum_squares(A_eq, norms, neq);
  if (cx_from_norms) {
    squares_and_products(C.data(), C.outerStride(), x_.data(), n, nin, norms + neq, cx);
  } else if (nin > 0) {
    sum_squares(C, norms + neq, nin);
  }
  // A norm in [kSafeNormLow, kSafeNormHigh] comes from finite entries only. Outside it (an inf or
  // NaN entry, or a sum that overflowed for entries above ~1e154 or underflowed below ~1e-162, which
  // would turn the row into a zero or ignored row) the row's entries are checked for finiteness and
  // its norm is computed again with scaling by the largest entry (exact in the result's precision).
  // Rows whose norm is below the smallest normal double cannot be scaled to unit norm: InvalidInput.
  // Returns the norm, or -1 for InvalidInput.
  auto checked_norm = [n](const auto& M, int row, double sum) noexcept {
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
  };
  bool infeasible = false;  // reported only after all of l and u have been validated
  for (int i = 0; i < neq; ++i) {
    const double v = checked_norm(A_eq, i, norms[i]);
    if (v < 0.0) return Status::InvalidInput;
    norms[i] = v;
    inv_norm_[i] = v > 0.0 ? 1.0 / v : 0.0;
    if (v == 0.0 && std::abs(b_eq[i]) > tol) infeasible = true;  // 0 = b with b != 0
  }
  int num_equality_rows = 0;  // rows of C with l = u (nonzero rows: kEquality)
  int num_equal_bounds = 0;   // rows of C with l = u, zero rows included (reported active)
  double cx_bad = 0.0;        // (with cx_from_norms) 0 exactly when every entry of C x0 is finite
  // (With cx_from_norms) the first violation scan, done here: the most violated side at x0, in the
  // scan's order (rows ascending, lower side first, strictly worse replaces).
  double first_worst = -tol;
  int first_p = -1, first_side = 0;
  // Raw pointers: stores through double* could alias the vectors' own data pointers, which the
  // compiler would otherwise reload from the object on every row.
  double* __restrict z_out = result.z_.data();
  int* __restrict active_out = result.active_.data();
  double* __restrict slack_out = result.dependent_slack_.data();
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
      nrm = checked_norm(C, j, c_norms[j]);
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
    inv_norms[j] = inv;  // (the norms of C's rows are not needed after this loop)
    if (cx_from_norms) {
      const double cxs = cx[j] * inv;
      cx[j] = cxs;
      cx_bad += cxs * 0.0;
      pick_worse_side(j, cxs - lo_s[j], hi_s[j] - cxs, first_worst, first_p, first_side);
    }
  }
  if (infeasible) return Status::Infeasible;
  if (n == 0) {
    // Every row is zero and has been checked above.
    for (int j = 0; j < nin; ++j)
      if (l[j] == u[j] && std::isfinite(l[j])) result.active_[j] = 1;
    result.num_active = 0;
    for (int j = 0; j < nin; ++j) result.num_active += result.active_[j] != 0;
    warm_count_ = 0;
    warm_n_ = n;
    warm_eq_ = neq;
    warm_in_ = nin;
    return Status::Solved;
  }

  // ---- Cholesky with diagonal pivoting: P^T sym(H) P = L L^T -----------------------------------
  // Only the symmetric part of H enters the objective, so sym(H) = (H + H^T)/2 is factorized.
  // Diagonal pivoting makes the pivot test reliable: without it, the last pivot of a singular
  // matrix such as J^T J (J 6x7) can be as large as 1e-8 * max diag after rounding; with it, the
  // pivots of a rank-r matrix fall to roundoff level (~1e-15 relative) after r steps.
  // Everything after the factorization works in the permuted coordinates x~ = P^T x (x_ holds x~,
  // normals are assembled with columns in pivot order); x = P x~ is restored in the output.
  // Fast path: H = I exactly (the range-space filter with W = I). The factorization below would give
  // P = I, L = I, J = I and x~0 = -g exactly (every pivot is 1, every off-diagonal product 0), so it is
  // skipped. J then stays orthogonal, and the active-set updates keep only J1 (compute_steps,
  // add_to_active): O(n q) per step instead of rotating all n columns of J.
  if (!identity_hessian) {  // (H = I: perm_ and x_ = -g were set with the value checks)
    double max_diag = 0.0;
    for (int i = 0; i < n; ++i) {
      perm_[i] = i;
      r_[i] = H(i, i);  // running Schur-complement diagonal
      max_diag = std::max(max_diag, H(i, i));
    }
    if (!(max_diag > 0.0)) return Status::NotPositiveDefinite;
    double pivot_min = settings_.pd_tolerance * max_diag;
    if (pivot_floor_ > 0.0) pivot_min = std::min(pivot_min, pivot_floor_);  // caller knows H ⪰ 2 floor I
    auto inv_diag = step_.head(n);  // 1 / L(j, j); step_ is free until the active-set phase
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
    // J = L^-T (upper triangular), by rows from the bottom: row i needs rows i+1.. only, and the
    // entries of one row are independent dot products (no division chains).
    for (int i = n - 1; i >= 0; --i) {
      const double inv = inv_diag[i];
      J_(i, i) = inv;
      for (int j = i + 1; j < n; ++j) {
        J_(j, i) = 0.0;
        J_(i, j) = -inv * L_.col(i).segment(i + 1, j - i).dot(J_.col(j).segment(i + 1, j - i));
      }
    }
    // x~0 = -H~^-1 g~ = -J (J^T g~), with g~ = P^T g.
    for (int k = 0; k < n; ++k) normal_[k] = g[perm_[k]];
    x_.head(n).setZero();
    for (int j = 0; j < n; ++j) {
      const double dj = J_.col(j).head(j + 1).dot(normal_.head(j + 1));
      x_.head(j + 1) -= dj * J_.col(j).head(j + 1);
    }
  }
  active_count_ = 0;
  int iterations = 0;
  // H⁻¹g beyond the double range (e.g. H = 1e-300, g = 1e10): no representable answer. (H = I: x = -g.)
  if (!identity_hessian && !all_finite(x_.data(), n)) return Status::NumericalError;

  // ---- equalities: always added first, never dropped ------------------------------------------
  const int num_eq_total = neq > 0 || num_equality_rows > 0 ? neq + nin : 0;
  for (int id = 0; id < num_eq_total; ++id) {
    double bnd;
    if (id < neq) {
      if (row_norm_[id] == 0.0) continue;
      const double inv = inv_norm_[id];
      for (int k = 0; k < n; ++k) normal_[k] = A_eq(id, perm_[k]) * inv;
      bnd = b_eq[id] * inv;
    } else {
      const int j = id - neq;
      if (row_kind_[j] != kEquality) continue;
      const double inv = inv_norm_[id];
      for (int k = 0; k < n; ++k) normal_[k] = C(j, perm_[k]) * inv;
      bnd = l[j] * inv;
    }
    const double s = dot(normal_.data(), x_.data(), n) - bnd;
    bool dependent;
    const double d2 = compute_steps(n, dependent);
    if (dependent) {
      // n+ = N r lies in the span of the active equality normals: consistent (skip) or
      // contradictory. Nearly parallel rows give large r and residuals at the rounding level of
      // that combination, which must not count as a contradiction.
      if (std::abs(s) > dependent_residual_bound(n, bnd)) {
        result.iterations = iterations;
        return Status::Infeasible;
      }
      continue;
    }
    if (iterations >= max_it) {
      result.iterations = iterations;
      return Status::MaxIterations;
    }
    const double t = -s / d2;
    const int q = active_count_;
    axpy(t, step_.data(), x_.data(), n);
    for (int k = 0; k < q; ++k) mult_[k] -= t * r_[k];
    add_to_active(n, id, +1, bnd, t, d2);
    if (id >= neq) row_active_[id - neq] = +1;
    ++iterations;
  }

  int num_skipped = 0;  // sides marked kSkipped in row_active_
  // Equality rows (A_eq and l = u rows of C): +1 if one misses its bound by more than
  // kEqualityResidualFactor tolerances plus the rounding of its evaluation, -1 if a bound b/‖a‖ is
  // beyond the double range, else 0.
  auto check_equalities = [&]() noexcept {
    for (int id = 0; id < neq + nin; ++id) {
      const bool eq_row = id < neq;
      if (eq_row ? row_norm_[id] == 0.0 : row_kind_[id - neq] != kEquality) continue;
      const double inv = inv_norm_[id];
      const double bnd = (eq_row ? b_eq[id] : l[id - neq]) * inv;
      if (!std::isfinite(bnd)) return -1;
      double value = 0.0, magnitude = std::abs(bnd);
      for (int k = 0; k < n; ++k) {
        const double e = (eq_row ? A_eq(id, perm_[k]) : C(id - neq, perm_[k])) * inv * x_[k];
        value += e;
        magnitude += std::abs(e);
      }
      if (std::abs(value - bnd) >
          kEqualityResidualFactor * tol + 1e3 * n * std::numeric_limits<double>::epsilon() * magnitude)
        return 1;
    }
    return 0;
  };
  // One refinement step on the active set: the least-H-norm correction that puts every active
  // constraint back on its bound, with the multipliers that keep stationarity. With res = b − Nᵀx and
  // N = H J1 R (from Jᵀ N = [R; 0]): Δx = J1 R⁻ᵀ res gives Nᵀ Δx = res, and H Δx = N R⁻¹ R⁻ᵀ res.
  // Steps taken while nearly parallel rows are active leave rounding in the directions they were
  // meant to keep fixed (an equality off by 2.8e-6 after three nearly parallel active rows, seen with
  // clang builds); the refined x is then scanned again like any other iterate.
  auto refine_active = [&]() noexcept {
    const int q = active_count_;
    double* w = d_.data();
    for (int k = 0; k < q; ++k) {
      const int id = active_id_[k];
      const double inv = active_side_[k] * inv_norm_[id];
      double v = 0.0;
      for (int c = 0; c < n; ++c) v += (id < neq ? A_eq(id, perm_[c]) : C(id - neq, perm_[c])) * inv * x_[c];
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
    if (num_skipped > 0) {  // x moved: sides skipped as dependent at the old x are scanned again
      for (int j = 0; j < nin; ++j)
        if (row_active_[j] == kSkipped) row_active_[j] = 0;
      num_skipped = 0;
    }
  };
  // True when an active constraint (equality, or inequality side) is off its bound, either way, by more
  // than the rounding of its evaluation (1e3 n eps Σ|terms|, the allowance of the final checks without
  // their tol). cx_ holds C x of this scan for every row of C, active ones included. A step from a far iterate (|x| = 1e7 onto x <= 0.3) or with H⁻¹ ill-conditioned leaves
  // rounding of eps |x_before| cond in the rows it makes or keeps active: outward on an inequality that
  // is a violation the final check refuses, inward an x off the optimum by as much (complementarity
  // lost), on an equality an error the equality check accepts up to 100 tol. Measured against rounding
  // rather than tol, because tol is absolute: bounds of 1e-8 (a filter whose request is 1e8 times its
  // rate limits, scaled by the request) would otherwise be held only to 1 %. This only asks for a
  // refinement (at most kMaxRefinements); what is refused after the last one is decided as before.
  auto active_rows_off = [&]() noexcept {
    constexpr double eps = std::numeric_limits<double>::epsilon();
    for (int k = 0; k < active_count_; ++k) {
      const int id = active_id_[k];
      // A row of C at its bound to rounding in this scan's C x (cx_, all rows) needs no second
      // evaluation: Σ|terms| ≥ |value| ≈ |bound|.
      if (id >= neq && std::abs(active_side_[k] * cx_[id - neq] - active_bound_[k]) <=
                           1e3 * n * eps * std::abs(active_bound_[k]))
        continue;
      const double inv = active_side_[k] * inv_norm_[id];
      double value = 0.0, magnitude = 0.0;
      for (int c = 0; c < n; ++c) {
        const double e = (id < neq ? A_eq(id, perm_[c]) : C(id - neq, perm_[c])) * inv * x_[c];
        value += e;
        magnitude += std::abs(e);
      }
      if (std::abs(value - active_bound_[k]) > 1e3 * n * eps * magnitude) return true;
    }
    return false;
  };
  constexpr int kMaxRefinements = 4;
  int refinements = 0;
  bool equalities_checked = false;

  // ---- inequalities: add the most violated side, dropping blocking constraints ------------------
  const bool use_warm = settings_.warm_start && warm_count_ > 0 && warm_n_ == n && warm_eq_ == neq && warm_in_ == nin;
  // C x0 from the row-norm pass (H = I) is the first scan's, unless an equality step moved x.
  bool cx_current = cx_from_norms && iterations == 0;
  for (;;) {
    // C x per unit-normalised row. Rows of huge entries (up to ~1e308, scaled by their largest entry
    // at setup) times a large x overflow in C x itself; a NaN or inf there would never look violated
    // (found by fuzz_qp: rows of 1.8e300, x ~ 4e8, Solved with violations of 5e7). Those rows are
    // evaluated again, already scaled; one whose value is still not finite is NumericalError.
    bool cx_finite = true, first_scan = false;
    if (cx_current) {
      cx_current = false;
      cx_finite = cx_bad == 0.0;
      first_scan = cx_finite;  // the row loop's scan holds (no row was evaluated again)
    } else if (nin > 0) {  // (without rows, C may have any number of columns; nothing is then scanned)
      cx_finite = scaled_products(C.data(), C.outerStride(), perm_.data(), x_.data(), n, nin, inv_norm_.data() + neq, cx);
    }
    for (int j = 0; !cx_finite && j < nin; ++j) {
      if (std::isfinite(cx_[j])) continue;
      const double inv = inv_norm_[neq + j];
      double v = 0.0;
      for (int k = 0; k < n; ++k) v += (C(j, perm_[k]) * inv) * x_[k];
      if (!std::isfinite(v)) {  // x beyond the double range, or a row value that is
        result.iterations = iterations;
        return Status::NumericalError;
      }
      cx_[j] = v;
    }
    int p = -1, p_side = 0;
    double worst = -tol;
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
      p = first_p;
      p_side = first_side;
    } else if (p < 0) {
      for (int j = 0; j < nin; ++j) {
        if (row_active_[j] != 0) continue;
        // (+inf for l = -inf, u = +inf, or a row that is not scanned)
        pick_worse_side(j, cx_[j] - lo_scaled_[j], hi_scaled_[j] - cx_[j], worst, p, p_side);
      }
    }
    if (p < 0) {  // primal feasible: optimal once the equality rows hold (else refined, scanned again)
      const int state = neq > 0 || num_equality_rows > 0 ? check_equalities() : 0;
      if ((state == 1 || (state == 0 && active_rows_off())) && refinements < kMaxRefinements) {
        refine_active();
        ++refinements;
        continue;
      }
      if (state == -1) {
        result.iterations = iterations;
        return Status::NumericalError;
      }
      equalities_checked = state == 0;
      break;
    }

    const double inv = p_side * inv_norm_[neq + p];
    {
      const double* __restrict cp = C.data() + p;
      const std::ptrdiff_t cs = C.outerStride();
      const int* __restrict perm = perm_.data();
      double* __restrict nv = normal_.data();
      if (identity_hessian) {  // P = I
        for (int k = 0; k < n; ++k, cp += cs) nv[k] = *cp * inv;
      } else {
        for (int k = 0; k < n; ++k) nv[k] = cp[perm[k] * cs] * inv;
      }
    }
    const double bnd = p_side > 0 ? lo_scaled_[p] : -hi_scaled_[p];
    double u_plus = 0.0;
    for (;;) {
      if (iterations >= max_it) {
        result.iterations = iterations;
        return Status::MaxIterations;
      }
      const double s = dot(normal_.data(), x_.data(), n) - bnd;
      bool dependent;
      const double d2 = compute_steps(n, dependent);
      const int q = active_count_;
      // Partial (dual) step length: the first active inequality multiplier to reach zero.
      double r_max = 0.0;
      for (int k = 0; k < q; ++k) r_max = std::max(r_max, std::abs(r_[k]));
      const double r_tol = kDualStepTol * r_max;
      double t1 = kInf;
      int k_drop = -1;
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
      // Full (primal) step length: makes the new constraint active.
      const double t2 = dependent ? kInf : -s / d2;
      if (k_drop < 0 && dependent) {
        // n+ = N r with r <= 0 on every active inequality: for all feasible x, n+^T x <= the value
        // it has now, so the violation s proves infeasibility -- unless s is within the rounding
        // error of evaluating that combination (nearly parallel active rows give large r). Such a
        // side is skipped until the active set next loses a constraint (while the rows spanning n+
        // stay active, steps keep n+^T x constant). A skip is possible only before any dual step
        // for n+ (u_plus = 0); afterwards the multipliers already carry n+.
        const double skip_bound = dependent_residual_bound(n, bnd);
        // A violation beyond half the cap that a skipped side is held to at the end is first checked
        // against a refined x: drift of the active rows along n+ (rounding of steps taken with nearly
        // parallel rows active) shows up here as violation.
        if (u_plus == 0.0 && -s <= skip_bound && -s > 0.5 * kSkippedSideCap * (1.0 + std::abs(bnd)) &&
            refinements < kMaxRefinements) {
          refine_active();
          ++refinements;
          continue;
        }
        if (u_plus == 0.0 && -s <= skip_bound) {
          row_active_[p] = kSkipped;
          skip_slack_[p] = skip_bound;
          ++num_skipped;
          break;
        }
        result.iterations = iterations;
        return Status::Infeasible;
      }
      if (k_drop < 0 && !(t2 <= t1)) {
        // No blocking constraint (t1 = inf) and no full step: t2 is NaN because the violation s is
        // (an earlier step took x beyond the double range). Without this the partial step below
        // would drop active entry -1 (found by fuzz_qp: a heap read before active_id_).
        result.iterations = iterations;
        return Status::NumericalError;
      }
      if (t2 <= t1) {
        axpy(t2, step_.data(), x_.data(), n);
        for (int k = 0; k < q; ++k) mult_[k] -= t2 * r_[k];
        add_to_active(n, neq + p, p_side, bnd, u_plus + t2, d2);
        row_active_[p] = p_side;
        ++iterations;
        break;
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
      ++iterations;
      if (num_skipped > 0) {  // the rows that made skipped sides dependent may be gone: rescan them
        for (int j = 0; j < nin; ++j)
          if (row_active_[j] == kSkipped) row_active_[j] = 0;
        num_skipped = 0;
      }
    }
  }

  // ---- output --------------------------------------------------------------------------------
  result.iterations = iterations;
  // (Without a step x is x0, already checked; without an active constraint there is no multiplier.)
  if ((iterations > 0 && !all_finite_small(x_.data(), n)) ||
      (active_count_ > 0 && !all_finite_small(mult_.data(), active_count_)))
    return Status::NumericalError;
  // Equalities are added first and never rescanned: a later step can only keep them in exact
  // arithmetic, but the step that made one active can lose it to cancellation when the unconstrained
  // minimum is far away (H = 4e-16, g = -4, x = 1e16 - 4 * 2.5e15 = 0 instead of 1 for the row x = 1),
  // and steps with nearly parallel active rows leave rounding in it. Each primal-feasible iterate
  // checked them (check_equalities) and refined the active set up to kMaxRefinements times; one that
  // still misses its bound is refused rather than returned as Solved. The bound leaves room for nearly
  // parallel equality rows, whose residuals carry their conditioning.
  if (!equalities_checked) return Status::NumericalError;
  // Active sides and sides skipped as dependent within rounding (see the scan) are not rescanned
  // either. An active side lost to the same cancellation (H = 1e-299, g = 2.1, row -3.8 x <= -4:
  // x = 0), or a skipped one whose "rounding" was in fact a violation (rows of norm 1e-304 against
  // 4, x = 1e304), is refused too. (Such sides are in the active set or counted in num_skipped.)
  // False when row j misses its side by more than the rounding of its evaluation.
  auto side_holds = [&](int j) noexcept {
    const double inv = inv_norm_[neq + j];
    double value = 0.0, magnitude = 0.0;
    for (int k = 0; k < n; ++k) {
      const double e = C(j, perm_[k]) * inv * x_[k];
      value += e;
      magnitude += std::abs(e);
    }
    // The skip-time bound carries the conditioning of nearly parallel rows, capped at kSkippedSideCap.
    const double slack = std::max(tol + 1e3 * n * std::numeric_limits<double>::epsilon() * magnitude,
                                  row_active_[j] == kSkipped
                                      ? std::min(2.0 * skip_slack_[j], kSkippedSideCap * (1.0 + magnitude))
                                      : 0.0);
    if (value < lo_scaled_[j] - slack || value > hi_scaled_[j] + slack) return false;
    if (row_active_[j] == kSkipped) result.dependent_slack_[j] = slack;
    return true;
  };
  if (num_skipped > 0) {  // active and skipped sides, by row
    for (int j = 0; j < nin; ++j)
      if (row_kind_[j] == kInequality && row_active_[j] != 0 && !side_holds(j)) return Status::NumericalError;
  } else {  // active sides only: the active set lists them
    for (int k = 0; k < active_count_; ++k) {
      const int j = active_id_[k] - neq;
      if (j >= 0 && row_kind_[j] == kInequality && !side_holds(j)) return Status::NumericalError;
    }
  }
  // x = P x~ (P = I with H = I), and the objective ½xᵀHx + gᵀx summed in the order of x.
  double* __restrict x_out = result.x_.data();
  double obj = 0.0;
  if (identity_hessian) {
    for (int k = 0; k < n; ++k) {
      const double xk = x_[k];
      x_out[k] = xk;
      obj += xk * (0.5 * xk + g[k]);
    }
  } else {
    for (int k = 0; k < n; ++k) x_out[perm_[k]] = x_[k];
    const auto xo = result.x_.head(n);
    for (int j = 0; j < n; ++j) obj += xo[j] * (0.5 * H.col(j).dot(xo) + g[j]);
  }
  const int q = active_count_;
  int warm = 0;
  for (int k = 0; k < q; ++k) {
    const int id = active_id_[k];
    const int side = active_side_[k];
    double m = mult_[k];
    if (id < neq) {
      result.y_eq_[id] = -m * inv_norm_[id];
      continue;
    }
    const int j = id - neq;
    if (row_kind_[j] == kInequality) {
      if (m < 0.0) m = 0.0;
      result.active_[j] = -side;  // side +1 = lower bound = reported -1
      warm_row_[warm] = j;
      warm_side_[warm] = side;
      ++warm;
    }
    result.z_[j] = -side * m * inv_norm_[id];
  }
  int num_active = warm;  // the active inequality rows; rows with l = u are reported active too
  if (num_equal_bounds > 0) {
    num_active = 0;
    for (int j = 0; j < nin; ++j) {
      if (l[j] == u[j]) result.active_[j] = result.z_[j] >= 0.0 ? 1 : -1;  // both sides active
      num_active += result.active_[j] != 0;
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

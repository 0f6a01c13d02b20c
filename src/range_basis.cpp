#include "rangeguard/range_basis.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>
#include <string>
#include <type_traits>
#include <utility>

#include "range_basis_workspace.hpp"
#include "simd/fixed_shapes.hpp"
#include "simd/kernels.hpp"

#if defined(__GNUC__) || defined(__clang__)
#define RANGEGUARD_NOINLINE __attribute__((noinline))
#else
#define RANGEGUARD_NOINLINE
#endif

namespace rangeguard {

const char* to_string(Decomposition decomposition) noexcept {
  switch (decomposition) {
    case Decomposition::Svd: return "svd";
    case Decomposition::Qr: return "qr";
  }
  return "unknown";
}

Decomposition decomposition_from_string(const std::string& name) {
  if (name == "svd") return Decomposition::Svd;
  if (name == "qr") return Decomposition::Qr;
  throw std::invalid_argument("decomposition '" + name + "' is unknown; allowed: 'svd', 'qr'");
}

void RankSettings::validate() const {
  if (!(qr_sigma_floor >= 0.0))
    throw std::invalid_argument("RankSettings.qr_sigma_floor = " + std::to_string(qr_sigma_floor) +
                                " is invalid; allowed: a value >= 0 (+inf: always the SVD)");
  if (decomposition != Decomposition::Svd && decomposition != Decomposition::Qr)
    throw std::invalid_argument("RankSettings.decomposition = " + std::to_string(static_cast<int>(decomposition)) +
                                " is invalid; allowed: Decomposition::Svd (0) or Decomposition::Qr (1)");
  if (!(relative_tolerance >= 0.0 && relative_tolerance < 1.0))
    throw std::invalid_argument("RankSettings.relative_tolerance = " + std::to_string(relative_tolerance) +
                                " is invalid; allowed: 0 <= relative_tolerance < 1");
  if (!(absolute_tolerance >= 0.0 && std::isfinite(absolute_tolerance)))
    throw std::invalid_argument("RankSettings.absolute_tolerance = " + std::to_string(absolute_tolerance) +
                                " is invalid; allowed: a finite value >= 0");
}

RangeBasis::RangeBasis(int task_dim, int joint_dim, RankSettings settings)
    : m_(task_dim), n_(joint_dim), settings_(settings), ws_(std::make_unique<Workspace>()) {
  if (task_dim < 1 || joint_dim < 1)
    throw std::invalid_argument("RangeBasis: task_dim and joint_dim must be >= 1 (got " + std::to_string(task_dim) +
                                " x " + std::to_string(joint_dim) + ")");
  settings_.validate();
  const bool tall = m_ > n_;
  const int k = tall ? n_ : m_;  // columns of the matrix being orthogonalized
  // W = [A; Acc] per column: A is m x n (tall) or n x m, Acc the k x k accumulated rotations.
  ws_->W.setZero((tall ? m_ : n_) + k, k);
  ws_->W.bottomRows(k).setIdentity();
  ws_->Wsorted.setZero(ws_->W.rows(), k);
  ws_->AccWork.setZero(k, k);
  ws_->AccWork2.setZero(k, k);
  ws_->U.setIdentity(m_, m_);
  ws_->Uprev.setZero(m_, m_);  // U = I counts as completed (rank 0): the first completion starts from I
  ws_->VSinv.setZero(n_, std::min(m_, n_));
  ws_->pinv.setZero(n_, m_);
  ws_->sigma.setZero(std::min(m_, n_));
  ws_->QR.setZero(std::max(m_, n_), std::min(m_, n_));
  ws_->Vqr.setZero(std::max(m_, n_), std::min(m_, n_));
  ws_->tau.setZero(std::min(m_, n_));
  ws_->Rwork.setZero(std::min(m_, n_), std::min(m_, n_));
  ws_->sv_norms.setZero(std::min(m_, n_));
  ws_->norms.setZero(k);
  ws_->order.setZero(k);
  ws_->c.setZero(m_);
}

RangeBasis::RangeBasis(const RangeBasis& other) = default;
RangeBasis::RangeBasis(RangeBasis&& other) noexcept = default;
RangeBasis& RangeBasis::operator=(const RangeBasis& other) { return detail::assign_copy(*this, other); }
RangeBasis& RangeBasis::operator=(RangeBasis&& other) noexcept = default;
RangeBasis::~RangeBasis() = default;

Eigen::Block<const Eigen::MatrixXd, Eigen::Dynamic, Eigen::Dynamic, true> RangeBasis::range() const noexcept {
  form_range();
  return static_cast<const Eigen::MatrixXd&>(ws_->U).leftCols(rank_);
}

Eigen::Block<const Eigen::MatrixXd, Eigen::Dynamic, Eigen::Dynamic, true> RangeBasis::range_to_joint() const noexcept {
  return static_cast<const Eigen::MatrixXd&>(ws_->VSinv).leftCols(rank_);
}

bool RangeBasis::range_is_implicit() const noexcept { return !ws_->range_state.valid(); }

void RangeBasis::reset_warm_start() noexcept {
  ws_->W.bottomRows(ws_->W.cols()).setIdentity();
  ws_->calls_since_reorthonormalization = 0;
  ws_->warm = false;
}

// Rank 0, U = I (complete), J† = 0, no warm start: the state after a failed compute().
void RangeBasis::clear_decomposition() noexcept {
  rank_ = 0;
  reset_warm_start();
  ws_->U.setIdentity();
  ws_->complement_state.set(true);
  ws_->range_state.set(true);
  ws_->VSinv.setZero();
  ws_->pinv.setZero();
  ws_->pinv_state.set(true);
  qr_ = false;
  ws_->sigma_state.set(true);
  sigma_lower_ = sigma_upper_ = 0.0;
}

namespace {

// One-sided (Hestenes) Jacobi on the stacked work matrix W (tot rows, k columns, column-major): the
// top len rows of each column are a column of A, the bottom tot − len rows the same column of the
// accumulator Acc, so that one plane rotation updates both with one loop over a contiguous column.
// Rotations are applied until all columns of A are mutually orthogonal to working precision,
// |a_iᵀa_j| ≤ 4ε ‖a_i‖‖a_j‖. Returns the number of sweeps that rotated.

//
// kLen, kTot > 0 fix the sizes at compile time (the common shapes, whose loops the compiler then
// unrolls); 0 takes them from len, tot. Every variant (fixed or run-time sizes, SSE2 or scalar) performs
// the same floating-point operations in the same order, so the results are identical.
template <int kLen, int kTot>
int jacobi_kernel(double* W, int k, int len_rt, int tot_rt, double* norms) noexcept {
  const int len = kLen > 0 ? kLen : len_rt;
  const int tot = kTot > 0 ? kTot : tot_rt;
  constexpr double kTol = 4.0 * std::numeric_limits<double>::epsilon();
  constexpr int kMaxSweeps = 60;
  auto col = [&](int c) { return W + static_cast<std::ptrdiff_t>(c) * tot; };
  auto col_sq = [&](int c) {
    const double* a = col(c);
    double s = 0.0;
    for (int r = 0; r < len; ++r) s += a[r] * a[r];
    return s;
  };
  double dmax = 0.0;
  for (int c = 0; c < k; ++c) dmax = std::max(dmax, col_sq(c));
  // Columns below this squared norm are numerically zero (σ ≤ 1e-15 σ_max); they are not rotated.
  const double negligible = dmax * 1e-30;
  int sweep = 0;
  for (; sweep < kMaxSweeps; ++sweep) {
    // Exact squared norms at the start of each sweep; within a sweep they are updated analytically,
    // except for columns much shorter than their partner, whose update would cancel: those are
    // recomputed (this is what drives the columns of a rank-deficient J to exact zeros).
    for (int c = 0; c < k; ++c) norms[c] = col_sq(c);
    bool rotated = false;
    for (int i = 0; i < k - 1; ++i) {
      for (int j = i + 1; j < k; ++j) {
        double a = norms[i], b = norms[j];
        if (a <= negligible || b <= negligible) continue;
        double* __restrict ai = col(i);
        double* __restrict aj = col(j);
        if (std::min(a, b) < 1e-8 * std::max(a, b)) {
          a = norms[i] = col_sq(i);
          b = norms[j] = col_sq(j);
          if (a <= negligible || b <= negligible) continue;
        }
        // Two partial sums (even and odd rows) shorten the dependency chain of the dot product.
        const double g = simd::dot_even_odd<kLen>(ai, aj, len);
        if (g * g <= kTol * kTol * (a * b)) continue;
        rotated = true;
        // Rotation angle: t = tan θ solves t² + 2ζt − 1 = 0 with ζ = (b − a)/(2g). Near convergence
        // (|g| ≪ |b − a|) t = g/(b − a) and c = 1 to working precision, which saves the square roots.
        double t, c;
        const double diff = b - a;
        if (std::abs(g) < 1e-8 * std::abs(diff)) {
          t = g / diff;
          c = 1.0;
        } else {
          const double zeta = diff / (2.0 * g);
          t = (zeta >= 0.0 ? 1.0 : -1.0) / (std::abs(zeta) + std::sqrt(1.0 + zeta * zeta));
          c = 1.0 / std::sqrt(1.0 + t * t);
        }
        const double s = c * t;
        // The column of A and the column of Acc below it (element by element: vectorizing changes nothing).
        simd::rotate<kTot>(ai, aj, c, s, tot);
        norms[i] = a - t * g;
        norms[j] = b + t * g;
      }
    }
    if (!rotated) break;
  }
  return sweep;
}

// The top len rows of W's k columns from J and the accumulator below them: tall J (m > n), a = J acc
// (column c of J V); wide or square J, a_i = J(:, i)ᵀ acc (column c of Jᵀ U). kRows > 0 fixes the row
// count of J at compile time (the loops over it unroll and the tall sums stay in registers); every
// variant adds the same products in the same order (t = 0, 1, ...), so the results are identical.
template <int kRows>
void form_work_matrix(const double* J, std::ptrdiff_t ld, int rows_rt, int cols, bool tall, double* W, int k,
                      int tot) noexcept {
  const int rows = kRows > 0 ? kRows : rows_rt;
  for (int c = 0; c < k; ++c) {
    double* a = W + static_cast<std::ptrdiff_t>(c) * tot;
    const double* acc = a + (tall ? rows : cols);
    if (tall) {
      // a = J acc (no overlap: acc is the lower part of the column, a its upper part)
      simd::matvec_columns<kRows>(J, ld, rows, cols, acc, a);
    } else {
      // a_i = J(:, i)ᵀ acc, columns i, i + 1 of J side by side, each summed in the order t = 0, 1, …
      simd::matvec_transposed(J, ld, rows, cols, acc, a);
    }
  }
}

}  // namespace

int RangeBasis::jacobi_sweeps() noexcept {
  const int k = static_cast<int>(ws_->W.cols()), tot = static_cast<int>(ws_->W.rows()), len = tot - k;
  double *W = ws_->W.data(), *nrm = ws_->norms.data();
  // Fixed-size kernels for the shapes of simd::DecompositionShapes (A is len x k = max x min of J's
  // sizes), the run-time-sized one otherwise.
  return simd::dispatch(simd::DecompositionShapes{}, len, k, [&](auto kl, auto kk) {
    constexpr int kLen = decltype(kl)::value, kK = decltype(kk)::value;
    return jacobi_kernel<kLen, kLen + kK>(W, k, len, tot, nrm);
  });
}

// Orthonormal basis of range(U_r)^⊥ into U columns r..m−1 (tall J, where the Jacobi iteration
// gives only U_r). Candidates: first the previous call's complement columns (nearly right when
// warm starting), then the unit vector with the largest component outside the columns found so
// far (that component is at least √((m − filled)/m) ≥ 1/√m). Each candidate is orthogonalized
// twice (modified Gram–Schmidt, two passes) against the columns already in U.
void RangeBasis::complete_basis(int r, int r_prev) const noexcept {
  const int m = m_;
  int filled = r;
  // Small fixed loops: at these sizes Eigen's general matrix-vector kernels cost more than the work.
  const double* U = ws_->U.data();
  double* c = ws_->c.data();
  auto accept = [&](double min_norm) {
    for (int pass = 0; pass < 2; ++pass) {
      for (int j = 0; j < filled; ++j) {
        const double* uj = U + static_cast<std::ptrdiff_t>(j) * m;
        double p = 0.0;
        for (int i = 0; i < m; ++i) p += uj[i] * c[i];
        for (int i = 0; i < m; ++i) c[i] -= p * uj[i];
      }
    }
    const double norm = ws_->c.norm();
    if (norm <= min_norm) return;
    ws_->U.col(filled++) = ws_->c / norm;
  };
  for (int cand = r_prev; cand < m && filled < m; ++cand) {
    ws_->c = ws_->Uprev.col(cand);
    accept(0.5);
  }
  while (filled < m) {
    int best = 0;
    double best_outside = -1.0;
    for (int i = 0; i < m; ++i) {
      const double outside = 1.0 - ws_->U.row(i).head(filled).squaredNorm();
      if (outside > best_outside) {
        best_outside = outside;
        best = i;
      }
    }
    ws_->c.setZero();
    ws_->c(best) = 1.0;
    accept(0.0);
  }
}

// ---- QR path (Decomposition::Qr) ----
//
// Householder QR of A = J (m ≥ n) or A = Jᵀ (m < n), both scaled by input_scale: A = Q R with R
// p x p upper triangular, p = min(m, n). R has J's singular values (times the scale), so
// 1/‖R⁻¹‖_F ≤ σ_min ≤ √p/‖R⁻¹‖_F, and σ_max ≤ ‖J‖_F. When 1/‖R⁻¹‖_F > 2 max(absolute_tolerance,
// relative_tolerance ‖J‖_F), every singular value is above the SVD's threshold, with a factor 2 to
// spare for rounding, and the rank is p:
//   m ≥ n: range(J) = range(Q₁), U_r = Q₁ and V_r Σ_r⁻¹ → R⁻¹ (J R⁻¹ = Q₁), J† = R⁻¹ Q₁ᵀ;
//   m < n: range(J) = R^m, U_r = I and V_r Σ_r⁻¹ → J† = Q₁ R⁻ᵀ.
// Otherwise qr_decompose() returns false and compute() runs the SVD.
namespace {

// Up to this bound on κ(J), U_r = Q₁ is left implicit as J R⁻¹ (its products accurate to about
// κ(J) ε, i.e. 1e-13 here) and formed from the reflectors only on first use; above it, it is
// formed from the reflectors (orthonormal to rounding) by compute().
constexpr double kQrProductCondition = 1e3;

using simd::dot_pairs;
using simd::sub_scaled;

// Applies H_j ⋯ (j = from down to 0) to a column y of length rows: H_j y = y − τ_j (v_jᵀ y) v_j. The
// Householder vectors V (rows x p, column-major) are stored at full length, zero above entry j.
template <int kRows>
inline void apply_reflectors_backward(const double* V, const double* tau, int from, int rows_rt, double* y) noexcept {
  const int rows = kRows > 0 ? kRows : rows_rt;
  for (int j = from; j >= 0; --j) {
    const double* v = V + static_cast<std::ptrdiff_t>(j) * rows;
    sub_scaled<kRows>(y, tau[j] * dot_pairs<kRows>(v, y, rows), v, rows);
  }
}

// The value of a std::integral_constant, or -1 for a run-time int.
template <class T>
constexpr int compile_time_value() noexcept {
  if constexpr (std::is_same_v<T, int>) return -1;
  else return T::value;
}

// Column j of the Householder QR: the reflector H_j = I − τ v vᵀ, v = [0; 1; a_{j+1:}/(α − β)],
// maps the column to β e_j (β has the sign opposite to α, so α − β adds magnitudes and never
// cancels), then H_j is applied to the columns after j. JT is int, or std::integral_constant for a
// compile-time j. False for a zero column (rank deficient).
template <int kRows, int kP, class JT>
inline bool householder_column(JT jt, int rows_rt, int p_rt, double* A, double* V, double* tau) noexcept {
  const int rows = kRows > 0 ? kRows : rows_rt, p = kP > 0 ? kP : p_rt;
  const int j = jt;
  double* a = A + static_cast<std::ptrdiff_t>(j) * rows;
  double* v = V + static_cast<std::ptrdiff_t>(j) * rows;
  double below = 0.0;
  for (int i = j + 1; i < rows; ++i) below += a[i] * a[i];
  const double alpha = a[j];
  const double norm = std::sqrt(alpha * alpha + below);
  if (!(norm > 0.0)) return false;
  const double beta = alpha >= 0.0 ? -norm : norm;
  const double inv = 1.0 / (alpha - beta);
  for (int i = 0; i < j; ++i) v[i] = 0.0;
  v[j] = 1.0;
  for (int i = j + 1; i < rows; ++i) {
    v[i] = a[i] * inv;
    a[i] = 0.0;
  }
  tau[j] = (beta - alpha) / beta;
  a[j] = beta;
  // v is zero above entry j: H_j is applied to rows j0.. only, j0 = j rounded down to even, so that
  // the SSE2 lanes of the dot product still hold the even and the odd rows (the sums of the full
  // length, less the exact zero products).
  const int j0 = j & ~1;
  constexpr int kJ = compile_time_value<JT>();
  constexpr int kTail = kRows > 0 && kJ >= 0 ? kRows - (kJ & ~1) : 0;
  for (int c = j + 1; c < p; ++c) {
    double* b = A + static_cast<std::ptrdiff_t>(c) * rows + j0;
    sub_scaled<kTail>(b, tau[j] * dot_pairs<kTail>(v + j0, b, rows - j0), v + j0, rows - j0);
  }
  return true;
}

template <int kRows, int kP, int... Js>
inline bool householder_columns(std::integer_sequence<int, Js...>, int rows, int p, double* A, double* V,
                                double* tau) noexcept {
  return (householder_column<kRows, kP>(std::integral_constant<int, Js>{}, rows, p, A, V, tau) && ...);
}

// Column c of X = R⁻¹ (R in the upper triangle of A, rows x p): R x = e_c by column-oriented back
// substitution (x_k = x_k / R_kk, then x_{0:k} −= x_k R_{0:k,k}); the entries below the diagonal
// stay zero. The columns are formed in the order c = 0, 1, …, so the reciprocals 1/R_kk (k < c) are
// X's diagonal entries already written: one division per column instead of c + 1 (a division's
// latency is that of about four multiplications). Returns ‖x‖². CT is int, or
// std::integral_constant for a compile-time c.
template <int kRows, int kP, class CT>
inline double inverse_column(CT ct, int rows_rt, int p_rt, const double* A, double* X) noexcept {
  const int rows = kRows > 0 ? kRows : rows_rt, p = kP > 0 ? kP : p_rt;
  const int c = ct;
  double* x = X + static_cast<std::ptrdiff_t>(c) * p;
  for (int i = 0; i < p; ++i) x[i] = 0.0;
  x[c] = 1.0 / A[static_cast<std::ptrdiff_t>(c) * rows + c];
  sub_scaled<0>(x, x[c], A + static_cast<std::ptrdiff_t>(c) * rows, c);
  for (int k = c - 1; k >= 0; --k) {
    const double* rk = A + static_cast<std::ptrdiff_t>(k) * rows;
    x[k] *= X[static_cast<std::ptrdiff_t>(k) * p + k];
    sub_scaled<0>(x, x[k], rk, k);
  }
  return dot_pairs<kP>(x, x, p);
}

// ‖R⁻¹‖_F², the columns' squared norms added in the order c = 0, 1, …
template <int kRows, int kP, int... Cs>
inline double inverse_columns(std::integer_sequence<int, Cs...>, int rows, int p, const double* A, double* X) noexcept {
  double sum = 0.0;
  ((sum += inverse_column<kRows, kP>(std::integral_constant<int, Cs>{}, rows, p, A, X)), ...);
  return sum;
}

// Householder QR of the scaled A (copied from J, transposed when wide) into R (the upper triangle
// of A, zeros below), V and tau, then X = R⁻¹ (p x p, upper triangular). fro = ‖A‖_F², inv_fro =
// ‖X‖_F². Returns false for a zero pivot (rank deficient).
// Kept out of line (one function per shape, as the QR path's callers expect): inlined into the
// dispatch it costs about 2% more instructions per filter call.
template <int kRows, int kP>
RANGEGUARD_NOINLINE bool householder_qr(const double* J, std::ptrdiff_t ld, bool wide, double scale, int rows_rt, int p_rt, double* A,
                    double* V, double* tau, double* X, double& fro, double& inv_fro) noexcept {
  const int rows = kRows > 0 ? kRows : rows_rt, p = kP > 0 ? kP : p_rt;
  fro = 0.0;
  for (int c = 0; c < p; ++c) {
    double* a = A + static_cast<std::ptrdiff_t>(c) * rows;
    if (wide) {
      for (int i = 0; i < rows; ++i) a[i] = scale * J[static_cast<std::ptrdiff_t>(i) * ld + c];
    } else {
      simd::scale_into(a, scale, J + static_cast<std::ptrdiff_t>(c) * ld, rows);
    }
    fro += dot_pairs<kRows>(a, a, rows);
  }
  if constexpr (kRows > 0 && kP > 0) {
    // Every column's step at compile-time j: its loops have constant bounds.
    if (!householder_columns<kRows, kP>(std::make_integer_sequence<int, kP>{}, rows, p, A, V, tau)) return false;
  } else {
    for (int j = 0; j < p; ++j)
      if (!householder_column<kRows, kP>(j, rows, p, A, V, tau)) return false;
  }
  // X = R⁻¹ (p x p, upper triangular), each column at compile-time c where the sizes are.
  if constexpr (kRows > 0 && kP > 0) {
    inv_fro = inverse_columns<kRows, kP>(std::make_integer_sequence<int, kP>{}, rows, p, A, X);
  } else {
    inv_fro = 0.0;
    for (int c = 0; c < p; ++c) inv_fro += inverse_column<kRows, kP>(c, rows, p, A, X);
  }
  return true;
}

}  // namespace

bool RangeBasis::qr_decompose(const Eigen::Ref<const Eigen::MatrixXd>& J) noexcept {
  const double scale = ws_->input_scale;
  if (!std::isfinite(scale)) return false;  // J subnormal: the SVD path handles that scale
  const bool wide = m_ < n_;
  const int rows = wide ? n_ : m_, p = wide ? m_ : n_;
  // X = R⁻¹ of the scaled A: straight into VSinv (p x p) when m ≥ n, else into Rwork.
  double *A = ws_->QR.data(), *V = ws_->Vqr.data(), *tau = ws_->tau.data(), *X = wide ? ws_->Rwork.data() : ws_->VSinv.data();
  const double* Jd = J.data();
  const std::ptrdiff_t ld = J.outerStride();
  double fro = 0.0, inv_fro = 0.0;
  // The shapes of simd::DecompositionShapes at compile-time sizes (rows x p = max x min of J's sizes).
  const bool ok = simd::dispatch(simd::DecompositionShapes{}, rows, p, [&](auto kr, auto kp) {
    return householder_qr<decltype(kr)::value, decltype(kp)::value>(Jd, ld, wide, scale, rows, p, A, V, tau, X, fro,
                                                                      inv_fro);
  });
  if (!ok) return false;
  const double unscale = 1.0 / scale;  // exact (a power of two)
  const double upper = std::sqrt(fro) * unscale, lower = unscale / std::sqrt(inv_fro);
  const double threshold = std::max(settings_.absolute_tolerance, settings_.relative_tolerance * upper);
  if (!(lower > 2.0 * threshold) || !(lower >= settings_.qr_sigma_floor) || !std::isfinite(upper))
    return false;  // NaN-safe: not certified

  // Certified: rank p. Keep the last completed U for the SVD path's next completion (as compute() does).
  if (ws_->complement_state.valid() && !wide) {
    ws_->U.swap(ws_->Uprev);
    ws_->prev_rank = rank_;
  }
  rank_ = p;
  double* out = wide ? ws_->VSinv.data() : ws_->U.data();
  if (!wide) {
    // V_r Σ_r⁻¹ → R⁻¹ of the unscaled J: scale · X (X is VSinv already).
    if (scale != 1.0) ws_->VSinv *= scale;
    // U_r = Q₁ is formed on first use (range(), U(), pinv()): a caller that needs only products with
    // it has them as J R⁻¹ (range_is_implicit()), accurate to about κ(J) ε where κ(J) ≤ ‖J‖_F ‖R⁻¹‖_F
    // ≤ kQrProductCondition. Above that bound it is formed now.
    ws_->range_state.set(false);
    if (!(upper <= kQrProductCondition * lower)) form_range();
    ws_->complement_state.set(m_ == n_);
  } else {
    reflected_q1(out);
    ws_->U.setIdentity();
    // In place VSinv = scale · Q₁ Xᵀ: column c is Σ_{k ≥ c} X(c, k) q_k, which reads only the
    // columns k ≥ c, not yet overwritten.
    for (int c = 0; c < p; ++c) {
      double* oc = out + static_cast<std::ptrdiff_t>(c) * rows;
      const double xc = scale * X[static_cast<std::ptrdiff_t>(c) * p + c];
      for (int i = 0; i < rows; ++i) oc[i] *= xc;
      for (int k = c + 1; k < p; ++k)
        sub_scaled<0>(oc, -scale * X[static_cast<std::ptrdiff_t>(k) * p + c], out + static_cast<std::ptrdiff_t>(k) * rows, rows);
    }
    ws_->complement_state.set(true);
  }
  qr_ = true;
  sweeps_ = 0;
  sigma_lower_ = lower;
  sigma_upper_ = upper;
  ws_->sigma_state.set(false);
  ws_->pinv_state.set(false);
  return true;
}

// Q₁ = H_0 ⋯ H{p−1} [I; 0] after a QR-path compute(), column c into out (m ≥ n: U's first n
// columns; m < n: VSinv), rows = max(m, n), p = min(m, n).
void RangeBasis::reflected_q1(double* out) const noexcept {
  const int rows = std::max(m_, n_), p = std::min(m_, n_);
  const double *V = ws_->Vqr.data(), *tau = ws_->tau.data();
  for (int c = 0; c < p; ++c) {
    double* q = out + static_cast<std::ptrdiff_t>(c) * rows;
    std::fill(q, q + rows, 0.0);
    q[c] = 1.0;
    // H_j with j > c leaves e_c alone (v_j is zero above entry j).
    simd::dispatch(simd::ReflectorLengths{}, rows,
                   [&](auto kr) { apply_reflectors_backward<decltype(kr)::value>(V, tau, c, rows, q); });
  }
}

void RangeBasis::form_range() const noexcept {
  ws_->range_state.form_once([this] { reflected_q1(ws_->U.data()); });
}

// U columns n..m−1 after a tall QR-path compute(): Q₂ = H_0 ⋯ H{p−1} [0; I].
void RangeBasis::qr_complement() const noexcept {
  double* U = ws_->U.data();
  for (int c = n_; c < m_; ++c) {
    double* u = U + static_cast<std::ptrdiff_t>(c) * m_;
    std::fill(u, u + m_, 0.0);
    u[c] = 1.0;
    apply_reflectors_backward<0>(ws_->Vqr.data(), ws_->tau.data(), n_ - 1, m_, u);
  }
}

// The singular values after a QR-path compute(): one-sided Jacobi on a copy of R (cold, nothing
// accumulated), descending, unscaled.
void RangeBasis::qr_singular_values() const noexcept {
  const int p = static_cast<int>(ws_->sigma.size());
  ws_->Rwork = ws_->QR.topRows(p);  // R, zeros below its diagonal (no allocation: the sizes match)
  jacobi_kernel<0, 0>(ws_->Rwork.data(), p, p, p, ws_->sv_norms.data());
  for (int c = 0; c < p; ++c) ws_->sv_norms(c) = ws_->Rwork.col(c).norm();
  for (int a = 0; a < p; ++a) {
    int best = a;
    for (int b = a + 1; b < p; ++b)
      if (ws_->sv_norms(b) > ws_->sv_norms(best)) best = b;
    std::swap(ws_->sv_norms(a), ws_->sv_norms(best));
  }
  const double unscale = 1.0 / ws_->input_scale;
  for (int c = 0; c < p; ++c) ws_->sigma(c) = ws_->sv_norms(c) * unscale;
}

Status RangeBasis::compute(const Eigen::Ref<const Eigen::MatrixXd>& J) noexcept {
  // One pass over J for both input checks: finite entries and the largest magnitude.
  double amax = 0.0;
  if (J.rows() != m_ || J.cols() != n_ || !simd::scan_entries(J.data(), J.rows(), J.cols(), J.outerStride(), amax)) {
    clear_decomposition();
    ws_->sigma.setZero();
    return Status::InvalidInput;
  }
  return decompose(J, amax);
}

Status RangeBasis::compute_prescanned(const Eigen::Ref<const Eigen::MatrixXd>& J, double max_abs_entry) noexcept {
  if (J.rows() != m_ || J.cols() != n_) {
    clear_decomposition();
    ws_->sigma.setZero();
    return Status::InvalidInput;
  }
  return decompose(J, max_abs_entry);
}

Status RangeBasis::decompose(const Eigen::Ref<const Eigen::MatrixXd>& J, double amax) noexcept {
  ws_->range_state.set(true);  // U_r is formed by this call, except on the QR path (qr_decompose)
  // Scale by a power of two (exact) when the entries are far from 1: the Jacobi tests square products
  // of squared column norms, which overflow above column norms of ~1e77 and underflow below ~1e-77.
  {
    ws_->input_scale = 1.0;
    if (amax > 1e60 || (amax < 1e-60 && amax > 0.0)) {
      int e = 0;
      std::frexp(amax, &e);
      ws_->input_scale = std::ldexp(1.0, -e);  // amax * scale in [0.5, 1)
    }
  }
  // (A floor of +∞ can never be certified: then not even the QR is tried.)
  if (settings_.decomposition == Decomposition::Qr && std::isfinite(settings_.qr_sigma_floor) && qr_decompose(J))
    return Status::Solved;
  qr_ = false;
  ws_->sigma_state.set(true);
  const bool tall = m_ > n_;
  const int k = static_cast<int>(ws_->W.cols()), p = std::min(m_, n_);
  const int len = static_cast<int>(ws_->W.rows()) - k;  // rows of A
  auto Acc = ws_->W.bottomRows(k);
  if (!settings_.warm_start || !ws_->warm) Acc.setIdentity();
  if (ws_->warm && ++ws_->calls_since_reorthonormalization >= kReorthonormalizeEvery) {
    // Rotations keep Acc orthogonal only to rounding; one Newton–Schulz step Acc ← Acc (3I − AccᵀAcc)/2
    // removes the drift accumulated over many warm-started calls. (Coefficient-wise products: at
    // k ≤ 12 Eigen's blocked GEMM costs more than the arithmetic.)
    ws_->AccWork.noalias() = Acc.transpose().lazyProduct(Acc);
    ws_->AccWork *= -0.5;
    ws_->AccWork.diagonal().array() += 1.5;
    ws_->AccWork2.noalias() = Acc.lazyProduct(ws_->AccWork);
    Acc = ws_->AccWork2;
    ws_->calls_since_reorthonormalization = 0;
  }
  // Wide or square J: A = Jᵀ U (n x m), J = U Σ Vᵀ with U = Acc. Tall J: A = J V (m x n), J V = U_r Σ.
  // The power-of-two input scale is applied to A after the product, as before this code used plain
  // loops: applying it to Acc first would turn an infinite scale (J subnormal: 2^1051) into NaN in A,
  // and from there into the rotations and the warm start (found by fuzz_range_basis).
  {
    const int rows = static_cast<int>(J.rows()), cols = static_cast<int>(J.cols()), tot = static_cast<int>(ws_->W.rows());
    const double* Jd = J.data();
    const std::ptrdiff_t ld = J.outerStride();
    double* W = ws_->W.data();
    simd::dispatch(simd::WorkMatrixRows{}, rows,
                   [&](auto kr) { form_work_matrix<decltype(kr)::value>(Jd, ld, rows, cols, tall, W, k, tot); });
    if (ws_->input_scale != 1.0) ws_->W.topRows(len) *= ws_->input_scale;
  }
  sweeps_ = jacobi_sweeps();
  ws_->warm = settings_.warm_start;

  // Exact column norms, then order the columns by decreasing σ (selection sort, k is small).
  for (int c = 0; c < k; ++c) {
    ws_->norms(c) = ws_->W.col(c).head(len).norm();
    ws_->order(c) = c;
  }
  for (int a = 0; a < k; ++a) {
    int best = a;
    for (int b = a + 1; b < k; ++b)
      if (ws_->norms(ws_->order(b)) > ws_->norms(ws_->order(best))) best = b;
    std::swap(ws_->order(a), ws_->order(best));
  }
  // W sorted (its Acc is the warm start of the next call). A warm-started call usually keeps the
  // previous order, and then W already is.
  bool in_order = true;
  for (int c = 0; c < k; ++c) in_order = in_order && ws_->order(c) == c;
  if (!in_order) {
    for (int c = 0; c < k; ++c) ws_->Wsorted.col(c) = ws_->W.col(ws_->order(c));
    ws_->W.swap(ws_->Wsorted);  // O(1), no allocation
  }
  const double unscale = 1.0 / ws_->input_scale;  // exact (a power of two)
  for (int c = 0; c < p; ++c) ws_->sigma(c) = ws_->norms(ws_->order(c)) * unscale;
  if (p > 0 && !std::isfinite(ws_->sigma(0))) {  // σ_max beyond the double range (entries near DBL_MAX)
    clear_decomposition();  // the rotations may have met inf or NaN: never start the next call from them
    return Status::NumericalError;
  }

  const double smax = p > 0 ? ws_->sigma(0) : 0.0;
  const double threshold = std::max(settings_.absolute_tolerance, settings_.relative_tolerance * smax);
  const int r_prev = rank_;
  rank_ = 0;
  while (rank_ < p && ws_->sigma(rank_) > threshold) ++rank_;
  ws_->VSinv.setZero();
  const auto A = ws_->W.topRows(len);
  const auto AccSorted = ws_->W.bottomRows(k);
  if (tall) {
    // v_k = Acc_k, u_k = a_k / σ_k; the rest of U completes the basis, on first use (U(), nullspace()).
    // The completion starts from the complement of the last completed U: keep that one in Uprev.
    if (ws_->complement_state.valid()) {
      ws_->U.swap(ws_->Uprev);
      ws_->prev_rank = r_prev;
    }
    // Plain loops over the columns (element-wise quotients, as Eigen's): at these sizes the setup of
    // Eigen's dynamic-size block expressions costs more than the divisions.
    const int tot = static_cast<int>(ws_->W.rows());
    for (int c = 0; c < rank_; ++c) {
      const double s = ws_->sigma(c), scaled = ws_->norms(ws_->order(c));  // scaled = σ · input_scale
      const double* a = ws_->W.data() + static_cast<std::ptrdiff_t>(c) * tot;
      double* u = ws_->U.data() + static_cast<std::ptrdiff_t>(c) * m_;
      double* v = ws_->VSinv.data() + static_cast<std::ptrdiff_t>(c) * n_;
      for (int i = 0; i < len; ++i) u[i] = a[i] / scaled;
      for (int i = 0; i < k; ++i) v[i] = a[len + i] / s;
    }
    ws_->complement_state.set(false);
  } else {
    // U = Acc; v_k = a_k / σ_k, so V_r Σ_r⁻¹ has columns a_k / σ_k².
    ws_->U = AccSorted;
    for (int c = 0; c < rank_; ++c) {
      const double s = ws_->sigma(c), scaled = ws_->norms(ws_->order(c));  // v_k = a_k / scaled, V Σ⁻¹ col = v_k / σ_k
      ws_->VSinv.col(c) = (A.col(c) / scaled) / s;
    }
  }
  sigma_lower_ = p > 0 ? ws_->sigma(p - 1) : 0.0;
  sigma_upper_ = smax;
  // formed on first use: the range_space filter never needs it
  ws_->pinv_state.set(false);
  return Status::Solved;
}

const Eigen::MatrixXd& RangeBasis::U() const noexcept {
  form_range();
  ws_->complement_state.form_once([this] {
    if (qr_)
      qr_complement();
    else
      complete_basis(rank_, std::min(ws_->prev_rank, rank_));
  });
  return ws_->U;
}

const Eigen::MatrixXd& RangeBasis::pinv() const noexcept {
  form_range();
  ws_->pinv_state.form_once([this] { ws_->pinv.noalias() = ws_->VSinv.leftCols(rank_) * ws_->U.leftCols(rank_).transpose(); });
  return ws_->pinv;
}

const Eigen::VectorXd& RangeBasis::singular_values() const noexcept {
  ws_->sigma_state.form_once([this] { qr_singular_values(); });
  return ws_->sigma;
}

double RangeBasis::sigma_min() const {
  const Eigen::VectorXd& s = singular_values();
  return s.size() > 0 ? s(s.size() - 1) : 0.0;
}
double RangeBasis::sigma_max() const {
  const Eigen::VectorXd& s = singular_values();
  return s.size() > 0 ? s(0) : 0.0;
}
double RangeBasis::cond() const {
  const double smin = sigma_min();
  return smin > 0.0 ? sigma_max() / smin : std::numeric_limits<double>::infinity();
}

}  // namespace rangeguard

#include "rangeguard/range_basis.hpp"

#include <cmath>
#include <limits>
#include <stdexcept>
#include <string>

namespace rangeguard {

void RankSettings::validate() const {
  if (!(relative_tolerance >= 0.0 && relative_tolerance < 1.0))
    throw std::invalid_argument("RankSettings.relative_tolerance = " + std::to_string(relative_tolerance) +
                                " is invalid; allowed: 0 <= relative_tolerance < 1");
  if (!(absolute_tolerance >= 0.0 && std::isfinite(absolute_tolerance)))
    throw std::invalid_argument("RankSettings.absolute_tolerance = " + std::to_string(absolute_tolerance) +
                                " is invalid; allowed: a finite value >= 0");
}

RangeBasis::RangeBasis(int task_dim, int joint_dim, RankSettings settings)
    : m_(task_dim), n_(joint_dim), settings_(settings) {
  if (task_dim < 1 || joint_dim < 1)
    throw std::invalid_argument("RangeBasis: task_dim and joint_dim must be >= 1 (got " + std::to_string(task_dim) +
                                " x " + std::to_string(joint_dim) + ")");
  settings_.validate();
  B_.setZero(n_, m_);
  U_.setIdentity(m_, m_);
  Uwork_.setZero(m_, m_);
  Uwork2_.setZero(m_, m_);
  VSinv_.setZero(n_, std::min(m_, n_));
  pinv_.setZero(n_, m_);
  sigma_.setZero(std::min(m_, n_));
  norms_.setZero(m_);
  order_.setZero(m_);
}

void RangeBasis::reset_warm_start() noexcept {
  U_.setIdentity();
  calls_since_reorthonormalization_ = 0;
  warm_ = false;
}

// One-sided (Hestenes) Jacobi SVD. With B = Jᵀ U₀ (n x m) for an orthogonal U₀, plane rotations
// applied to the columns of B (and of U) until all columns are mutually orthogonal give
// B = Jᵀ U with column norms σ_k: then J = U Σ Vᵀ with v_k = b_k / σ_k, and U is the full m x m
// orthogonal factor (its columns with σ_k = 0 span null(Jᵀ)). U₀ is the previous call's U when
// warm starting (consecutive Jacobians of a control loop are close, so one or two sweeps suffice),
// else I. The convergence test |b_iᵀb_j| ≤ ε √(‖b_i‖²‖b_j‖²) is the same either way.
int RangeBasis::jacobi_sweeps() noexcept {
  constexpr double kTol = 4.0 * std::numeric_limits<double>::epsilon();
  constexpr int kMaxSweeps = 60;
  const int m = m_, n = n_;
  double* B = B_.data();
  double* U = U_.data();
  double dmax = 0.0;
  for (int k = 0; k < m; ++k) dmax = std::max(dmax, B_.col(k).squaredNorm());
  // Columns below this squared norm are numerically zero (σ ≤ 1e-15 σ_max); they are not rotated.
  const double negligible = dmax * 1e-30;
  int sweep = 0;
  for (; sweep < kMaxSweeps; ++sweep) {
    // Exact squared norms at the start of each sweep; within a sweep they are updated analytically,
    // except for columns much shorter than their partner, whose update would cancel: those are
    // recomputed (this is what drives the columns of a rank-deficient J to exact zeros).
    for (int k = 0; k < m; ++k) norms_(k) = B_.col(k).squaredNorm();
    bool rotated = false;
    for (int i = 0; i < m - 1; ++i) {
      for (int j = i + 1; j < m; ++j) {
        double a = norms_(i), b = norms_(j);
        if (a <= negligible || b <= negligible) continue;
        double* bi = B + static_cast<std::ptrdiff_t>(i) * n;
        double* bj = B + static_cast<std::ptrdiff_t>(j) * n;
        if (std::min(a, b) < 1e-8 * std::max(a, b)) {
          a = norms_(i) = B_.col(i).squaredNorm();
          b = norms_(j) = B_.col(j).squaredNorm();
          if (a <= negligible || b <= negligible) continue;
        }
        double g = 0.0;
        for (int r = 0; r < n; ++r) g += bi[r] * bj[r];
        if (std::abs(g) <= kTol * std::sqrt(a * b)) continue;
        rotated = true;
        const double zeta = (b - a) / (2.0 * g);
        const double t = (zeta >= 0.0 ? 1.0 : -1.0) / (std::abs(zeta) + std::sqrt(1.0 + zeta * zeta));
        const double c = 1.0 / std::sqrt(1.0 + t * t), s = c * t;
        for (int r = 0; r < n; ++r) {
          const double x = bi[r], y = bj[r];
          bi[r] = c * x - s * y;
          bj[r] = s * x + c * y;
        }
        double* ui = U + static_cast<std::ptrdiff_t>(i) * m;
        double* uj = U + static_cast<std::ptrdiff_t>(j) * m;
        for (int r = 0; r < m; ++r) {
          const double x = ui[r], y = uj[r];
          ui[r] = c * x - s * y;
          uj[r] = s * x + c * y;
        }
        norms_(i) = a - t * g;
        norms_(j) = b + t * g;
      }
    }
    if (!rotated) break;
  }
  return sweep;
}

Status RangeBasis::compute(const Eigen::Ref<const Eigen::MatrixXd>& J) noexcept {
  if (J.rows() != m_ || J.cols() != n_ || !J.allFinite()) {
    rank_ = 0;
    reset_warm_start();
    VSinv_.setZero();
    pinv_.setZero();
    sigma_.setZero();
    return Status::InvalidInput;
  }
  const int m = m_, p = std::min(m_, n_);
  if (!settings_.warm_start) U_.setIdentity();
  if (warm_ && ++calls_since_reorthonormalization_ >= kReorthonormalizeEvery) {
    // Rotations keep U orthogonal only to rounding; one Newton–Schulz step U ← U (3I − UᵀU) / 2
    // removes the drift accumulated over many warm-started calls.
    Uwork_.noalias() = U_.transpose() * U_;
    Uwork_ *= -0.5;
    Uwork_.diagonal().array() += 1.5;
    Uwork2_.noalias() = U_ * Uwork_;
    U_ = Uwork2_;
    calls_since_reorthonormalization_ = 0;
  }
  B_.noalias() = J.transpose() * U_;
  sweeps_ = jacobi_sweeps();
  warm_ = settings_.warm_start;

  // Exact column norms, then order the columns by decreasing σ (selection sort, m is small).
  for (int k = 0; k < m; ++k) {
    norms_(k) = B_.col(k).norm();
    order_(k) = k;
  }
  for (int a = 0; a < m; ++a) {
    int best = a;
    for (int b = a + 1; b < m; ++b)
      if (norms_(order_(b)) > norms_(order_(best))) best = b;
    std::swap(order_(a), order_(best));
  }
  for (int k = 0; k < m; ++k) Uwork_.col(k) = U_.col(order_(k));
  U_ = Uwork_;
  for (int k = 0; k < p; ++k) sigma_(k) = norms_(order_(k));

  const double smax = p > 0 ? sigma_(0) : 0.0;
  const double threshold = std::max(settings_.absolute_tolerance, settings_.relative_tolerance * smax);
  rank_ = 0;
  while (rank_ < p && sigma_(rank_) > threshold) ++rank_;
  // V_r Σ_r⁻¹ = b_k / σ_k²  (v_k = b_k / σ_k).
  VSinv_.setZero();
  for (int k = 0; k < rank_; ++k) {
    const double s = sigma_(k);
    VSinv_.col(k) = B_.col(order_(k)) / (s * s);
  }
  pinv_.noalias() = VSinv_.leftCols(rank_) * U_.leftCols(rank_).transpose();
  return Status::Solved;
}

double RangeBasis::sigma_min() const { return sigma_.size() > 0 ? sigma_(sigma_.size() - 1) : 0.0; }
double RangeBasis::sigma_max() const { return sigma_.size() > 0 ? sigma_(0) : 0.0; }
double RangeBasis::cond() const {
  const double smin = sigma_min();
  return smin > 0.0 ? sigma_max() / smin : std::numeric_limits<double>::infinity();
}

}  // namespace rangeguard

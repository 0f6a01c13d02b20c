#pragma once
/// \file range_basis.hpp
/// Range and left-nullspace bases of a Jacobian from its SVD (paper IV-A, eqs. 19-22).

#include <Eigen/Core>
#include <atomic>
#include <string>

#include "rangeguard/status.hpp"

namespace rangeguard {

/// How RangeBasis::compute() decomposes J (docs/range_basis.md).
enum class Decomposition : int {
  /// One-sided Jacobi SVD at every call: exact singular values, and U_r, V_r are singular vectors.
  Svd = 0,
  /// Householder QR of J (of Jᵀ when m < n) whenever it certifies full rank, the SVD otherwise
  /// (default). On the QR path U_r is an orthonormal basis of range(J) but not singular vectors,
  /// the singular values are formed on first use, and certified bounds on σ_min and σ_max come
  /// for free.
  Qr = 1,
};
const char* to_string(Decomposition decomposition) noexcept;
/// Parses "svd" or "qr"; throws std::invalid_argument otherwise.
Decomposition decomposition_from_string(const std::string& name);

/// Rank threshold: singular value σ_i counts as nonzero iff
///     σ_i > max(absolute_tolerance, relative_tolerance * σ_max).
struct RankSettings {
  double relative_tolerance = 1e-8;
  double absolute_tolerance = 1e-12;
  /// Start each decomposition from the previous call's U (Jacobians of a control loop change
  /// little between samples, so the Jacobi iteration then needs one or two sweeps instead of
  /// about seven). The result satisfies the same convergence test either way.
  bool warm_start = true;
  /// Qr (default) or Svd: see Decomposition. Both give the same rank, the same range(J) and the
  /// same J†, to rounding; Qr costs 30–60% fewer instructions per filter call (docs/range_basis.md).
  Decomposition decomposition = Decomposition::Qr;
  /// Decomposition::Qr only: the QR path also needs σ_min ≥ qr_sigma_floor certified (1/‖R⁻¹‖_F ≥ it),
  /// else the SVD runs. SafetyFilter raises it to its singularity settings' warning_sigma and, with
  /// damping, to damping_region (+∞ when damping acts in every direction), so that its warnings and
  /// damping see exact singular values whenever they could act. ≥ 0; +∞ = always the SVD.
  double qr_sigma_floor = 0.0;
  void validate() const;
};

/// SVD J = U Σ Vᵀ of an m x n Jacobian (one-sided Jacobi on Jᵀ for m ≤ n, on J for m > n; see
/// range_basis.cpp) and what the filters need from it:
/// rank r, U_r (range basis, m x r), N = U_0 (left-nullspace basis, m x (m - r)),
/// J† = V_r Σ_r⁻¹ U_rᵀ (n x m), σ_min, cond. With RankSettings::decomposition = Qr a certified
/// Householder QR replaces the SVD where it shows full rank (docs/range_basis.md): U_r is then an
/// orthonormal basis of range(J) but not singular vectors, and V_r Σ_r⁻¹ is R⁻¹ (m ≥ n) or J†
/// (m < n). Work memory is sized in the constructor; compute() does not allocate.
///
/// Magnitudes: J is scaled by a power of two (exact) before the Jacobi iteration when its largest entry
/// is outside [1e-60, 1e60], so any finite J decomposes correctly (e.g. 1e80·[[1,1],[1,1]] has rank 1).
///
/// Thread rule: compute() and reset_warm_start() write; every const member function only reads, and
/// any number of threads may call const members at the same time (pinv(), and U()/nullspace() for
/// m > n, form their caches once per compute(), guarded by an atomic: concurrent first calls wait for
/// one thread to form it). No const
/// member may run concurrently with compute().
class RangeBasis {
 public:
  RangeBasis(int task_dim, int joint_dim, RankSettings settings = {});

  /// Decomposes J (task_dim x joint_dim). InvalidInput on wrong size or non-finite entries, and
  /// NumericalError when σ_max is beyond the double range (entries near DBL_MAX); then rank() = 0,
  /// range() and range_to_joint() are empty, U() = I (nullspace() is all of R^m), J† = 0, and the next
  /// call starts cold.
  Status compute(const Eigen::Ref<const Eigen::MatrixXd>& J) noexcept;

  int task_dim() const { return m_; }
  int joint_dim() const { return n_; }
  int rank() const { return rank_; }
  /// Full orthogonal U (m x m) of the last decomposition: columns 0..r−1 are the left singular
  /// vectors of the nonzero singular values (after the QR path: Q₁, or I for m < n); columns
  /// r..m−1 are an orthonormal basis of null(Jᵀ) (for m > n not necessarily singular vectors of
  /// singular values below the threshold).
  /// For m > n the columns r..m−1 are formed on first use after each compute() (the range_space
  /// filter never needs them), starting from those of the last basis that was completed.
  const Eigen::MatrixXd& U() const noexcept;
  /// Range basis U_r (m x r).
  /// (After the QR path with m ≥ n formed on first use, without allocating; safe for concurrent readers.)
  Eigen::Block<const Eigen::MatrixXd, Eigen::Dynamic, Eigen::Dynamic, true> range() const {
    form_range();
    return static_cast<const Eigen::MatrixXd&>(U_).leftCols(rank_);
  }
  /// Left-nullspace basis N = U_0 (m x (m - r)); Nᵀu = 0 iff u ∈ range(J).
  Eigen::Block<const Eigen::MatrixXd, Eigen::Dynamic, Eigen::Dynamic, true> nullspace() const { return U().rightCols(m_ - rank_); }
  /// V_r Σ_r⁻¹ (n x r): maps range coordinates z (u = U_r z) to joint velocity, J† U_r z (after the
  /// QR path R⁻¹ for m ≥ n, J† for m < n: the same map from the basis range() to joint velocity).
  Eigen::Block<const Eigen::MatrixXd, Eigen::Dynamic, Eigen::Dynamic, true> range_to_joint() const { return VSinv_.leftCols(rank_); }
  /// Pseudoinverse J† = V_r Σ_r⁻¹ U_rᵀ (n x m).
  /// (Formed on first use after each compute(), without allocating; safe for concurrent readers.)
  const Eigen::MatrixXd& pinv() const noexcept;
  /// All min(m, n) singular values, descending. After a QR-path compute() they are formed on
  /// first use (a cold Jacobi SVD of the p x p factor R, without allocating; safe for concurrent
  /// readers).
  const Eigen::VectorXd& singular_values() const noexcept;
  /// Whether the last compute() took the QR path (Decomposition::Qr and full rank certified).
  bool used_qr() const { return qr_; }
  /// Whether range_to_joint() is upper triangular (zeros below its diagonal): after the QR path with
  /// m ≥ n, where it is R⁻¹. Products with it may skip those zeros.
  bool range_to_joint_upper_triangular() const { return qr_ && m_ >= n_; }
  /// Certified bounds, free after every compute(), with p = min(m, n): after the QR path,
  /// 1/‖R⁻¹‖_F ≤ σ_min ≤ √p / ‖R⁻¹‖_F and ‖J‖_F ≥ σ_max ≥ ‖J‖_F / √p (to rounding); after the SVD,
  /// σ_min and σ_max themselves.
  double sigma_min_lower_bound() const { return sigma_lower_; }
  double sigma_max_upper_bound() const { return sigma_upper_; }
  /// Smallest of the min(m, n) singular values (0 if m or n is 0).
  double sigma_min() const;
  /// Largest singular value.
  double sigma_max() const;
  /// σ_max / σ_min (infinity when σ_min = 0).
  double cond() const;
  const RankSettings& settings() const { return settings_; }
  /// Jacobi sweeps of the last compute() (the last one only confirms convergence).
  int sweeps() const { return sweeps_; }
  /// Next compute() starts from U = I.
  void reset_warm_start() noexcept;

 private:
  friend class SafetyFilter;  // decompose() with the J its input checks have scanned; range_is_implicit()
  /// compute() for a J of the right size whose entries are known to be finite, with max |J_ij| = amax.
  Status decompose(const Eigen::Ref<const Eigen::MatrixXd>& J, double amax) noexcept;
  /// After a QR-path compute() with m ≥ n and κ(J) ≤ ‖J‖_F ‖R⁻¹‖_F ≤ 1e3, range() is not formed yet:
  /// U_r = J R⁻¹ = J range_to_joint(), so products with U_r can be taken through J instead.
  bool range_is_implicit() const noexcept { return !range_state_.valid(); }
  void form_range() const noexcept;
  void reflected_q1(double* out) const noexcept;
  int jacobi_sweeps() noexcept;
  bool qr_decompose(const Eigen::Ref<const Eigen::MatrixXd>& J) noexcept;
  void qr_complement() const noexcept;
  void qr_singular_values() const noexcept;
  void complete_basis(int r, int r_prev) const noexcept;
  void clear_decomposition() noexcept;
  static constexpr int kReorthonormalizeEvery = 16;

  int m_, n_, rank_ = 0, sweeps_ = 0;
  int calls_since_reorthonormalization_ = 0;
  bool warm_ = false;
  bool qr_ = false;  // the last compute() took the QR path
  double sigma_lower_ = 0.0, sigma_upper_ = 0.0;
  // State of a cache formed on first use after compute(): 0 stale, 1 being formed by one reader,
  // 2 valid. Copies of a basis copy a valid cache and otherwise start stale.
  struct CacheState {
    mutable std::atomic<int> value{2};
    CacheState() = default;
    CacheState(const CacheState& o) noexcept : value(o.value.load() == 2 ? 2 : 0) {}
    CacheState& operator=(const CacheState& o) noexcept {
      value.store(o.value.load() == 2 ? 2 : 0);
      return *this;
    }
    bool valid() const noexcept { return value.load(std::memory_order_acquire) == 2; }
    void set(bool is_valid) noexcept { value.store(is_valid ? 2 : 0, std::memory_order_release); }
    /// Runs form() once if stale; concurrent callers wait until the one that runs it is done.
    template <typename Form>
    void form_once(Form&& form) const noexcept {
      if (valid()) return;
      int expected = 0;
      if (value.compare_exchange_strong(expected, 1, std::memory_order_acq_rel)) {
        form();
        value.store(2, std::memory_order_release);
        return;
      }
      while (!valid()) {
      }  // another reader is forming it (a few hundred flops)
    }
  };
  CacheState pinv_state_;  // pinv_
  CacheState range_state_;  // U_'s first rank_ columns (stale only after a QR-path compute() with m ≥ n)
  CacheState sigma_state_;  // sigma_ (stale only after a QR-path compute())
  // State of U_'s complement columns r..m−1 (m > n only; always valid otherwise).
  // Uprev_ holds the last completed U, of rank prev_rank_: the candidates for the next completion.
  CacheState complement_state_;
  int prev_rank_ = 0;
  double input_scale_ = 1.0;  // power of two applied to J before the iteration
  RankSettings settings_;
  // W = [A; Acc], column by column: A = Jᵀ U (n x m) for m <= n, J V (m x n) for m > n, stacked on
  // Acc, the k x k accumulated rotations (U or V), so one rotation updates a contiguous column.
  // Wsorted: the columns of W in decreasing-σ order (swapped with W after each decomposition).
  Eigen::MatrixXd W_, Wsorted_, AccWork_, AccWork2_, VSinv_;
  // QR path: QR_ (max(m, n) x p) holds R (zeros below its diagonal), Vqr_ the Householder vectors
  // at full length (v_j zero above entry j, 1 at it), tau_ their factors; Rwork_ (p x p) holds R⁻¹
  // during compute() and the copy of R that singular_values() orthogonalizes.
  Eigen::MatrixXd QR_, Vqr_;
  Eigen::VectorXd tau_;
  mutable Eigen::MatrixXd U_, Uprev_, pinv_, Rwork_;
  mutable Eigen::VectorXd sigma_, sv_norms_;
  Eigen::VectorXd norms_;
  mutable Eigen::VectorXd c_;
  Eigen::VectorXi order_;
};

}  // namespace rangeguard

#pragma once
/// \file range_basis.hpp
/// Range and left-nullspace bases of a Jacobian from its SVD (paper IV-A, eqs. 19-22).

#include <Eigen/Core>
#include <memory>
#include <string>

#include "rangeguard/status.hpp"
#include "rangeguard/workspace_ptr.hpp"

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

  /// A copy holds the same decomposition (and warm start); its caches formed on first use start stale
  /// unless they were formed.
  RangeBasis(const RangeBasis& other);
  RangeBasis(RangeBasis&& other) noexcept;
  RangeBasis& operator=(const RangeBasis& other);
  RangeBasis& operator=(RangeBasis&& other) noexcept;
  ~RangeBasis();

  /// Decomposes J (task_dim x joint_dim). InvalidInput on wrong size or non-finite entries, and
  /// NumericalError when σ_max is beyond the double range (entries near DBL_MAX); then rank() = 0,
  /// range() and range_to_joint() are empty, U() = I (nullspace() is all of R^m), J† = 0, and the next
  /// call starts cold.
  Status compute(const Eigen::Ref<const Eigen::MatrixXd>& J) noexcept;
  /// compute() for a J whose entries the caller has already scanned (a filter's input checks): J must
  /// be finite with max_abs_entry = max |J_ij|, and the second pass over J is skipped. A J of the wrong
  /// size is InvalidInput as in compute(); a J that breaks the rest of the precondition gives
  /// unspecified values (a non-finite J typically NumericalError), never undefined behaviour.
  Status compute_prescanned(const Eigen::Ref<const Eigen::MatrixXd>& J, double max_abs_entry) noexcept;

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
  Eigen::Block<const Eigen::MatrixXd, Eigen::Dynamic, Eigen::Dynamic, true> range() const noexcept;
  /// Left-nullspace basis N = U_0 (m x (m - r)); Nᵀu = 0 iff u ∈ range(J).
  Eigen::Block<const Eigen::MatrixXd, Eigen::Dynamic, Eigen::Dynamic, true> nullspace() const { return U().rightCols(m_ - rank_); }
  /// V_r Σ_r⁻¹ (n x r): maps range coordinates z (u = U_r z) to joint velocity, J† U_r z (after the
  /// QR path R⁻¹ for m ≥ n, J† for m < n: the same map from the basis range() to joint velocity).
  Eigen::Block<const Eigen::MatrixXd, Eigen::Dynamic, Eigen::Dynamic, true> range_to_joint() const noexcept;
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
  /// After a QR-path compute() with m ≥ n and κ(J) ≤ ‖J‖_F ‖R⁻¹‖_F ≤ 1e3, U_r = J R⁻¹ =
  /// J range_to_joint() is not formed until range(), U() or pinv() asks for it: a caller that needs
  /// only products with U_r can take them through J instead (accurate to about κ(J) ε) and save
  /// forming it. False after every other compute() and once U_r has been formed.
  bool range_is_implicit() const noexcept;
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
  Status decompose(const Eigen::Ref<const Eigen::MatrixXd>& J, double amax) noexcept;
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
  bool qr_ = false;  // the last compute() took the QR path
  double sigma_lower_ = 0.0, sigma_upper_ = 0.0;
  RankSettings settings_;
  // The factors, the caches formed on first use (with their concurrent-reader guards) and the work
  // memory of the iteration (src/range_basis_workspace.hpp), sized in the constructor.
  struct Workspace;
  detail::WorkspacePtr<Workspace> ws_;
};

}  // namespace rangeguard

#pragma once
/// \file filter_settings.hpp
/// Settings and per-step output shared by SafetyFilter and JointSpaceFilter (and what the helpers
/// below the filters need of them), so that nothing below a filter includes a filter.

#include <Eigen/Core>
#include <atomic>
#include <string>

#include "rangeguard/qp.hpp"
#include "rangeguard/range_basis.hpp"
#include "rangeguard/status.hpp"

namespace rangeguard {

/// How motion feasibility u ∈ range(J) enters the QP (docs/design.md §1).
enum class FeasibilityMode : int {
  None = 0,           ///< ablated baseline: no feasibility rows; executed through J† (may break barriers)
  NullspacePair = 1,  ///< the paper's literal form: Nᵀu ≤ 0 and −Nᵀu ≤ 0 (2(m − r) rows)
  Equality = 2,       ///< Nᵀu = 0 as m − r equality rows
  RangeSpace = 3,     ///< u = U_r z, QP in z ∈ R^r (default; exact, fewest variables)
};

const char* to_string(FeasibilityMode mode) noexcept;
/// Parses "none", "nullspace_pair", "equality", "range_space"; throws std::invalid_argument otherwise.
FeasibilityMode feasibility_mode_from_string(const std::string& name);

/// What SafetyFilter does when the QP admits no point (docs/recovery.md).
enum class InfeasibleResponse : int {
  Stop = 0,            ///< Status::Infeasible with the zero fallback (the paper's behaviour; default)
  LeastViolation = 1,  ///< joint-rate and feasibility rows stay hard; barrier rows (task and configuration)
                       ///< are relaxed by the smallest weighted slack, then the tracking objective is
                       ///< minimized with that slack fixed (lexicographic); Status::Relaxed
};
const char* to_string(InfeasibleResponse response) noexcept;
/// Parses "stop", "least_violation"; throws std::invalid_argument otherwise.
InfeasibleResponse infeasible_response_from_string(const std::string& name);

/// Settings shared by SafetyFilter and JointSpaceFilter.
struct FilterSettings {
  int task_dim = 0;   ///< m, rows of J
  int joint_dim = 0;  ///< n, columns of J
  /// Task weight W (m x m, symmetric positive definite). Empty = identity.
  Eigen::MatrixXd weight;
  /// Joint velocity limits q̇_lim (n, each > 0, rad/s or m/s). Empty = no joint-rate rows.
  Eigen::VectorXd joint_velocity_limit;
  /// Sample time Δt in seconds; 0 = unknown. When > 0, every barrier needs κ ≤ 1/Δt (paper eq. 35).
  double dt = 0.0;
  /// Accept κ > 1/Δt (only to reproduce the unstable cases of Example 2).
  bool allow_kappa_above_sample_bound = false;
  /// Post-solve check τ of a positive status, in the rows' own units:
  ///   joint-rate rows   |q̇_i| ≤ q̇_lim,i + τ max(1, q̇_lim,i)                        [rad/s or m/s]
  ///                     (SafetyFilter re-solves with a row as an equality where the QP's per-unit-row
  ///                     tolerance let q̇_i exceed the limit by more than τ/2, e.g. for tiny σ_r)
  ///   barrier rows      −∂h_i/∂x u ≤ κ_i h_i + τ (1 + |κ_i h_i|) + max(τ, 10 tol_qp) ‖c_i‖ s_i
  /// with u = u_exec (u* in mode None, whose executed velocity may break barriers by design), tol_qp
  /// the QP's feasibility_tolerance, c_i the row in the QP's variable and s_i the row's own velocity
  /// scale min(s, max(‖u_nom‖∞, |κ_i h_i| / ‖c_i‖)), s the step's (a row far smaller than the step's
  /// largest demand is held at its own scale, not the QP's). A step that fails it, or has
  /// non-finite outputs, is Status::NumericalError with the zero fallback. Allowed: finite, > 0.
  double verification_tolerance = 1e-9;
  RankSettings rank;
  QpSettings qp;

  /// Throws std::invalid_argument naming the offending field and what is allowed.
  void validate() const;
};

/// Singularity robustness and per-step warnings of SafetyFilter (docs/singularity.md).
struct SingularitySettings {
  /// Damping λ ≥ 0, in J's units (e.g. m/rad): the QP minimizes ½‖u_exec − u_nom‖²_W + ½λ²‖q̇‖²
  /// over executed velocities u_exec = J q̇ ∈ range(J), certified as they are executed; without active
  /// rows q̇ = (JᵀJ + λ²I)⁻¹Jᵀ u_nom (damped least squares), and ‖q̇‖₂ ≤ ‖u_nom‖_W / λ whenever u = 0
  /// is feasible. 0 (default) = off: the paper's QP, bit for bit. > 0 needs mode RangeSpace.
  double damping = 0.0;
  /// ε ≥ 0 (J's units): where the damping acts. 0 (default) = λ in every direction (constant
  /// damping); ε > 0 = per-direction λ_i² = λ² (1 − (σ_i/ε)²) for σ_i < ε and 0 elsewhere, so
  /// directions with σ_i ≥ ε, and steps whose σ_r ≥ ε, are executed exactly as undamped.
  double damping_region = 0.0;
  /// FilterWarning::NearSingular when σ_r, the smallest singular value counted in the rank
  /// (1/‖J†‖), is below this level (J's units). 0 = never. Allowed: finite, ≥ 0.
  double warning_sigma = 1e-3;
  /// FilterWarning::JointRateExtreme when some |q̇_i| > warning_joint_rate_i (rad/s or m/s). Empty
  /// (default) = joint_velocity_limit (then, with limits, it cannot fire: the limits are verified; it
  /// never fires without limits). n entries, each > 0, +inf = no warning for that joint.
  /// SafeVelocityController fills it with the URDF limits when empty.
  Eigen::VectorXd warning_joint_rate;
};

struct SafetyFilterSettings : FilterSettings {
  FeasibilityMode mode = FeasibilityMode::RangeSpace;
  SingularitySettings singularity;
  /// FilterSettings::validate() and the singularity settings; throws std::invalid_argument.
  void validate() const;
  /// Response to an infeasible QP (docs/recovery.md). Default Stop.
  InfeasibleResponse infeasible = InfeasibleResponse::Stop;
  /// LeastViolation only: weight ω_i of each barrier row's slack in ½ Σ ω_i s_i², task-barrier rows
  /// first, then configuration rows (num_barrier_rows() + num_configuration_rows() entries, each finite
  /// and > 0; a larger weight relaxes that row less). Empty = 1 for every row (slack in the rows' own
  /// units, h/s).
  Eigen::VectorXd relaxation_weight;
};

/// Bits of FilterOutput::warnings: the step's status is unchanged (e.g. Solved), the command is
/// certified, but the user should act (slow down, leave the configuration, enable damping).
enum class FilterWarning : unsigned {
  NearSingular = 1u,      ///< σ_r < SingularitySettings::warning_sigma
  JointRateExtreme = 2u,  ///< some |q̇_i| > SingularitySettings::warning_joint_rate_i
};
const char* to_string(FilterWarning warning) noexcept;
inline bool has_warning(unsigned warnings, FilterWarning w) noexcept {
  return (warnings & static_cast<unsigned>(w)) != 0u;
}

/// Per-step output; the caller owns it. Sized by make_output(); filter() never resizes.
struct FilterOutput {
  Eigen::VectorXd u;       ///< u* (m): the optimizer's task velocity (û in mode None)
  Eigen::VectorXd qdot;    ///< q̇* = J† u* (n); zero on failure (safe fallback)
  Eigen::VectorXd u_exec;  ///< J q̇* (m): the task velocity the robot executes
  Eigen::VectorXd h;       ///< barrier values, one per barrier row, in barrier order (NaN if inputs were invalid)
  Eigen::VectorXd hdot;    ///< ∂h/∂x u_exec per barrier row
  Eigen::VectorXi barrier_active;      ///< 1 where a barrier row is active in the QP
  Eigen::VectorXi joint_limit_active;  ///< +1/−1 where an upper/lower joint-rate row is active (n, or 0 if no limits)
  /// Configuration-barrier rows (size = the set's num_rows(), 0 without a set), in the set's row order:
  Eigen::VectorXd configuration_h;     ///< c(q) per row (NaN where it could not be evaluated this step)
  Eigen::VectorXd configuration_hdot;  ///< ∂c/∂q q̇ per row, q̇ the executed joint velocity
  Eigen::VectorXi configuration_active;  ///< 1 where a configuration row is active in the QP
  /// Per barrier row (task rows: size of h; configuration rows: size of configuration_h): the slack s_i ≥ 0
  /// by which the row's bound was relaxed (−∂h/∂x u ≤ κh − μ + s, in h/s). Nonzero only on Status::Relaxed
  /// (a row is relaxed where its slack is > 0); 0 on every other status.
  Eigen::VectorXd slack;
  Eigen::VectorXd configuration_slack;
  /// The rate the step certifies per row: ḣ ≥ −(κh − μ + s), μ the row's margin (set_barrier_margin),
  /// s its slack. Compare with hdot / configuration_hdot (executed).
  /// 0 on failure, and in JointSpaceFilter outputs (SafetyFilter only).
  Eigen::VectorXd hdot_certified;
  Eigen::VectorXd configuration_hdot_certified;
  Status status = Status::InvalidInput;
  /// Why the step was InvalidInput (which input, which check); None on every other status.
  InputError input_error = InputError::None;
  int rank = 0;             ///< rank of J by the configured threshold (-1 where not computed)
  int iterations = 0;       ///< QP solver iterations of this call (0 if the QP was not solved)
  int num_active = 0;       ///< active inequality rows of the QP
  double qp_cost = 0.0;     ///< ½ ‖u* − u_nom‖²_W (with damping: the tracking part, without ½λ²‖q̇‖²)
  double sigma_min = 0.0;   ///< smallest singular value of J, or its certified bound (sigma_exact; 0 where not computed)
  /// Singularity diagnostics (SafetyFilter; 0 in JointSpaceFilter and where J was not decomposed):
  double sigma_max = 0.0;        ///< largest singular value of J
  double sigma_range_min = 0.0;  ///< σ_r, smallest singular value counted in the rank: ‖J†‖ = 1/σ_r
  /// true: sigma_min, sigma_max and sigma_range_min are J's singular values. false (a QR-path call
  /// of rank.decomposition = Qr, the default, taken only where σ_min ≥ warning_sigma and, with damping, ≥
  /// damping_region are certified): the certified bounds sigma_min ≤ σ_min ≤ √p·sigma_min and
  /// sigma_max ≥ σ_max ≥ sigma_max/√p, p = min(m, n), with sigma_range_min = sigma_min
  /// (docs/range_basis.md); range_basis().singular_values() forms the exact values on demand.
  bool sigma_exact = true;
  double max_abs_qdot = 0.0;     ///< max_i |q̇_i| of the command (0 on failure: the fallback is 0)
  unsigned warnings = 0u;        ///< FilterWarning bits (see SingularitySettings), beside the status
  double decomposition_time_us = 0.0;  ///< decomposition of J + assembly (task space) or Hessian assembly (joint space)
  double solve_time_us = 0.0;          ///< QP solve of this call, its scaling included (0 if the QP was not solved)
  double total_time_us = 0.0;          ///< whole filter() call
};

namespace detail {
/// Lock-free "in use" flag of a filter. Copies start free (a copied filter is a new object).
class BusyFlag {
 public:
  BusyFlag() = default;
  BusyFlag(const BusyFlag&) noexcept {}
  BusyFlag& operator=(const BusyFlag&) noexcept { return *this; }
  /// True if the flag was free and is now taken by the caller.
  bool try_acquire() noexcept { return !busy_.exchange(true, std::memory_order_acquire); }
  void release() noexcept { busy_.store(false, std::memory_order_release); }

 private:
  std::atomic<bool> busy_{false};
};

/// Takes a BusyFlag for the lifetime of the guard, if it was free.
class BusyGuard {
 public:
  explicit BusyGuard(BusyFlag& flag) noexcept : flag_(flag), owned_(flag.try_acquire()) {}
  ~BusyGuard() {
    if (owned_) flag_.release();
  }
  BusyGuard(const BusyGuard&) = delete;
  BusyGuard& operator=(const BusyGuard&) = delete;
  bool owned() const noexcept { return owned_; }

 private:
  BusyFlag& flag_;
  bool owned_;
};
}  // namespace detail

}  // namespace rangeguard

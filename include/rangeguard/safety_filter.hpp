#pragma once
/// \file safety_filter.hpp
/// Task-space CBF-QP safety filter with motion feasibility (paper eq. 9-11, 30).
///
///     minimize   ½ (u − u_nom)ᵀ W (u − u_nom)
///     subject to N(q)ᵀ u = 0                    (motion feasibility, by mode)
///                −∂h_i/∂x u ≤ κ_i h_i(x)        (one row per barrier row)
///                −q̇_lim ≤ J† u ≤ q̇_lim          (optional joint-rate rows)
///                −∂c_j/∂q J† u ≤ κ_j c_j(q)     (optional configuration-barrier rows)
///
/// Configuration barriers (rangeguard/configuration_barriers.hpp: joint position limits, link
/// spheres against the world, self-collision pairs) constrain the executed joint velocity
/// q̇ = J† u; in RangeSpace the row is −∂c/∂q V_r Σ_r⁻¹ z ≤ κ c. QP row order: task barriers,
/// joint-rate rows, configuration rows, then (NullspacePair) ±Nᵀ. Without a configuration set the
/// QP is exactly the one without these rows.
///
/// Executed velocity in every mode: q̇* = J† u*, u_exec = J q̇*. The output reports h and
/// ḣ = ∂h/∂x u_exec, i.e. what the robot really does, not what the optimizer certified.
///
/// Optional singularity robustness (SingularitySettings::damping, default off; docs/singularity.md):
/// damped execution adds ½λ²‖q̇‖² to the objective with every row on the executed u_exec = J q̇, so
/// the certificate stays exact; u* is then the executed task velocity. Per-step diagnostics beside
/// the status: FilterOutput::sigma_range_min, max_abs_qdot, warnings (FilterWarning).
///
/// A positive status is verified after the solve, in the rows' own units (see
/// FilterSettings::verification_tolerance); an answer that fails the check is NumericalError.
///
/// Thread rule: one filter object serves one call at a time. A call that finds the object in use
/// (another thread, or a barrier callback that calls the same filter) returns Status::Busy with the
/// zero fallback and leaves the running call untouched; the check is one atomic exchange (no lock,
/// no allocation). Use one filter per thread. Const accessors (settings(), barriers(), range_basis())
/// must not be read while a call runs on another thread. See docs/robustness.md.

#include <Eigen/Core>
#include <atomic>
#include <string>
#include <vector>

#include "rangeguard/barriers.hpp"
#include "rangeguard/configuration_barriers.hpp"
#include "rangeguard/qp.hpp"
#include "rangeguard/range_basis.hpp"
#include "rangeguard/status.hpp"

namespace rangeguard {

/// How motion feasibility u ∈ range(J) enters the QP (DESIGN.md §1).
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

/// The task-space safety filter. Construct once; call filter() every control step.
class SafetyFilter {
 public:
  /// Throws std::invalid_argument on any configuration error (sizes, κ, W, limits, Δt bound).
  /// configuration: optional barriers on q; its n_active must equal joint_dim, and with dt > 0 each
  /// κ ≤ 1/dt (unless allow_kappa_above_sample_bound). A filter with a configuration set must be
  /// called with the configuration overload of filter().
  SafetyFilter(SafetyFilterSettings settings, std::vector<BarrierPtr> barriers = {},
               std::shared_ptr<const ConfigurationBarrierSet> configuration = nullptr);

  /// One filter step at task state x (m) with Jacobian J (m x n) and nominal u_nom (m).
  /// Never throws, allocates or prints. On InvalidInput / Infeasible / other failures,
  /// out.u = out.qdot = out.u_exec = 0 and out.status says why; on InvalidInput out.input_error
  /// names the input and the check. out.h is NaN wherever h could not be evaluated this step
  /// (every entry when an input check failed), and iterations / solve_time_us are this call's.
  /// Busy when the filter is already running a call (see the thread rule above).
  /// On a filter with configuration barriers this is InvalidInput (ConfigurationMissing).
  Status filter(const Eigen::Ref<const Eigen::MatrixXd>& J, const Eigen::Ref<const Eigen::VectorXd>& x,
                const Eigen::Ref<const Eigen::VectorXd>& u_nom, FilterOutput& out) noexcept;

  /// The same step with the configuration barriers: q the active joints' positions (joint_dim),
  /// points the link points' world positions (3 × P) and point_jacobians their linear Jacobians over
  /// the active joints (3P × joint_dim), P = configuration()->num_points() (robot::LinkPoints gives
  /// both). Wrong sizes: InvalidInput (ConfigurationSize); non-finite or huge values: BarrierNotFinite
  /// / BarrierMagnitude. On a filter without configuration barriers the extra inputs are ignored.
  Status filter(const Eigen::Ref<const Eigen::MatrixXd>& J, const Eigen::Ref<const Eigen::VectorXd>& x,
                const Eigen::Ref<const Eigen::VectorXd>& u_nom, const Eigen::Ref<const Eigen::VectorXd>& q,
                const Eigen::Ref<const Eigen::Matrix3Xd>& points,
                const Eigen::Ref<const Eigen::MatrixXd>& point_jacobians, FilterOutput& out) noexcept;

  /// The previous step solved again after set_barrier_margin(), with the decomposition of J from that
  /// call reused (no second factorization): the strict step of the robot layer (docs/strict.md) re-solves
  /// this way. J must be the J of the previous filter() / refilter() call, unchanged; x, u_nom and the
  /// configuration inputs are evaluated anew. Where the previous call did not decompose J (an input
  /// error, Busy) J is decomposed as in filter(). Never throws, allocates or prints.
  Status refilter(const Eigen::Ref<const Eigen::MatrixXd>& J, const Eigen::Ref<const Eigen::VectorXd>& x,
                  const Eigen::Ref<const Eigen::VectorXd>& u_nom, const Eigen::Ref<const Eigen::VectorXd>& q,
                  const Eigen::Ref<const Eigen::Matrix3Xd>& points,
                  const Eigen::Ref<const Eigen::MatrixXd>& point_jacobians, FilterOutput& out) noexcept;
  Status refilter(const Eigen::Ref<const Eigen::MatrixXd>& J, const Eigen::Ref<const Eigen::VectorXd>& x,
                  const Eigen::Ref<const Eigen::VectorXd>& u_nom, FilterOutput& out) noexcept;

  /// Online change of the joint-velocity limits q̇_lim (n entries, each > 0, +inf = unlimited),
  /// effective from the next filter() call. Never allocates or throws. Returns Solved, or
  /// InvalidInput with *error (if given) set to JointLimitSize, JointLimitInvalid, or
  /// JointLimitsNotConfigured for a filter built without limits (its QP has no joint-rate rows;
  /// build the filter with limits, e.g. +inf, to change them online); Busy during a filter() call.
  /// On failure the limits are unchanged.
  Status set_joint_velocity_limit(const Eigen::Ref<const Eigen::VectorXd>& limit, InputError* error = nullptr) noexcept;

  /// Online per-row margins μ ≥ 0 (h/s) that tighten the barrier rows to −∂h/∂x u ≤ κh − μ (task rows,
  /// num_barrier_rows() entries) and −∂c/∂q q̇ ≤ κc − μ (configuration rows, num_configuration_rows()
  /// entries), effective from the next filter() call until changed: the sampled-data margin of
  /// docs/sampled_data.md, which the robot layer computes per step. Default 0 (the paper's rows, exactly).
  /// Never allocates or throws. Returns Solved, or InvalidInput with *error set to BarrierMarginSize /
  /// BarrierMarginInvalid (an entry not finite or < 0); Busy during a filter() call. On failure the
  /// margins are unchanged.
  Status set_barrier_margin(const Eigen::Ref<const Eigen::VectorXd>& task_margin,
                            const Eigen::Ref<const Eigen::VectorXd>& configuration_margin,
                            InputError* error = nullptr) noexcept;
  const Eigen::VectorXd& barrier_margin() const noexcept { return margin_; }
  const Eigen::VectorXd& configuration_margin() const noexcept { return config_margin_; }

  /// The first (least-violation) stage of the LeastViolation recovery at this step, whether or not the
  /// step is infeasible: the QP in w = (v, σ), v the variable of build_problem() (same units) and σ the
  /// slacks of the task-barrier rows then the configuration rows (h/s), docs/recovery.md. Throws
  /// std::invalid_argument on bad input or on a filter whose infeasible setting is Stop (not real-time).
  QpProblem build_relaxation_problem(const Eigen::Ref<const Eigen::MatrixXd>& J,
                                     const Eigen::Ref<const Eigen::VectorXd>& x,
                                     const Eigen::Ref<const Eigen::VectorXd>& u_nom);
  QpProblem build_relaxation_problem(const Eigen::Ref<const Eigen::MatrixXd>& J,
                                     const Eigen::Ref<const Eigen::VectorXd>& x,
                                     const Eigen::Ref<const Eigen::VectorXd>& u_nom,
                                     const Eigen::Ref<const Eigen::VectorXd>& q,
                                     const Eigen::Ref<const Eigen::Matrix3Xd>& points,
                                     const Eigen::Ref<const Eigen::MatrixXd>& point_jacobians);

  /// The QP this step would solve, in the mode's own variable (u, or z for RangeSpace),
  /// without solving it. Throws std::invalid_argument on bad input (not real-time).
  QpProblem build_problem(const Eigen::Ref<const Eigen::MatrixXd>& J, const Eigen::Ref<const Eigen::VectorXd>& x,
                          const Eigen::Ref<const Eigen::VectorXd>& u_nom);
  /// The same with the configuration barriers' rows (inputs as in the configuration filter()).
  QpProblem build_problem(const Eigen::Ref<const Eigen::MatrixXd>& J, const Eigen::Ref<const Eigen::VectorXd>& x,
                          const Eigen::Ref<const Eigen::VectorXd>& u_nom, const Eigen::Ref<const Eigen::VectorXd>& q,
                          const Eigen::Ref<const Eigen::Matrix3Xd>& points,
                          const Eigen::Ref<const Eigen::MatrixXd>& point_jacobians);

  FilterOutput make_output() const;
  const SafetyFilterSettings& settings() const { return settings_; }
  const std::vector<BarrierPtr>& barriers() const { return barriers_; }
  int num_barrier_rows() const { return num_barrier_rows_; }
  /// The configuration barriers (null if none) and their row count.
  const std::shared_ptr<const ConfigurationBarrierSet>& configuration() const { return configuration_; }
  int num_configuration_rows() const { return num_config_rows_; }
  /// Decomposition of the last J passed to filter() or build_problem().
  const RangeBasis& range_basis() const { return basis_; }

 private:
  // Configuration inputs of a step (null pointers: none given).
  struct ConfigurationViews {
    const Eigen::Ref<const Eigen::VectorXd>* q = nullptr;
    const Eigen::Ref<const Eigen::Matrix3Xd>* points = nullptr;
    const Eigen::Ref<const Eigen::MatrixXd>* point_jacobians = nullptr;
  };
  Status run(const Eigen::Ref<const Eigen::MatrixXd>& J, const Eigen::Ref<const Eigen::VectorXd>& x,
             const Eigen::Ref<const Eigen::VectorXd>& u_nom, const ConfigurationViews& c, FilterOutput& out,
             bool reuse_decomposition = false) noexcept;
  Status assemble(const Eigen::Ref<const Eigen::MatrixXd>& J, const Eigen::Ref<const Eigen::VectorXd>& x,
                  const Eigen::Ref<const Eigen::VectorXd>& u_nom, const ConfigurationViews& c,
                  InputError& error, bool reuse_decomposition = false) noexcept;
  // Evaluates the configuration barriers into hc_ / Gc_ (None, or the input error).
  InputError evaluate_configuration(const ConfigurationViews& c) noexcept;
  QpProblem build(const Eigen::Ref<const Eigen::MatrixXd>& J, const Eigen::Ref<const Eigen::VectorXd>& x,
                  const Eigen::Ref<const Eigen::VectorXd>& u_nom, const ConfigurationViews& c);
  // Maps from the RangeSpace QP variable to the task velocity and to q̇: U_r and V_r Σ_r⁻¹, or with
  // damping their scaled copies TU_ / TJ_ (docs/singularity.md).
  Eigen::Block<const Eigen::MatrixXd, Eigen::Dynamic, Eigen::Dynamic, true> task_map() const;
  Eigen::Block<const Eigen::MatrixXd, Eigen::Dynamic, Eigen::Dynamic, true> joint_map() const;
  // u, q̇ = J† u and u_exec = J q̇ from the last QP solution (times velocity_scale_).
  void compute_velocities(const Eigen::Ref<const Eigen::MatrixXd>& J, FilterOutput& out) noexcept;
  bool hold_rates_within_tolerance(int first, Eigen::VectorXd& qdot) noexcept;
  Status solve_qp_again(FilterOutput& out) noexcept;
  // H = I (nvar_ × nvar_) in H_, written only when H_ does not hold it already (identity_n_).
  void set_identity_hessian() noexcept;
  // Divides g and the bounds of the assembled QP by a power of two near the step's velocity scale,
  // so that the solver's absolute tolerances are relative to the request (see filter()).
  void scale_problem() noexcept;
  // Recovery (src/recovery.cpp). Assembles the least-violation QP of the assembled, scaled step in
  // Hx_ .. ux_ (sizes nvar_ + ns, neq_, nin_ + ns, ns = barrier + configuration rows).
  void assemble_relaxation() noexcept;
  // Solves it, writes the slack into slack_ (scaled units) and relaxes the soft rows' upper bounds in
  // uvec_ by it; then solves the relaxed QP with solver_ into result_. Returns that solve's status.
  Status solve_least_violation(int& iterations, double& solve_time_us) noexcept;
  // Writes out.slack, out.configuration_slack (real units) and the certified rates.
  void report_rows(FilterOutput& out, bool relaxed) const noexcept;
  // offset_ / config_offset_ = s − μ per row in real units (s = 0 unless relaxed).
  void set_bound_offsets(bool relaxed) noexcept;
  // Sizes the margin, slack and recovery buffers (constructor; validates relaxation_weight).
  void allocate_recovery();
  QpProblem build_relaxation(const Eigen::Ref<const Eigen::MatrixXd>& J, const Eigen::Ref<const Eigen::VectorXd>& x,
                             const Eigen::Ref<const Eigen::VectorXd>& u_nom, const ConfigurationViews& c);

  detail::BusyFlag busy_;
  SafetyFilterSettings settings_;
  std::vector<BarrierPtr> barriers_;
  int num_barrier_rows_ = 0;
  std::shared_ptr<const ConfigurationBarrierSet> configuration_;
  int num_config_rows_ = 0;
  bool weight_is_identity_ = true;
  RangeBasis basis_;
  QpSolver solver_;
  QpResult result_;
  // Work memory.
  Eigen::MatrixXd G_;      // barrier gradients ∂h/∂x (rows x m)
  Eigen::VectorXd hval_;   // barrier values
  Eigen::MatrixXd Gc_;     // configuration gradients ∂c/∂q (config rows x n)
  Eigen::VectorXd hc_;     // configuration values c(q)
  Eigen::MatrixXd H_, C_, Aeq_, WU_;  // H_: storage of m × m; the QP's H is its first nvar² entries (hessian())
  Eigen::Map<const Eigen::MatrixXd> hessian() const { return {H_.data(), nvar_, nvar_}; }
  Eigen::VectorXd g_, l_, uvec_, beq_, wun_;
  Eigen::VectorXd zs_;  // m: the QP's solution times velocity_scale_ (compute_velocities)
  Eigen::VectorXd wn_;  // n: Jᵀ u_nom (assemble, implicit U_r)
  bool implicit_range_ = false;  // this step takes products with U_r through J R⁻¹ (assemble)
  int identity_n_ = -1;  // H_'s first entries hold the identity_n_ × identity_n_ identity (-1: not known)
  Eigen::MatrixXd TU_, TJ_;  // damped task and joint maps (m x m, n x m; first r columns used)
  Eigen::VectorXd effort_;   // λ²/(σ_i² + λ²), the damping's diagonal Hessian term in the QP variable
  bool damped_ = false;      // this step's maps are the damped ones
  int nvar_ = 0, neq_ = 0, nin_ = 0;
  bool decomposed_ = false;
  bool basis_current_ = false;  // basis_ holds the decomposition of the J of the last call (refilter)
  double velocity_scale_ = 1.0;  // the QP of filter() is solved in u / velocity_scale_
  double request_ = 0.0;         // ‖u_nom‖∞ of the step (assemble; scale_problem and recovery scale with it)
  // Sampled-data margins μ (task rows, configuration rows), real units; zero by default.
  Eigen::VectorXd margin_, config_margin_;
  bool has_margin_ = false;
  // Recovery work memory (sized at construction only with InfeasibleResponse::LeastViolation).
  Eigen::VectorXd relax_weight_;  // ω per soft row (task then configuration rows)
  Eigen::VectorXd slack_;         // σ per soft row, scaled units (0 unless the step was relaxed)
  Eigen::VectorXd offset_, config_offset_;  // s − μ per row in real units (verification)
  Eigen::MatrixXd Hx_, Cx_, Aeqx_;
  Eigen::VectorXd gx_, lx_, ux_, beqx_;
  QpSolver relax_solver_;
  QpResult relax_result_;
};

}  // namespace rangeguard

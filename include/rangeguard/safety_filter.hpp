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
#include <memory>
#include <vector>

#include "rangeguard/barriers.hpp"
#include "rangeguard/configuration_barriers.hpp"
#include "rangeguard/filter_settings.hpp"
#include "rangeguard/qp.hpp"
#include "rangeguard/range_basis.hpp"
#include "rangeguard/status.hpp"
#include "rangeguard/workspace_ptr.hpp"

namespace rangeguard {

/// The task-space safety filter. Construct once; call filter() every control step.
class SafetyFilter {
 public:
  /// Throws std::invalid_argument on any configuration error (sizes, κ, W, limits, Δt bound).
  /// configuration: optional barriers on q; its n_active must equal joint_dim, and with dt > 0 each
  /// κ ≤ 1/dt (unless allow_kappa_above_sample_bound). A filter with a configuration set must be
  /// called with the configuration overload of filter().
  SafetyFilter(SafetyFilterSettings settings, std::vector<BarrierPtr> barriers = {},
               std::shared_ptr<const ConfigurationBarrierSet> configuration = nullptr);
  /// A copy is a new filter with the same configuration and a copy of the work memory (not busy).
  SafetyFilter(const SafetyFilter& other);
  SafetyFilter(SafetyFilter&& other) noexcept;
  SafetyFilter& operator=(const SafetyFilter& other);
  SafetyFilter& operator=(SafetyFilter&& other) noexcept;
  ~SafetyFilter();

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

  /// Online joint-velocity bounds lower ≤ q̇ ≤ upper (n entries each, rad/s or m/s), within the limits:
  /// −q̇_lim ≤ lower ≤ upper ≤ q̇_lim entry by entry (±inf where the limit is inf; the box need not
  /// contain 0), effective from the next filter() call until the next set_joint_velocity_bounds() or
  /// set_joint_velocity_limit() (which resets them to ∓q̇_lim). They replace the joint-rate rows' sides,
  /// are verified as the limits are (docs/robustness.md), and let a caller hold q̇ near the previous
  /// command (joint acceleration and jerk limits). A box that no q̇ = J†u reaches is Infeasible (no
  /// recovery relaxes it: the rows stay hard). Never allocates or throws. Returns Solved, or InvalidInput
  /// with *error set to JointLimitsNotConfigured (a filter built without limits), JointLimitSize, or
  /// JointLimitInvalid (NaN, lower > upper, or outside the limits); Busy during a filter() call. On
  /// failure the bounds are unchanged.
  Status set_joint_velocity_bounds(const Eigen::Ref<const Eigen::VectorXd>& lower,
                                   const Eigen::Ref<const Eigen::VectorXd>& upper, InputError* error = nullptr) noexcept;
  /// The joint-velocity bounds in use (n each; empty without limits): ∓q̇_lim unless set_joint_velocity_bounds.
  const Eigen::VectorXd& joint_velocity_lower() const noexcept;
  const Eigen::VectorXd& joint_velocity_upper() const noexcept;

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
  const Eigen::VectorXd& barrier_margin() const noexcept;
  const Eigen::VectorXd& configuration_margin() const noexcept;

  /// The first (least-violation) stage of the LeastViolation recovery at this step, whether or not the
  /// step is infeasible: the QP in w = (v, σ), v the variable of build_problem() (same units) and σ the
  /// slacks of the task-barrier rows then the configuration rows (h/s), docs/recovery.md. Throws
  /// std::invalid_argument on bad input or on a filter whose infeasible setting is Stop (not real-time).
  QpProblem build_relaxation_problem(const Eigen::Ref<const Eigen::MatrixXd>& J,
                                     const Eigen::Ref<const Eigen::VectorXd>& x,
                                     const Eigen::Ref<const Eigen::VectorXd>& u_nom) {
    return build(J, x, u_nom, ConfigurationViews{}, true);
  }
  QpProblem build_relaxation_problem(const Eigen::Ref<const Eigen::MatrixXd>& J,
                                     const Eigen::Ref<const Eigen::VectorXd>& x,
                                     const Eigen::Ref<const Eigen::VectorXd>& u_nom,
                                     const Eigen::Ref<const Eigen::VectorXd>& q,
                                     const Eigen::Ref<const Eigen::Matrix3Xd>& points,
                                     const Eigen::Ref<const Eigen::MatrixXd>& point_jacobians) {
    return build(J, x, u_nom, ConfigurationViews{&q, &points, &point_jacobians}, true);
  }

  /// The QP this step would solve, in the mode's own variable (u, or z for RangeSpace),
  /// without solving it. Throws std::invalid_argument on bad input (not real-time).
  QpProblem build_problem(const Eigen::Ref<const Eigen::MatrixXd>& J, const Eigen::Ref<const Eigen::VectorXd>& x,
                          const Eigen::Ref<const Eigen::VectorXd>& u_nom) {
    return build(J, x, u_nom, ConfigurationViews{}, false);
  }
  /// The same with the configuration barriers' rows (inputs as in the configuration filter()).
  QpProblem build_problem(const Eigen::Ref<const Eigen::MatrixXd>& J, const Eigen::Ref<const Eigen::VectorXd>& x,
                          const Eigen::Ref<const Eigen::VectorXd>& u_nom, const Eigen::Ref<const Eigen::VectorXd>& q,
                          const Eigen::Ref<const Eigen::Matrix3Xd>& points,
                          const Eigen::Ref<const Eigen::MatrixXd>& point_jacobians) {
    return build(J, x, u_nom, ConfigurationViews{&q, &points, &point_jacobians}, false);
  }

  FilterOutput make_output() const;
  const SafetyFilterSettings& settings() const { return settings_; }
  const std::vector<BarrierPtr>& barriers() const { return barriers_; }
  int num_barrier_rows() const { return num_barrier_rows_; }
  /// The configuration barriers (null if none) and their row count.
  const std::shared_ptr<const ConfigurationBarrierSet>& configuration() const { return configuration_; }
  int num_configuration_rows() const { return num_config_rows_; }
  /// Decomposition of the last J passed to filter() or build_problem().
  const RangeBasis& range_basis() const noexcept;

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
  // Evaluates the configuration barriers into the workspace's hc / Gc (None, or the input error).
  InputError evaluate_configuration(const ConfigurationViews& c) noexcept;
  // build_problem() and, with relaxation, build_relaxation_problem(): the assembled QP, copied out.
  QpProblem build(const Eigen::Ref<const Eigen::MatrixXd>& J, const Eigen::Ref<const Eigen::VectorXd>& x,
                  const Eigen::Ref<const Eigen::VectorXd>& u_nom, const ConfigurationViews& c, bool relaxation);
  // Maps from the RangeSpace QP variable to the task velocity and to q̇: U_r and V_r Σ_r⁻¹, or with
  // damping their scaled copies TU / TJ (docs/singularity.md).
  Eigen::Block<const Eigen::MatrixXd, Eigen::Dynamic, Eigen::Dynamic, true> task_map() const;
  Eigen::Block<const Eigen::MatrixXd, Eigen::Dynamic, Eigen::Dynamic, true> joint_map() const;
  // u, q̇ = J† u and u_exec = J q̇ from the last QP solution (times the velocity scale).
  void compute_velocities(const Eigen::Ref<const Eigen::MatrixXd>& J, FilterOutput& out) noexcept;
  // Holds a joint rate beyond its limit by no more than the QP's tolerance on its row at the limit.
  bool hold_rates_within_tolerance(int first, Eigen::VectorXd& qdot) noexcept;
  // The joint-rate rows of a solved step held to their limits in rad/s (re-solves; safety_filter.cpp).
  Status hold_joint_rates(const Eigen::Ref<const Eigen::MatrixXd>& J, int first, Status status, FilterOutput& out,
                          bool retry) noexcept;
  // Whether joint i's finite rate limit (any joint's) is exceeded by more than half the verification tolerance.
  bool rate_exceeded(int i, double qdot) const noexcept;
  bool rates_exceeded(const Eigen::VectorXd& qdot) const noexcept;
  // Tolerance factors (at most cap) that hold the joint-rate rows to the verification tolerance in rad/s.
  bool hold_rates_tighter(int first, double cap) noexcept;
  // The assembled QP solved again (after its joint-rate bounds changed, or with per-row tolerance
  // factors), counted into out.
  Status solve_qp_again(FilterOutput& out, const double* row_tolerance_factor = nullptr) noexcept;
  // H = I (nvar × nvar) in the workspace's H, written only when H does not hold it already.
  void set_identity_hessian() noexcept;
  // Divides g and the bounds of the assembled QP by a power of two near the step's velocity scale,
  // so that the solver's absolute tolerances are relative to the request (see filter()).
  void scale_problem() noexcept;
  // Recovery (src/recovery.cpp). Assembles the least-violation QP of the assembled, scaled step in
  // the workspace's Hx .. ux (sizes nvar + ns, neq, nin + ns, ns = barrier + configuration rows).
  void assemble_relaxation() noexcept;
  // Solves it, writes the slack into the workspace's slack (scaled units) and relaxes the soft rows' upper bounds in
  // uvec by it; then solves the relaxed QP with the filter's solver into its result. Returns that solve's status.
  Status solve_least_violation(int& iterations, double& solve_time_us) noexcept;
  // Writes out.slack, out.configuration_slack (real units) and the certified rates.
  void report_rows(FilterOutput& out, bool relaxed) const noexcept;
  // offset / config_offset = s − μ per row in real units (s = 0 unless relaxed).
  void set_bound_offsets(bool relaxed) noexcept;
  // Sizes the margin, slack and recovery buffers (constructor; validates relaxation_weight).
  void allocate_recovery();

  detail::BusyFlag busy_;
  SafetyFilterSettings settings_;
  std::vector<BarrierPtr> barriers_;
  int num_barrier_rows_ = 0;
  std::shared_ptr<const ConfigurationBarrierSet> configuration_;
  int num_config_rows_ = 0;
  bool weight_is_identity_ = true;
  // The range basis, the QP solvers and every work buffer (src/safety_filter_workspace.hpp), sized at
  // construction: filter() allocates nothing.
  struct Workspace;
  detail::WorkspacePtr<Workspace> ws_;
};

}  // namespace rangeguard

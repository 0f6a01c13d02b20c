#pragma once
/// \file safety_filter.hpp
/// Task-space CBF-QP safety filter with motion feasibility (paper eq. 9-11, 30).
///
///     minimize   ½ (u − u_nom)ᵀ W (u − u_nom)
///     subject to N(q)ᵀ u = 0                    (motion feasibility, by mode)
///                −∂h_i/∂x u ≤ κ_i h_i(x)        (one row per barrier row)
///                −q̇_lim ≤ J† u ≤ q̇_lim          (optional joint-rate rows)
///
/// Executed velocity in every mode: q̇* = J† u*, u_exec = J q̇*. The output reports h and
/// ḣ = ∂h/∂x u_exec, i.e. what the robot really does, not what the optimizer certified.

#include <Eigen/Core>
#include <string>
#include <vector>

#include "rangeguard/barriers.hpp"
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
  RankSettings rank;
  QpSettings qp;

  /// Throws std::invalid_argument naming the offending field and what is allowed.
  void validate() const;
};

struct SafetyFilterSettings : FilterSettings {
  FeasibilityMode mode = FeasibilityMode::RangeSpace;
};

/// Per-step output; the caller owns it. Sized by make_output(); filter() never resizes.
struct FilterOutput {
  Eigen::VectorXd u;       ///< u* (m): the optimizer's task velocity (û in mode None)
  Eigen::VectorXd qdot;    ///< q̇* = J† u* (n); zero on failure (safe fallback)
  Eigen::VectorXd u_exec;  ///< J q̇* (m): the task velocity the robot executes
  Eigen::VectorXd h;       ///< barrier values, one per barrier row, in barrier order (NaN if inputs were invalid)
  Eigen::VectorXd hdot;    ///< ∂h/∂x u_exec per barrier row
  Eigen::VectorXi barrier_active;      ///< 1 where a barrier row is active in the QP
  Eigen::VectorXi joint_limit_active;  ///< +1/−1 where an upper/lower joint-rate row is active (n, or 0 if no limits)
  Status status = Status::InvalidInput;
  int rank = 0;             ///< rank of J by the configured threshold (-1 where not computed)
  int iterations = 0;       ///< QP solver iterations
  int num_active = 0;       ///< active inequality rows of the QP
  double qp_cost = 0.0;     ///< ½ ‖u* − u_nom‖²_W
  double sigma_min = 0.0;   ///< smallest singular value of J (0 where not computed)
  double decomposition_time_us = 0.0;  ///< SVD (task space) or Hessian assembly (joint space)
  double solve_time_us = 0.0;          ///< QP solve
  double total_time_us = 0.0;          ///< whole filter() call
};

/// The task-space safety filter. Construct once; call filter() every control step.
class SafetyFilter {
 public:
  /// Throws std::invalid_argument on any configuration error (sizes, κ, W, limits, Δt bound).
  SafetyFilter(SafetyFilterSettings settings, std::vector<BarrierPtr> barriers = {});

  /// One filter step at task state x (m) with Jacobian J (m x n) and nominal u_nom (m).
  /// Never throws, allocates or prints. On InvalidInput / Infeasible / other failures,
  /// out.u = out.qdot = out.u_exec = 0 and out.status says why.
  Status filter(const Eigen::Ref<const Eigen::MatrixXd>& J, const Eigen::Ref<const Eigen::VectorXd>& x,
                const Eigen::Ref<const Eigen::VectorXd>& u_nom, FilterOutput& out) noexcept;

  /// The QP this step would solve, in the mode's own variable (u, or z for RangeSpace),
  /// without solving it. Throws std::invalid_argument on bad input (not real-time).
  QpProblem build_problem(const Eigen::Ref<const Eigen::MatrixXd>& J, const Eigen::Ref<const Eigen::VectorXd>& x,
                          const Eigen::Ref<const Eigen::VectorXd>& u_nom);

  FilterOutput make_output() const;
  const SafetyFilterSettings& settings() const { return settings_; }
  const std::vector<BarrierPtr>& barriers() const { return barriers_; }
  int num_barrier_rows() const { return num_barrier_rows_; }
  /// Decomposition of the last J passed to filter() or build_problem().
  const RangeBasis& range_basis() const { return basis_; }

 private:
  Status assemble(const Eigen::Ref<const Eigen::MatrixXd>& J, const Eigen::Ref<const Eigen::VectorXd>& x,
                  const Eigen::Ref<const Eigen::VectorXd>& u_nom) noexcept;

  SafetyFilterSettings settings_;
  std::vector<BarrierPtr> barriers_;
  int num_barrier_rows_ = 0;
  bool weight_is_identity_ = true;
  RangeBasis basis_;
  QpSolver solver_;
  QpResult result_;
  // Work memory.
  Eigen::MatrixXd G_;      // barrier gradients ∂h/∂x (rows x m)
  Eigen::VectorXd hval_;   // barrier values
  Eigen::MatrixXd H_, C_, Aeq_, WU_;
  Eigen::VectorXd g_, l_, uvec_, beq_, wun_;
  int nvar_ = 0, neq_ = 0, nin_ = 0;
};

}  // namespace rangeguard

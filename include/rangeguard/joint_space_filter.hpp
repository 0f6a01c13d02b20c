#pragma once
/// \file joint_space_filter.hpp
/// Joint-space reformulation of the filter (paper eq. 37), for comparison:
///
///     minimize   ½ ‖J q̇ − u_nom‖²_W  (+ ½ λ ‖q̇‖² if regularization λ > 0)
///     subject to −∂h_i/∂x J q̇ ≤ κ_i h_i,   −q̇_lim ≤ q̇ ≤ q̇_lim
///
/// Its Hessian JᵀWJ is singular whenever rank J < n (always for a redundant arm), which is
/// the paper's point; the built-in solver then returns NotPositiveDefinite unless a
/// regularization λ > 0 is configured.
///
/// What λ > 0 guarantees: H = JᵀWJ + λI ⪰ λI, and the solver is told so (QpSolver::set_pivot_floor(λ/2)),
/// so every Cholesky pivot above λ/2 is accepted whatever pd_tolerance says. NotPositiveDefinite can
/// then only come from rounding in forming JᵀWJ that exceeds λ/2 (about n ε ‖J‖²‖W‖, ε = 2.2e-16),
/// e.g. λ = 1e-14 with ‖J‖ ≈ 1 is solved (SolvedRegularized).
///
/// Same verification, thread rule and input reasons as SafetyFilter (safety_filter.hpp).

#include <Eigen/Core>
#include <vector>

#include "rangeguard/barriers.hpp"
#include "rangeguard/filter_settings.hpp"
#include "rangeguard/qp.hpp"

namespace rangeguard {

struct JointSpaceFilterSettings : FilterSettings {
  /// λ ≥ 0 added to the Hessian diagonal. 0 (default) = the paper's unregularized form.
  double regularization = 0.0;
};

class JointSpaceFilter {
 public:
  JointSpaceFilter(JointSpaceFilterSettings settings, std::vector<BarrierPtr> barriers = {});

  /// Same contract as SafetyFilter::filter. out.u = J q̇* = out.u_exec; out.rank = -1 and
  /// out.sigma_min = 0 (no SVD is computed). Status SolvedRegularized when λ > 0.
  Status filter(const Eigen::Ref<const Eigen::MatrixXd>& J, const Eigen::Ref<const Eigen::VectorXd>& x,
                const Eigen::Ref<const Eigen::VectorXd>& u_nom, FilterOutput& out) noexcept;

  /// Online change of the joint-velocity limits; same contract as SafetyFilter::set_joint_velocity_limit.
  Status set_joint_velocity_limit(const Eigen::Ref<const Eigen::VectorXd>& limit, InputError* error = nullptr) noexcept;

  /// The QP in q̇ without solving it. Throws std::invalid_argument on bad input.
  QpProblem build_problem(const Eigen::Ref<const Eigen::MatrixXd>& J, const Eigen::Ref<const Eigen::VectorXd>& x,
                          const Eigen::Ref<const Eigen::VectorXd>& u_nom);

  FilterOutput make_output() const;
  const JointSpaceFilterSettings& settings() const { return settings_; }
  const std::vector<BarrierPtr>& barriers() const { return barriers_; }
  int num_barrier_rows() const { return num_barrier_rows_; }

 private:
  Status assemble(const Eigen::Ref<const Eigen::MatrixXd>& J, const Eigen::Ref<const Eigen::VectorXd>& x,
                  const Eigen::Ref<const Eigen::VectorXd>& u_nom, InputError& error) noexcept;

  detail::BusyFlag busy_;
  JointSpaceFilterSettings settings_;
  std::vector<BarrierPtr> barriers_;
  int num_barrier_rows_ = 0;
  QpSolver solver_;
  QpResult result_;
  Eigen::MatrixXd G_, WJ_, H_, C_, empty_eq_;
  Eigen::VectorXd hval_, g_, l_, uvec_, empty_beq_, work_;
  int nin_ = 0;
};

}  // namespace rangeguard

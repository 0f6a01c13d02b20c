#pragma once
/// \file qp.hpp
/// Dense strictly convex QP and the built-in dual active-set solver.
///
/// The one QP form used throughout rangeguard:
///
///     minimize    ½ xᵀ H x + gᵀ x
///     subject to  A_eq x = b_eq
///                 l ≤ C x ≤ u          (entries of l, u may be ∓infinity)
///
/// with H symmetric positive definite. The solver is the dual active-set method of
/// Goldfarb and Idnani (1983): it starts from the unconstrained minimum, adds the most
/// violated constraint side, and keeps the dual iterate feasible, dropping constraints
/// when a full step would make a multiplier negative. Linear dependence among active
/// normals (duplicate rows, an equality written as two inequalities) is handled by the
/// method's partial steps. See docs/qp_solver.md.

#include <Eigen/Core>

#include "rangeguard/status.hpp"

namespace rangeguard {

/// Settings of QpSolver. Plain values; validate() throws std::invalid_argument.
struct QpSettings {
  /// Iteration limit (one iteration = one constraint added or dropped). 0 selects
  /// 3 * (n + n_eq + 2 * n_in) + 10 for each problem.
  int max_iterations = 0;
  /// A constraint side counts as violated when it is violated by more than this
  /// (absolute, in the units of the row after scaling the row to unit norm).
  double feasibility_tolerance = 1e-10;
  /// Cholesky pivots below pd_tolerance * max diagonal of H mean "not positive definite".
  double pd_tolerance = 1e-13;
  /// Try the previous solve's active set first (same sizes required, else ignored).
  bool warm_start = false;

  void validate() const;
};

/// A dense QP held by value: what build_problem() functions return.
/// Empty A_eq / C (zero rows) mean no such constraints.
struct QpProblem {
  Eigen::MatrixXd H;     ///< n x n, symmetric positive definite
  Eigen::VectorXd g;     ///< n
  Eigen::MatrixXd A_eq;  ///< n_eq x n
  Eigen::VectorXd b_eq;  ///< n_eq
  Eigen::MatrixXd C;     ///< n_in x n
  Eigen::VectorXd l;     ///< n_in, may hold -infinity
  Eigen::VectorXd u;     ///< n_in, may hold +infinity

  int num_variables() const { return static_cast<int>(g.size()); }
  int num_equalities() const { return static_cast<int>(b_eq.size()); }
  int num_inequalities() const { return static_cast<int>(l.size()); }
};

class QpSolver;

/// Output of QpSolver::solve. Storage is sized once (by QpSolver::make_result or the
/// sized constructor); accessors return views of the current problem's size.
class QpResult {
 public:
  QpResult() = default;
  QpResult(int max_variables, int max_equalities, int max_inequalities);

  /// Primal solution (n). Zero on failure.
  Eigen::VectorBlock<const Eigen::VectorXd> x() const { return x_.head(num_variables); }
  /// Multipliers of A_eq x = b_eq (n_eq), sign convention: H x + g + A_eqᵀ y + Cᵀ z = 0.
  Eigen::VectorBlock<const Eigen::VectorXd> y_eq() const { return y_eq_.head(num_equalities); }
  /// Multipliers of l ≤ Cx ≤ u (n_in): z_i > 0 at the upper side, z_i < 0 at the lower side.
  Eigen::VectorBlock<const Eigen::VectorXd> z() const { return z_.head(num_inequalities); }
  /// Active side per inequality row (n_in): +1 upper, -1 lower, 0 inactive.
  Eigen::VectorBlock<const Eigen::VectorXi> active() const { return active_.head(num_inequalities); }

  Status status = Status::InvalidInput;
  int iterations = 0;          ///< constraints added plus dropped
  int num_active = 0;          ///< active inequality rows at the solution
  double objective = 0.0;      ///< ½ xᵀHx + gᵀx at x
  double solve_time_us = 0.0;  ///< wall time of solve(), microseconds
  int num_variables = 0;
  int num_equalities = 0;
  int num_inequalities = 0;

 private:
  friend class QpSolver;
  Eigen::VectorXd x_, y_eq_, z_;
  Eigen::VectorXi active_;
};

/// Built-in dense QP solver. All work memory is allocated in the constructor;
/// solve() performs no heap allocation, never throws and never prints.
class QpSolver {
 public:
  QpSolver(int max_variables, int max_equalities, int max_inequalities, QpSettings settings = {});

  /// Solves the QP. Sizes: H n x n, g n, A_eq n_eq x n, b_eq n_eq, C n_in x n, l and u n_in,
  /// with n, n_eq, n_in at most the constructor's maxima (else InvalidInput).
  /// Non-finite H, g, A_eq, b_eq, C, NaN in l/u, or l_i > u_i give InvalidInput.
  Status solve(const Eigen::Ref<const Eigen::MatrixXd>& H, const Eigen::Ref<const Eigen::VectorXd>& g,
               const Eigen::Ref<const Eigen::MatrixXd>& A_eq, const Eigen::Ref<const Eigen::VectorXd>& b_eq,
               const Eigen::Ref<const Eigen::MatrixXd>& C, const Eigen::Ref<const Eigen::VectorXd>& l,
               const Eigen::Ref<const Eigen::VectorXd>& u, QpResult& result) noexcept;

  /// Same as above for a QpProblem.
  Status solve(const QpProblem& problem, QpResult& result) noexcept;

  /// A result sized for this solver's maxima.
  QpResult make_result() const;

  /// Forget the stored active set used by warm start.
  void reset_warm_start() noexcept;

  const QpSettings& settings() const { return settings_; }
  int max_variables() const { return max_n_; }
  int max_equalities() const { return max_eq_; }
  int max_inequalities() const { return max_in_; }

 private:
  QpSettings settings_;
  int max_n_ = 0, max_eq_ = 0, max_in_ = 0;
  // Work memory (sized in the constructor). Implementation details in qp.cpp.
  Eigen::MatrixXd L_;        // Cholesky factor of H, then J = L^-T and its QR updates
  Eigen::MatrixXd R_;        // upper-triangular factor of the active normals
  Eigen::MatrixXd N_;        // unit-scaled constraint normals (rows: eq, then ineq)
  Eigen::VectorXd bound_lo_, bound_hi_, scale_;
  Eigen::VectorXd x_, d_, z_step_, r_, u_mult_, work_, norm_;
  Eigen::VectorXi active_set_, side_, in_active_;
  Eigen::VectorXi warm_set_, warm_side_;
  int warm_count_ = -1, warm_n_ = -1, warm_eq_ = -1, warm_in_ = -1;
};

}  // namespace rangeguard

#pragma once
// SafetyFilter's work memory (not installed): the range basis, the QP solvers and results, and every
// buffer a step writes, sized once by the filter's constructor. The public header holds only a
// pointer to it (SafetyFilter::Workspace), so that it shows the API and not the buffers.
#include <Eigen/Core>

#include "rangeguard/qp.hpp"
#include "rangeguard/range_basis.hpp"
#include "rangeguard/safety_filter.hpp"

namespace rangeguard {

struct SafetyFilter::Workspace {
  /// The basis and both solvers at their sizes (safety_filter.cpp); the buffers are sized by the filter.
  Workspace(const SafetyFilterSettings& s, int barrier_rows, int configuration_rows);

  RangeBasis basis;  // decomposition of the last J (SafetyFilter::range_basis())
  QpSolver solver;
  QpResult result;
  Eigen::MatrixXd G;      // barrier gradients ∂h/∂x (rows x m)
  Eigen::VectorXd hval;   // barrier values
  Eigen::MatrixXd Gc;     // configuration gradients ∂c/∂q (config rows x n)
  Eigen::VectorXd hc;     // configuration values c(q)
  Eigen::MatrixXd H, C, Aeq, WU;  // H: storage of m × m; the QP's H is its first nvar² entries (hessian())
  Eigen::Map<const Eigen::MatrixXd> hessian() const { return {H.data(), nvar, nvar}; }
  Eigen::VectorXd g, l, uvec, beq, wun;
  Eigen::VectorXd zs;  // m: the QP's solution times velocity_scale (compute_velocities)
  Eigen::VectorXd rate_lo, rate_hi;  // n (or 0 without limits): the joint-rate rows' sides, ∓q̇_lim by default
  Eigen::VectorXd row_tol;  // rows: tolerance factors of the QP's rows for the joint-rate re-solve (1 elsewhere)
  Eigen::VectorXd wn;  // n: Jᵀ u_nom (assemble, implicit U_r)
  bool implicit_range = false;  // this step takes products with U_r through J R⁻¹ (assemble)
  int identity_n = -1;  // H's first entries hold the identity_n × identity_n identity (-1: not known)
  Eigen::MatrixXd TU, TJ;  // damped task and joint maps (m x m, n x m; first r columns used)
  Eigen::VectorXd effort;  // λ²/(σ_i² + λ²), the damping's diagonal Hessian term in the QP variable
  bool damped = false;     // this step's maps are the damped ones
  int nvar = 0, neq = 0, nin = 0;
  bool decomposed = false;
  bool basis_current = false;  // basis holds the decomposition of the J of the last call (refilter)
  double velocity_scale = 1.0;  // the QP of filter() is solved in u / velocity_scale
  double request = 0.0;         // ‖u_nom‖∞ of the step (assemble; scale_problem and recovery scale with it)
  // Sampled-data margins μ (task rows, configuration rows), real units; zero by default.
  Eigen::VectorXd margin, config_margin;
  bool has_margin = false;
  // Recovery work memory (sized at construction only with InfeasibleResponse::LeastViolation).
  Eigen::VectorXd relax_weight;  // ω per soft row (task then configuration rows)
  Eigen::VectorXd slack;         // σ per soft row, scaled units (0 unless the step was relaxed)
  Eigen::VectorXd offset, config_offset;  // s − μ per row in real units (verification)
  Eigen::MatrixXd Hx, Cx, Aeqx;
  Eigen::VectorXd gx, lx, ux, beqx;
  QpSolver relax_solver;
  QpResult relax_result;
};

}  // namespace rangeguard

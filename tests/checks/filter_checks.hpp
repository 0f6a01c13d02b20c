#pragma once
// What every filter output must satisfy, checked from the inputs alone (shared by the libFuzzer
// harnesses in fuzz/ and the million-call run in tests/million/):
//   failure status  -> the documented zero fallback (u = q̇ = u_exec = 0);
//   success status  -> finite values, u_exec = J q̇, |q̇_i| ≤ q̇_lim,i, and every barrier row's
//                      certificate −∂h/∂x · v ≤ κ h for the executed v = u_exec (the optimizer's
//                      û in the baseline mode None, which does not certify execution), relaxed by
//                      out.slack on a Relaxed step,
// each to a relative tolerance on the size of the terms involved.
#include <Eigen/Core>
#include <algorithm>
#include <cmath>
#include <vector>

#include "rangeguard/barriers.hpp"
#include "rangeguard/safety_filter.hpp"
#include "rangeguard/status.hpp"

namespace rangeguard_checks {

/// Relative tolerance of the checks ("to 1e-9 relative").
inline constexpr double kRelTol = 1e-9;
/// A joint-rate limit holds when |q̇_i| ≤ q̇_lim,i + kRelTol · max(1, q̇_lim,i): 1e-9 relative, and
/// 1e-9 rad/s (or m/s) absolute for limits below 1, far below any physical meaning; it admits the
/// rounding of q̇ = J† u for limits near zero (e.g. 1e-300 rad/s). This is the filters' documented
/// verification rule (docs/robustness.md).

struct CheckContext {
  std::vector<rangeguard::BarrierPtr> barriers;
  Eigen::VectorXd joint_velocity_limit;  // empty = none
  /// Bounds set by SafetyFilter::set_joint_velocity_bounds (both empty: ∓joint_velocity_limit).
  Eigen::VectorXd joint_velocity_lower, joint_velocity_upper;
  bool certifies_execution = true;       // false for FeasibilityMode::None
  /// Absolute slack of a certificate, in the units of ḣ: 0 (strictly relative; the million-call run)
  /// or the filters' documented verification floor τ = 1e-9 (the fuzzers, whose inputs include
  /// rows that no velocity can satisfy by less than that, e.g. a zero gradient with κh = −4e-11).
  double certificate_absolute_floor = 0.0;
};

/// nullptr if out is consistent with the contract above, else what failed.
/// The certificate's tolerance is relative to the size of the step's own terms and of the request:
/// 1e-9 · (Σ_j |∂h/∂x_j| · max(|v_j|, ‖u_nom‖∞, (|J| |q̇|)_j) + |κh|), since rounding in u is
/// relative to u_nom, and v = u_exec = J q̇ cannot be evaluated in double more accurately than
/// ε (|J| |q̇|)_j (a tiny J with a huge q̇ near a singularity: terms of 4e9 cancelling to 92);
/// plus 1e-9 · max(‖∂h/∂x‖ ‖u_nom‖∞, |κh|), a bound of the documented rule's QP-row term
/// max(τ, 10 tol_qp) ‖c_i‖ s_i (docs/robustness.md; ‖c_i‖ ≤ ‖∂h/∂x‖, s_i ≤ max(‖u_nom‖∞, |κh|/‖c_i‖)):
/// the QP holds its rows, and the equality rows that keep u in range(J), to its tolerance at the
/// row's velocity scale, and the execution through J J† drops u's part outside range(J) (found by
/// fuzz_safety_filter: equality mode, ‖u‖∞ = 5.6e9 m/s, a gradient entry of 4.7e3 outside
/// range(J), 1.5e-3 lost on κh = −6.7e5, which the filter's own verification accepts).
inline const char* check_filter_output(const CheckContext& c, const Eigen::Ref<const Eigen::MatrixXd>& J,
                                       const Eigen::Ref<const Eigen::VectorXd>& x,
                                       const Eigen::Ref<const Eigen::VectorXd>& u_nom, rangeguard::Status status,
                                       const rangeguard::FilterOutput& out) {
  using rangeguard::is_success;
  if (!is_success(status)) {
    if (out.status != status) return "out.status differs from the returned status";
    if (!out.u.isZero(0.0) || !out.qdot.isZero(0.0) || !out.u_exec.isZero(0.0)) return "failure without the zero fallback";
    return nullptr;
  }
  if (!out.u.allFinite() || !out.qdot.allFinite() || !out.u_exec.allFinite()) return "success with non-finite u, qdot or u_exec";
  if (!out.h.allFinite() || !out.hdot.allFinite()) return "success with non-finite h or hdot";
  // u_exec = J q̇ (products of finite numbers; the tolerance scales with the terms)
  const Eigen::VectorXd Jq = J * out.qdot;
  const double jq_scale = (J.cwiseAbs() * out.qdot.cwiseAbs()).maxCoeff();
  if (J.rows() > 0 && (Jq - out.u_exec).cwiseAbs().maxCoeff() > kRelTol * jq_scale + 1e-300) return "u_exec != J qdot";
  const auto& lim = c.joint_velocity_limit;
  if (lim.size() > 0)
    for (Eigen::Index i = 0; i < lim.size(); ++i)
      if (std::abs(out.qdot(i)) > lim(i) + kRelTol * std::max(1.0, lim(i))) return "joint-rate limit broken";
  const auto &lo = c.joint_velocity_lower, &hi = c.joint_velocity_upper;
  for (Eigen::Index i = 0; i < lo.size(); ++i)
    if (out.qdot(i) > hi(i) + kRelTol * std::max(1.0, std::abs(hi(i))) ||
        out.qdot(i) < lo(i) - kRelTol * std::max(1.0, std::abs(lo(i))))
      return "joint-velocity bound broken";
  const Eigen::VectorXd& v = c.certifies_execution ? out.u_exec : out.u;
  const Eigen::VectorXd jq_terms = J.cwiseAbs() * out.qdot.cwiseAbs();  // (|J| |q̇|)_j
  const int m = static_cast<int>(x.size());
  int row = 0;
  for (const auto& b : c.barriers) {
    const int k = b->num_rows();
    Eigen::VectorXd h(k);
    Eigen::MatrixXd G(k, m);
    G.setZero();
    if (!b->evaluate(x, h, G)) return "success although a barrier value is not finite";
    for (int i = 0; i < k; ++i, ++row) {
      const double lhs = -G.row(i).dot(v);
      // a Relaxed step certifies the row relaxed by its reported slack (docs/recovery.md; 0 otherwise)
      const double slack = out.slack.size() > row ? out.slack(row) : 0.0;
      if (!(slack >= 0.0) || (slack > 0.0 && status != rangeguard::Status::Relaxed)) return "slack without Relaxed";
      const double rhs = b->kappa() * h(i) + slack;
      const double request = u_nom.size() ? u_nom.cwiseAbs().maxCoeff() : 0.0;
      Eigen::VectorXd terms = v.cwiseAbs().cwiseMax(request);
      if (c.certifies_execution) terms = terms.cwiseMax(jq_terms);
      // the terms of the bound are κh and the slack, each to its own precision (a slack of 4525 on
      // κh = −4525 leaves a bound of −3e-8 that no solver output holds to better than ~1e-9 · 4525)
      const double scale = (G.row(i).cwiseAbs() * terms).sum() + std::abs(b->kappa() * h(i)) + slack;
      const double row_term = kRelTol * std::max(G.row(i).norm() * request, std::abs(b->kappa() * h(i)));
      if (lhs > rhs + kRelTol * scale + row_term + c.certificate_absolute_floor + 1e-300)
        return "barrier certificate broken";
      if (std::abs(out.h(row) - h(i)) > kRelTol * std::abs(h(i)) + 1e-300) return "reported h differs from the barrier";
    }
  }
  return nullptr;
}

}  // namespace rangeguard_checks

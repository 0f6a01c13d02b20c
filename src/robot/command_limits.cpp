// SafeVelocityController: joint acceleration and jerk limits as hard joint-velocity bounds
// (docs/command_limits.md, "In the controller"). Per step and joint, from the previous command w = q̇_{k−1}
// and acceleration a = a_{k−1}, the acceleration a' = (q̇_k − w)/Δt may take the window
//
//     max(−A, a − JΔt) ≤ a' ≤ min(A, a + JΔt)
//
// intersected with the accelerations after which the jerk limit can still bring the acceleration back to
// 0 before the velocity limit v: w + Δt F(a') ≤ v and w − Δt F(−a') ≥ −v, F(a) = a + Σ_{i≥1} max(0, a − iJΔt)
// (the velocity gained while the acceleration falls by JΔt per step). Without a jerk limit F(a) = a, and the
// box is the plain form max(−v, w + Δt max(−A, a − JΔt)) ≤ q̇ ≤ min(v, w + Δt min(A, a + JΔt)).
//
// Never empty in exact arithmetic, by induction: suppose the previous command kept |a| ≤ A and
// w + Δt S(a) ≤ v, w − Δt S(−a) ≥ −v (S(a) = F(a) − a for a ≥ 0, else 0), which holds at rest. The window is
// not empty (|a| ≤ A). Its lowest point a_lo = max(−A, a − c) (c = JΔt) meets the upper condition: for a ≤ 0,
// a_lo ≤ 0 and w + Δt a_lo ≤ w ≤ v; for a > 0, a_lo ≤ a − c and S(a) = max(0, a − c) + S(a − c), so
// w + Δt F(a_lo) ≤ w + Δt (a − c) + Δt S(a − c) ≤ w + Δt S(a) ≤ v (F increasing). Likewise its highest point meets
// the lower condition. The upper condition is a' ≤ U = F⁻¹((v − w)/Δt) with U ≥ 0 (|w| ≤ v), the lower one
// a' ≥ L ≤ 0, so [max(a_lo, L), min(a_hi, U)] is not empty, and a command in it keeps the hypothesis.
#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>
#include <string>

#include "rangeguard/robot/controller.hpp"

namespace rangeguard::robot {

namespace {
constexpr double kInf = std::numeric_limits<double>::infinity();

// The a with F(a) = T, F(a) = a + Σ_{i≥1} max(0, a − i c) (c = JΔt > 0, +inf without a jerk limit):
// on [kc, (k+1)c], F(a) = (k+1) a − c k(k+1)/2, so a = (T + c k(k+1)/2) / (k+1) with k the largest integer
// with c k(k+1)/2 ≤ T. F(a) = a for a ≤ 0.
double inverse_gain(double T, double c) noexcept {
  if (!(T > 0.0) || !(c < kInf)) return T;  // T ≤ 0, T = inf, or no jerk limit
  double k = std::floor((std::sqrt(1.0 + 8.0 * T / c) - 1.0) * 0.5);
  if (!(k >= 0.0)) k = 0.0;
  while (k > 0.0 && c * k * (k + 1.0) * 0.5 > T) k -= 1.0;  // rounding of the square root
  while (c * (k + 1.0) * (k + 2.0) * 0.5 <= T) k += 1.0;
  return (T + c * k * (k + 1.0) * 0.5) / (k + 1.0);
}

Eigen::VectorXd limit_or_inf(const Eigen::VectorXd& limit, int n) {
  return limit.size() ? limit : Eigen::VectorXd::Constant(n, kInf);
}
}  // namespace

std::vector<std::string> active_joint_names(const RobotModel& robot) {
  std::vector<std::string> names;
  for (int i : robot.joint_selection().active()) names.push_back(robot.joint_names()[i]);
  return names;
}

void SafeVelocityController::prepare_command_limits() {
  const int n = robot_.n_active();
  last_accel_.setZero(n);
  const JointCommandLimits& cl = settings_.command_limits;
  command_limited_ = !cl.empty();
  if (!command_limited_) return;
  try {
    cl.validate(n);
  } catch (const std::invalid_argument& e) {
    throw std::invalid_argument(std::string("ControllerSettings.command_limits (one entry per active joint, ") +
                                std::to_string(n) + "): " + e.what());
  }
  if (!(settings_.filter.dt > 0.0))
    throw std::invalid_argument("ControllerSettings.command_limits needs filter.dt > 0 (the period the acceleration "
                                "and jerk are taken over); allowed: dt > 0, or empty command_limits");
  cmd_accel_ = limit_or_inf(cl.acceleration, n);
  cmd_jerk_ = limit_or_inf(cl.jerk, n);
  // The rate limit in use: the filter's (+inf rows for velocity_limits = unlimited), capped by cl.velocity.
  cmd_v_ = limit_or_inf(filter_.settings().joint_velocity_limit, n).cwiseMin(limit_or_inf(cl.velocity, n));
  cmd_lo_ = -cmd_v_;
  cmd_hi_ = cmd_v_;
  brake_.setZero(n);
  brake_full_.setZero(n);
  cmd_tmp_.setZero(n);
  hb_task_.setZero(filter_.num_barrier_rows());
  hb_config_.setZero(filter_.num_configuration_rows());
}

Status SafeVelocityController::apply_command_box(const Eigen::VectorXd* speed_box) noexcept {
  const double dt = settings_.filter.dt;
  for (Eigen::Index i = 0; i < cmd_v_.size(); ++i) {
    const double v = speed_box ? std::min(cmd_v_(i), (*speed_box)(i)) : cmd_v_(i);
    const double w = last_qdot_(i), a = last_accel_(i), A = cmd_accel_(i), c = cmd_jerk_(i) * dt;
    const double alo = std::max(-A, a - c), ahi = std::min(A, a + c);
    const double U = inverse_gain((v - w) / dt, c), L = -inverse_gain((v + w) / dt, c);
    double lo = std::max(-v, w + dt * std::max(alo, L)), hi = std::min(v, w + dt * std::min(ahi, U));
    if (!(lo <= hi)) {
      // Empty only by rounding, or for a history the limits already exclude (reset_command_history, a rate
      // limit that fell below the previous command): the window within ±v, else its nearest point there.
      lo = std::max(-v, w + dt * alo);
      hi = std::min(v, w + dt * ahi);
      if (!(lo <= hi)) lo = hi = std::clamp(w + dt * std::min(std::max(0.0, alo), ahi), -v, v);
    }
    cmd_lo_(i) = lo;
    cmd_hi_(i) = hi;
    brake_(i) = std::min(std::max(0.0, lo), hi);  // the box's point closest to 0
  }
  return filter_.set_joint_velocity_bounds(cmd_lo_, cmd_hi_);
}

void SafeVelocityController::record_command(const Eigen::Ref<const Eigen::VectorXd>& qdot) noexcept {
  const double dt = settings_.filter.dt;
  if (dt > 0.0)
    for (Eigen::Index i = 0; i < qdot.size(); ++i) last_accel_(i) = (qdot(i) - last_qdot_(i)) / dt;
  last_qdot_ = qdot;
}

Status SafeVelocityController::reset_command_history(const Eigen::Ref<const Eigen::VectorXd>& qdot,
                                                     const Eigen::Ref<const Eigen::VectorXd>& accel) noexcept {
  detail::BusyGuard guard(busy_);
  if (!guard.owned()) return Status::Busy;
  const int n = robot_.n_active();
  if (qdot.size() != n || accel.size() != n || !qdot.allFinite() || !accel.allFinite()) return Status::InvalidInput;
  last_qdot_ = qdot;
  last_accel_ = accel;
  return Status::Solved;
}

}  // namespace rangeguard::robot

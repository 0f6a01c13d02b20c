#include "rangeguard/command_check.hpp"

#include <cmath>
#include <sstream>
#include <stdexcept>
#include <string>

namespace rangeguard {

const char* to_string(CommandLimitKind kind) noexcept {
  switch (kind) {
    case CommandLimitKind::Velocity: return "velocity";
    case CommandLimitKind::Acceleration: return "acceleration";
    case CommandLimitKind::Jerk: return "jerk";
  }
  return "unknown";
}

CommandLimitKind command_limit_kind_from_string(const std::string& name) {
  for (CommandLimitKind k : kAllCommandLimitKinds)
    if (name == to_string(k)) return k;
  throw std::invalid_argument("unknown command limit kind '" + name + "'; allowed: velocity, acceleration, jerk");
}

void CommandCheckSettings::validate() const {
  if (!(std::isfinite(relative_tolerance) && relative_tolerance >= 0.0)) {
    std::ostringstream s;
    s << "CommandCheckSettings.relative_tolerance = " << relative_tolerance << ": allowed are finite numbers >= 0";
    throw std::invalid_argument(s.str());
  }
  if (max_listed < -1)
    throw std::invalid_argument("CommandCheckSettings.max_listed = " + std::to_string(max_listed) +
                                ": allowed are -1 (list every violation) or a count >= 0");
}

CommandCheckResult check_commands(const Eigen::Ref<const Eigen::MatrixXd>& qdot, double dt,
                                  const JointCommandLimits& limits,
                                  const Eigen::Ref<const Eigen::VectorXd>& initial_velocity,
                                  const CommandCheckSettings& settings) {
  settings.validate();
  const Eigen::Index T = qdot.rows();
  const int n = static_cast<int>(qdot.cols());
  if (n < 1) throw std::invalid_argument("check_commands: qdot has 0 columns, expected one per joint (T x n, n >= 1)");
  if (!(std::isfinite(dt) && dt > 0.0)) {
    std::ostringstream s;
    s << "check_commands: dt = " << dt << " s: allowed are finite numbers > 0";
    throw std::invalid_argument(s.str());
  }
  try {
    limits.validate(n);
  } catch (const std::invalid_argument& e) {
    throw std::invalid_argument(std::string("check_commands: ") + e.what() + " (qdot has " + std::to_string(n) +
                                " columns)");
  }
  if (initial_velocity.size() != 0 && initial_velocity.size() != n)
    throw std::invalid_argument("check_commands: initial_velocity has " + std::to_string(initial_velocity.size()) +
                                " entries, expected " + std::to_string(n) + " (one per column of qdot) or 0 (at rest)");
  for (int i = 0; i < initial_velocity.size(); ++i)
    if (!std::isfinite(initial_velocity[i]))
      throw std::invalid_argument("check_commands: initial_velocity[" + std::to_string(i) + "] is not finite");
  for (Eigen::Index k = 0; k < T; ++k)
    for (int i = 0; i < n; ++i)
      if (!std::isfinite(qdot(k, i)))
        throw std::invalid_argument("check_commands: qdot[" + std::to_string(k) + ", " + std::to_string(i) +
                                    "] (sample " + std::to_string(k) + ", joint " + std::to_string(i) +
                                    ") is not finite");

  CommandCheckResult out;
  out.samples = static_cast<std::int64_t>(T);
  out.joints = n;
  const Eigen::VectorXd* limit[3] = {&limits.velocity, &limits.acceleration, &limits.jerk};
  for (int c = 0; c < 3; ++c) out.checked[c] = limit[c]->size() != 0;
  const double slack = 1.0 + settings.relative_tolerance;
  Eigen::VectorXd prev_v = initial_velocity.size() ? Eigen::VectorXd(initial_velocity) : Eigen::VectorXd::Zero(n);
  Eigen::VectorXd prev_a = Eigen::VectorXd::Zero(n);
  double value[3];
  for (Eigen::Index k = 0; k < T; ++k) {
    for (int i = 0; i < n; ++i) {
      value[0] = qdot(k, i);
      value[1] = (value[0] - prev_v[i]) / dt;
      value[2] = (value[1] - prev_a[i]) / dt;
      prev_v[i] = value[0];
      prev_a[i] = value[1];
      for (int c = 0; c < 3; ++c) {
        if (!out.checked[c]) continue;
        const double L = (*limit[c])[i];
        if (std::isinf(L)) continue;
        // A difference can only be NaN or inf by overflow (finite inputs): counted as a violation.
        const double ratio = std::isnan(value[c]) ? HUGE_VAL : std::abs(value[c]) / L;
        if (ratio > out.max_ratio[c]) {
          out.max_ratio[c] = ratio;
          out.max_ratio_sample[c] = static_cast<std::int64_t>(k);
          out.max_ratio_joint[c] = i;
        }
        if (std::abs(value[c]) <= L * slack) continue;
        ++out.counts[c];
        if (settings.max_listed < 0 || static_cast<std::int64_t>(out.violations.size()) < settings.max_listed)
          out.violations.push_back({static_cast<std::int64_t>(k), i, static_cast<CommandLimitKind>(c), value[c], L});
      }
    }
  }
  return out;
}

}  // namespace rangeguard

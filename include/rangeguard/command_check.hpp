#pragma once
/// \file command_check.hpp
/// Offline check of a joint-velocity command stream against JointCommandLimits: every sample and joint
/// whose velocity, acceleration or jerk exceeds its limit (docs/command_limits.md).
///
/// With q̇_k the command of sample k (k = 0 … T−1, period Δt) and q̇_{−1} the velocity before the first
/// sample (default 0: the arm at rest):
///
///     velocity      v_k = q̇_k
///     acceleration  a_k = (q̇_k − q̇_{k−1}) / Δt
///     jerk          j_k = (a_k − a_{k−1}) / Δt,       a_{−1} = 0
///
/// each per joint, for every k ≥ 0. A value exceeds its limit L when |value| > L (1 + ε), ε the relative
/// tolerance (default kCommandCheckTolerance), so that a stream built exactly at a limit passes despite
/// rounding in the differences.

#include <Eigen/Core>
#include <array>
#include <cstdint>
#include <string>
#include <vector>

#include "rangeguard/joint_command_limits.hpp"

namespace rangeguard {

/// Default relative tolerance ε of check_commands: 1e-9, far above the rounding of the differences of a
/// stream built at a limit (≈ 1e-16 |q̇| / (|Δq̇|)) and far below any violation worth reporting.
inline constexpr double kCommandCheckTolerance = 1e-9;

/// The quantity a violation is about.
enum class CommandLimitKind : int {
  Velocity = 0,
  Acceleration = 1,
  Jerk = 2,
};
inline constexpr std::array<CommandLimitKind, 3> kAllCommandLimitKinds = {
    CommandLimitKind::Velocity, CommandLimitKind::Acceleration, CommandLimitKind::Jerk};
/// "velocity", "acceleration", "jerk".
const char* to_string(CommandLimitKind kind) noexcept;
/// Parses those names; throws std::invalid_argument otherwise.
CommandLimitKind command_limit_kind_from_string(const std::string& name);

struct CommandCheckSettings {
  /// ε ≥ 0, finite (see the file comment). Default kCommandCheckTolerance.
  double relative_tolerance = kCommandCheckTolerance;
  /// At most this many violations are listed in CommandCheckResult::violations (≥ 0; −1 = all). The counts
  /// and worst ratios always cover every sample.
  std::int64_t max_listed = -1;

  /// Throws std::invalid_argument naming the field and what is allowed.
  void validate() const;
};

/// One sample and joint over one limit.
struct CommandViolation {
  std::int64_t sample = 0;  ///< k, 0-based row of the stream
  int joint = 0;            ///< i, 0-based column
  CommandLimitKind kind = CommandLimitKind::Velocity;
  double value = 0.0;  ///< v_k, a_k or j_k of that joint (signed; rad/s, rad/s², rad/s³)
  double limit = 0.0;  ///< L_i (> 0)
};

struct CommandCheckResult {
  std::int64_t samples = 0;  ///< T
  int joints = 0;            ///< n
  /// Violations in sample order, then joint, then kind (velocity, acceleration, jerk); at most
  /// CommandCheckSettings::max_listed of them.
  std::vector<CommandViolation> violations;
  /// Violations per kind (index: int(CommandLimitKind)), every sample counted.
  std::array<std::int64_t, 3> counts{};
  /// max over samples and joints of |value| / L per kind (0 for a kind without limits or samples);
  /// > 1 + ε where a violation is. With its sample and joint (−1 when 0).
  std::array<double, 3> max_ratio{};
  std::array<std::int64_t, 3> max_ratio_sample{{-1, -1, -1}};
  std::array<int, 3> max_ratio_joint{{-1, -1, -1}};
  /// Whether the kind was checked (its limit vector was not empty).
  std::array<bool, 3> checked{};

  std::int64_t count(CommandLimitKind kind) const noexcept { return counts[static_cast<int>(kind)]; }
  std::int64_t total() const noexcept { return counts[0] + counts[1] + counts[2]; }
  /// No violation of any kind.
  bool ok() const noexcept { return total() == 0; }
  /// True when violations were left out of the list (max_listed).
  bool truncated() const noexcept { return static_cast<std::int64_t>(violations.size()) < total(); }
};

/// Checks the command stream qdot (T × n: one sample per row, rad/s) with period dt (s, finite, > 0)
/// against limits (validated for n joints). initial_velocity: q̇_{−1} (n entries), or empty = 0 (at rest).
/// T = 0 is allowed (nothing to check). Throws std::invalid_argument, naming the argument and what is
/// allowed, for a non-finite qdot or initial velocity (with the sample and joint), wrong sizes, a bad dt,
/// limits or settings.
CommandCheckResult check_commands(const Eigen::Ref<const Eigen::MatrixXd>& qdot, double dt,
                                  const JointCommandLimits& limits,
                                  const Eigen::Ref<const Eigen::VectorXd>& initial_velocity = Eigen::VectorXd(),
                                  const CommandCheckSettings& settings = {});

}  // namespace rangeguard

#pragma once
/// \file joint_command_limits.hpp
/// Per-joint limits of a joint-velocity command stream (velocity, acceleration, jerk) as data, and a
/// reader for MoveIt's joint_limits.yaml layout (docs/command_limits.md).
///
/// Units: velocity rad/s (m/s for prismatic joints), acceleration rad/s², jerk rad/s³.

#include <Eigen/Core>
#include <string>
#include <vector>

namespace rangeguard {

/// What a joint-velocity command stream must respect, per joint. An empty vector means "no limit of
/// that kind" (the checker does not compute it); otherwise it has one entry per joint, each > 0 or
/// +inf (+inf: that joint has no limit of that kind, e.g. a MoveIt joint with has_jerk_limits: false).
/// NaN, 0 and negative entries are refused: a limit of 0 would forbid any motion, and its sign is not
/// a direction (the limits are symmetric, |q̇_i| ≤ velocity_i).
struct JointCommandLimits {
  Eigen::VectorXd velocity;      ///< |q̇_i| ≤ velocity_i, rad/s
  Eigen::VectorXd acceleration;  ///< |q̈_i| ≤ acceleration_i, rad/s²
  Eigen::VectorXd jerk;          ///< |d³q_i/dt³| ≤ jerk_i, rad/s³

  /// Throws std::invalid_argument naming the field, the entry and what is allowed: each non-empty
  /// vector has exactly n entries (n ≥ 1), each > 0 or +inf.
  void validate(int n) const;
  /// True when every vector is empty (nothing to check).
  bool empty() const noexcept { return velocity.size() == 0 && acceleration.size() == 0 && jerk.size() == 0; }
};

/// Options of the joint_limits.yaml reader.
struct JointLimitsFileOptions {
  /// Joints in the file that are not in joint_names: false (default) refuses them with an error naming
  /// them; true skips them (e.g. a gripper's finger joints in a whole-robot file).
  bool allow_unlisted_joints = false;
};

/// Reads the MoveIt joint_limits.yaml layout from YAML text:
///
///     default_velocity_scaling_factor: 0.1      # top-level scaling factors: accepted, ignored
///     joint_limits:
///       panda_joint1:
///         has_velocity_limits: true
///         max_velocity: 2.175
///         has_acceleration_limits: true
///         max_acceleration: 15.0
///         has_jerk_limits: true
///         max_jerk: 7500.0
///
/// Per kind K (velocity, acceleration, jerk): `has_K_limits: true` needs `max_K` (a number > 0, or
/// .inf); `has_K_limits: false` gives +inf for that joint (`max_K`, if present, is not used);
/// `max_K` without `has_K_limits` is an error (MoveIt would ignore it silently). A kind that no
/// joint limits is an empty vector in the result; a kind some joints limit gives +inf for the others.
/// MoveIt's other per-joint keys (position, effort, soft limits, angle_wraparound) are accepted and
/// ignored; `has_deceleration_limits: true` is refused (the acceleration limit applies to both signs);
/// any other key is an error. The result follows the order of joint_names; every joint named
/// there must be in the file.
///
/// The YAML subset read: block mappings by indentation (spaces), `key: value` scalars (plain, 'single'
/// or "double" quoted), `#` comments, a leading `---`. Anything else (sequences, flow collections,
/// anchors, tags, multi-line scalars, tabs, duplicate keys) is refused. Errors are std::invalid_argument
/// with "SOURCE:LINE: what is wrong" (SOURCE: the `source` argument, a file's path for load_joint_limits_yaml).
JointCommandLimits parse_joint_limits_yaml(const std::string& text, const std::vector<std::string>& joint_names,
                                           const std::string& source = "<string>",
                                           const JointLimitsFileOptions& options = {});

/// The same from a file (std::invalid_argument also when it cannot be read; the path is the source).
JointCommandLimits load_joint_limits_yaml(const std::string& path, const std::vector<std::string>& joint_names,
                                          const JointLimitsFileOptions& options = {});

}  // namespace rangeguard

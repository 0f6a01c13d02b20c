#pragma once
/// \file link_points.hpp
/// Points fixed on links (centres of collision spheres) and what the configuration barriers of
/// the core (rangeguard/configuration_barriers.hpp) read from them each step: world positions
/// (3 × P) and linear Jacobians (3P × n_active, active columns only). Also the factory of the
/// joint position limits of a robot (its URDF limits, active joints).

#include <Eigen/Core>
#include <memory>
#include <string>
#include <vector>

#include "rangeguard/configuration_barriers.hpp"
#include "rangeguard/robot/robot_model.hpp"
#include "rangeguard/status.hpp"

namespace rangeguard::robot {

/// A point fixed in a frame: offset in the frame's axes, m. name: default "<frame>:<index>".
struct LinkPoint {
  std::string frame;
  Eigen::Vector3d offset = Eigen::Vector3d::Zero();
  std::string name;
};

class LinkPoints {
 public:
  /// Resolves every frame on robot. Throws if a frame is unknown (listing the frames), an offset
  /// is not finite or names repeat.
  LinkPoints(const RobotModel& robot, std::vector<LinkPoint> points);

  /// Number of points P.
  int size() const noexcept { return static_cast<int>(points_.size()); }
  const std::vector<LinkPoint>& points() const noexcept { return points_; }
  /// Index of a point by name (what LinkSphere::point refers to). Throws, listing the names.
  int index(const std::string& name) const;
  /// The collision sphere of radius (m, >= 0) centred at the point named `name`: LinkSphere{index(name),
  /// radius}, for the configuration barriers. Throws, listing the names.
  LinkSphere sphere(const std::string& name, double radius) const { return LinkSphere{index(name), radius}; }

  /// positions (3 × P, world, m) and jacobians (3P × n_active, rows 3i..3i+2 = ∂p_i/∂q_active)
  /// at the last robot.update(data, q).
  Status evaluate(const RobotModel& robot, RobotData& data, Eigen::Ref<Eigen::Matrix3Xd> positions,
                  Eigen::Ref<Eigen::MatrixXd> jacobians) const noexcept;
  /// positions alone (3 × P, world, m) at the last robot.update() or update_positions().
  Status positions(const RobotModel& robot, const RobotData& data, Eigen::Ref<Eigen::Matrix3Xd> positions) const noexcept;

 private:
  std::shared_ptr<const RobotModel> robot_;
  std::vector<LinkPoint> points_;
  std::vector<int> frame_ids_;
};

/// Joint position limits of the robot's active joints from its URDF, with a margin (rad or m).
/// Throws (from JointPositionLimits) if a limit is not finite or the margin closes a range.
std::shared_ptr<JointPositionLimits> make_joint_position_limits(const RobotModel& robot, double margin, double kappa,
                                                                std::string name = "joint_position_limits");

}  // namespace rangeguard::robot

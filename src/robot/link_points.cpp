#include "rangeguard/robot/link_points.hpp"

#include <set>
#include <stdexcept>
#include <utility>

#include "names.hpp"

namespace rangeguard::robot {

using detail::join_names;

LinkPoints::LinkPoints(const RobotModel& robot, std::vector<LinkPoint> points)
    : robot_(std::make_shared<const RobotModel>(robot)), points_(std::move(points)) {
  std::set<std::string> seen;
  for (std::size_t i = 0; i < points_.size(); ++i) {
    LinkPoint& p = points_[i];
    frame_ids_.push_back(robot.frame_id(p.frame));  // throws, listing the frames
    if (!p.offset.allFinite())
      throw std::invalid_argument("link point " + std::to_string(i) + " on frame '" + p.frame +
                                  "': offset must be finite (m, frame axes)");
    if (p.name.empty()) p.name = p.frame + ":" + std::to_string(i);
    if (!seen.insert(p.name).second)
      throw std::invalid_argument("link point name '" + p.name + "' is used twice; allowed: unique names");
  }
}

int LinkPoints::index(const std::string& name) const {
  std::vector<std::string> names;
  for (std::size_t i = 0; i < points_.size(); ++i) {
    if (points_[i].name == name) return static_cast<int>(i);
    names.push_back(points_[i].name);
  }
  throw std::invalid_argument("no link point '" + name + "'; link points: " + join_names(names));
}

Status LinkPoints::evaluate(const RobotModel& robot, RobotData& data, Eigen::Ref<Eigen::Matrix3Xd> positions,
                            Eigen::Ref<Eigen::MatrixXd> jacobians) const noexcept {
  const Eigen::Index P = size();
  if (!robot.same_model(*robot_) || positions.cols() != P || jacobians.rows() != 3 * P ||
      jacobians.cols() != robot.n_active())
    return Status::InvalidInput;
  for (Eigen::Index i = 0; i < P; ++i) {
    Eigen::Vector3d p;
    const Status st = robot.point_jacobian(data, frame_ids_[static_cast<std::size_t>(i)],
                                           points_[static_cast<std::size_t>(i)].offset, p, jacobians.middleRows(3 * i, 3),
                                           true);
    if (st != Status::Solved) return st;
    positions.col(i) = p;
  }
  return Status::Solved;
}

Status LinkPoints::positions(const RobotModel& robot, const RobotData& data,
                             Eigen::Ref<Eigen::Matrix3Xd> positions) const noexcept {
  const Eigen::Index P = size();
  if (!robot.same_model(*robot_) || positions.cols() != P) return Status::InvalidInput;
  for (Eigen::Index i = 0; i < P; ++i) {
    Eigen::Matrix3d R;
    Eigen::Vector3d t;
    const Status st = robot.frame_pose(data, frame_ids_[static_cast<std::size_t>(i)], R, t);
    if (st != Status::Solved) return st;
    positions.col(i) = t + R * points_[static_cast<std::size_t>(i)].offset;
  }
  return Status::Solved;
}

std::shared_ptr<JointPositionLimits> make_joint_position_limits(const RobotModel& robot, double margin, double kappa,
                                                                std::string name) {
  const JointSelection& sel = robot.joint_selection();
  Eigen::VectorXd lower(sel.n_active()), upper(sel.n_active());
  sel.select(robot.lower_limits(), lower);
  sel.select(robot.upper_limits(), upper);
  return std::make_shared<JointPositionLimits>(std::move(lower), std::move(upper), margin, kappa, std::move(name));
}

}  // namespace rangeguard::robot

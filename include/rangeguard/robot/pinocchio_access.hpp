#pragma once
/// \file pinocchio_access.hpp
/// The Pinocchio objects behind a RobotModel / RobotData, for users who need more than this
/// layer offers (dynamics, other algorithms). Including this header pulls in Pinocchio's
/// multibody headers; robot_model.hpp does not.

#include <pinocchio/multibody.hpp>

#include "rangeguard/robot/robot_model.hpp"

namespace rangeguard::robot {

/// The Pinocchio model (every joint of the URDF).
const pinocchio::Model& pinocchio_model(const RobotModel& robot) noexcept;
/// The Pinocchio data; after RobotModel::update() it holds oMi, oMf and the joint Jacobians.
pinocchio::Data& pinocchio_data(RobotData& data) noexcept;

}  // namespace rangeguard::robot

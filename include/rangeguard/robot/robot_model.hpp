#pragma once
/// \file robot_model.hpp
/// Kinematics of any fixed-base URDF arm through Pinocchio, with Pinocchio's Model/Data split:
/// a RobotModel is immutable after construction (and may be shared between threads), a RobotData
/// is the work memory of one user (one control loop), sized once by RobotModel::make_data().
///
/// Joints. The URDF's movable joints are split into
///   * controlled joints (the arm), by name and in the order of the arm vector q ∈ Rⁿ; each must
///     be a 1-DoF joint (revolute or prismatic). Default: every 1-DoF joint, in Pinocchio's
///     depth-first order;
///   * fixed joints: every other joint of Pinocchio's configuration (grippers, fingers, ...), held
///     at a value given by name, else at Pinocchio's neutral configuration clipped into the joint
///     limits;
///   * locked joints: controlled joints the filter may not move (failed, braked). They stay in q
///     (and in every Jacobian of this layer, which has n columns); joint_selection() removes
///     their columns for the filter.
/// Limits: lower_limits(), upper_limits() (rad or m) and velocity_limits() (rad/s or m/s) are the
/// URDF's, for the controlled joints. The velocity limits apply by default in the layers above
/// (docs/robot_layer.md): running without them is an explicit choice there.
///
/// Conventions (the same as Python's rangeguard.robot):
///   * frame poses are world placements (rotation R, translation p);
///   * frame Jacobians are 6 × n with rows [v; ω] (linear first, Pinocchio's order) and one
///     column per controlled joint, in the reference frame asked for (default LocalWorldAligned:
///     the velocity of the frame origin and the angular velocity, both in world axes);
///   * units: rad and m, rad/s and m/s.
///
/// Per step: update(data, q) runs forward kinematics, the joint Jacobians and the frame
/// placements at q; the other per-step calls read what it computed. All per-step calls are
/// noexcept, allocate nothing and return a Status (InvalidInput on wrong sizes, a non-finite q,
/// a data object made by another model, an unknown frame index, or data never updated).
/// Construction throws std::invalid_argument naming what is wrong and what is allowed.
///
/// Pinocchio stays out of this header: include rangeguard/robot/pinocchio_access.hpp to reach
/// the underlying pinocchio::Model / pinocchio::Data.

#include <Eigen/Core>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include "rangeguard/robot/joint_selection.hpp"
#include "rangeguard/status.hpp"

namespace rangeguard::robot {

/// Pinocchio's reference frames, with Pinocchio's numbering.
enum class ReferenceFrame : int {
  World = 0,              ///< spatial twist: velocity of the point at the world origin, world axes
  Local = 1,              ///< body twist: frame origin, frame axes
  LocalWorldAligned = 2,  ///< frame origin, world axes (the default of this layer)
};

/// How a robot is made from its URDF.
struct RobotModelSettings {
  /// Controlled joints, in the order of q. Empty: every 1-DoF joint in Pinocchio's order.
  std::vector<std::string> joints;
  /// Positions (rad or m) of non-controlled 1-DoF joints, by name.
  std::map<std::string, double> fixed_joint_positions;
  /// Controlled joints the filter may not move, by name.
  std::vector<std::string> locked_joints;
};

class RobotData;

class RobotModel {
 public:
  /// Loads a URDF file. Throws std::invalid_argument if the file does not exist, does not
  /// parse, or the settings do not fit the model.
  static RobotModel from_urdf_file(const std::string& path, const RobotModelSettings& settings = {});
  /// Loads a URDF given as an XML string (source_name is used in messages).
  static RobotModel from_urdf_string(const std::string& xml, const RobotModelSettings& settings = {},
                                     const std::string& source_name = "<urdf string>");

  /// Work memory for this model, everything sized here.
  RobotData make_data() const;

  // ------------------------------------------------------------------ sizes, names, limits
  /// Number of controlled joints n.
  int nq() const noexcept;
  /// Number of active (controlled and not locked) joints.
  int n_active() const noexcept;
  /// Size of Pinocchio's configuration and tangent vectors (all joints of the URDF).
  int full_nq() const noexcept;
  int full_nv() const noexcept;
  const std::vector<std::string>& joint_names() const noexcept;
  /// Every 1-DoF joint of the URDF, in Pinocchio's order (what may be controlled).
  const std::vector<std::string>& movable_joint_names() const noexcept;
  const std::map<std::string, double>& fixed_joint_positions() const noexcept;
  const std::vector<std::string>& locked_joint_names() const noexcept;
  /// Source the model was loaded from (a path or the string's source_name).
  const std::string& source() const noexcept;

  /// URDF position limits of the controlled joints (n), rad or m.
  const Eigen::VectorXd& lower_limits() const noexcept;
  const Eigen::VectorXd& upper_limits() const noexcept;
  /// URDF velocity limits of the controlled joints (n), rad/s or m/s.
  const Eigen::VectorXd& velocity_limits() const noexcept;

  /// Active/locked split of the controlled joints (from settings.locked_joints).
  const JointSelection& joint_selection() const noexcept;
  /// Another selection of locked joints by name. Throws if a name is not a controlled joint.
  JointSelection make_joint_selection(const std::vector<std::string>& locked_names) const;

  /// 0-based position of a controlled joint in q. Throws, listing the controlled joints.
  int joint_index(const std::string& name) const;
  bool has_frame(const std::string& name) const;
  /// Pinocchio frame index of a frame (link, joint or fixed-joint frame) by name. Throws,
  /// listing the frames of the model.
  int frame_id(const std::string& name) const;
  const std::vector<std::string>& frame_names() const noexcept;
  int num_frames() const noexcept;

  // ------------------------------------------------------------------ configurations
  /// Neutral arm configuration (Pinocchio's neutral, clipped into the limits), n.
  Eigen::VectorXd neutral() const;
  /// Full Pinocchio configuration (full_nq) with the controlled joints set from q (n) and the
  /// others at their fixed values.
  Status full_configuration(const Eigen::Ref<const Eigen::VectorXd>& q, Eigen::Ref<Eigen::VectorXd> q_full) const noexcept;
  /// Arm configuration (n) from a full Pinocchio configuration.
  Status arm_configuration(const Eigen::Ref<const Eigen::VectorXd>& q_full, Eigen::Ref<Eigen::VectorXd> q) const noexcept;

  // ------------------------------------------------------------------ per step
  /// Forward kinematics, joint Jacobians and frame placements at q (n).
  Status update(RobotData& data, const Eigen::Ref<const Eigen::VectorXd>& q) const noexcept;
  /// Forward kinematics and frame placements only (no Jacobians) at q (n): frame_pose() and the tasks'
  /// value() work after it; the Jacobian functions return InvalidInput until the next update().
  Status update_positions(RobotData& data, const Eigen::Ref<const Eigen::VectorXd>& q) const noexcept;
  /// World placement of a frame at the last update (rotation 3 × 3, translation m).
  Status frame_pose(const RobotData& data, int frame, Eigen::Matrix3d& rotation,
                    Eigen::Vector3d& translation) const noexcept;
  /// Frame Jacobian (6 × n), rows [v; ω], one column per controlled joint.
  Status frame_jacobian(RobotData& data, int frame, ReferenceFrame reference, Eigen::Ref<Eigen::MatrixXd> J) const noexcept;
  /// Same, only the active (non-locked) columns: 6 × n_active.
  Status frame_jacobian_active(RobotData& data, int frame, ReferenceFrame reference,
                               Eigen::Ref<Eigen::MatrixXd> J) const noexcept;
  /// World position of a point fixed in a frame (offset in frame axes, m) and its linear
  /// Jacobian ∂p/∂q, 3 × n (columns = controlled joints) or 3 × n_active (active_columns).
  Status point_jacobian(RobotData& data, int frame, const Eigen::Vector3d& offset, Eigen::Vector3d& position,
                        Eigen::Ref<Eigen::MatrixXd> J, bool active_columns = false) const noexcept;

  /// True if both refer to the same loaded model (copies of a RobotModel share it).
  bool same_model(const RobotModel& other) const noexcept { return impl_ == other.impl_; }

  struct Impl;
  const Impl& impl() const noexcept { return *impl_; }

 private:
  explicit RobotModel(std::shared_ptr<const Impl> impl) : impl_(std::move(impl)) {}
  std::shared_ptr<const Impl> impl_;
};

/// Work memory of a RobotModel: Pinocchio's Data, the full configuration and a full-size frame
/// Jacobian buffer. Made by RobotModel::make_data(); movable, not copyable. A data keeps its model's
/// implementation alive (shared ownership), so data used after its RobotModel object was destroyed is
/// still recognised as that model's, and data of any other model is refused (InvalidInput).
class RobotData {
 public:
  struct Impl;
  /// Takes the work memory RobotModel::make_data() prepared. Impl is defined only inside the robot
  /// library, so no other code can make one (use make_data()); throws std::invalid_argument if impl
  /// is empty.
  explicit RobotData(std::unique_ptr<Impl> impl);
  RobotData(RobotData&&) noexcept;
  RobotData& operator=(RobotData&&) noexcept;
  ~RobotData();
  RobotData(const RobotData&) = delete;
  RobotData& operator=(const RobotData&) = delete;

  /// True once update() succeeded.
  bool updated() const noexcept;
  /// Controlled configuration q (n) of the last successful update.
  const Eigen::VectorXd& q() const noexcept;

  Impl& impl() noexcept { return *impl_; }
  const Impl& impl() const noexcept { return *impl_; }

 private:
  std::unique_ptr<Impl> impl_;
};

}  // namespace rangeguard::robot

#pragma once
/// \file tasks.hpp
/// Task models: what the safety filter sees as the task vector x (m) and its Jacobian
/// J = ∂x/∂q (m × n, one column per controlled joint), so that ẋ = J q̇. The exact semantics of
/// Python's rangeguard.tasks (the reference the Python per-step logs are reproduced against):
///
/// PositionTask(frame)  (m = 3)
///     x = p, the world position of the frame origin (m); J = linear rows of the
///     LocalWorldAligned frame Jacobian.
/// PoseTask(frame, R_ref)  (m = 6)
///     x = [p; φ], φ = log(R_refᵀ R) the exponential coordinates (rad) of the orientation
///     relative to a fixed reference rotation (choose it near the orientations the task visits,
///     so that ‖φ‖ stays well below π). With R = R_ref exp(φ) and ω_b = Rᵀ ω,
///     φ̇ = J_r⁻¹(φ) ω_b (paper IV-G), so J = [J_v; J_r⁻¹(φ) Rᵀ J_ω].
/// StackedTask([t1, t2, ...])  (m = Σ m_i)
///     The augmented task: blocks of x and J in order; offset() gives where each starts.
///
/// Task error: error(x_d, x) is the coordinate velocity that moves x toward x_d along the
/// shortest path in unit time: x_d − x for positions, J_r⁻¹(φ) log(Rᵀ R_d) for orientations.
/// The nominal law is u_nom = ẋ_d + K · error(x_d, x).
///
/// A task resolves its frame on a RobotModel at construction (unknown names throw, listing the
/// frames) and evaluates on that model only. evaluate() reads the kinematics of the last
/// RobotModel::update(data, q); it is noexcept, allocation-free and returns a Status.

#include <Eigen/Core>
#include <memory>
#include <string>
#include <vector>

#include "rangeguard/robot/robot_model.hpp"
#include "rangeguard/status.hpp"

namespace rangeguard::robot {

/// A named block of the task vector, e.g. {"position", 0, 3}.
struct TaskBlock {
  std::string name;
  int offset = 0;
  int size = 0;
};

class Task {
 public:
  Task(std::string name, int dim);
  virtual ~Task() = default;

  const std::string& name() const noexcept { return name_; }
  /// Task dimension m.
  int dim() const noexcept { return dim_; }
  /// Number of controlled joints n of the robot the task was built for (columns of J).
  int nq() const noexcept { return nq_; }

  /// x (m) and J (m × n) at the configuration of the last robot.update(data, q).
  virtual Status evaluate(const RobotModel& robot, RobotData& data, Eigen::Ref<Eigen::VectorXd> x,
                          Eigen::Ref<Eigen::MatrixXd> J) const noexcept = 0;
  /// x (m) alone at the configuration of the last robot.update() or update_positions(). The default
  /// returns InvalidInput (a task without it is evaluated with evaluate() after a full update()).
  virtual Status value(const RobotModel& robot, const RobotData& data, Eigen::Ref<Eigen::VectorXd> x) const noexcept;
  /// Coordinate error toward x_desired (m); x_d − x for Euclidean tasks.
  virtual Status error(const Eigen::Ref<const Eigen::VectorXd>& x_desired, const Eigen::Ref<const Eigen::VectorXd>& x,
                       Eigen::Ref<Eigen::VectorXd> e) const noexcept;
  /// Named blocks of x.
  virtual std::vector<TaskBlock> blocks() const = 0;
  /// "position", "pose", "stack".
  virtual const char* kind() const noexcept = 0;

  /// True if this task was built on (a copy of) robot.
  bool built_for(const RobotModel& robot) const noexcept { return robot_ && robot.same_model(*robot_); }
  /// True if both tasks were built on the same robot model.
  bool same_robot(const Task& other) const noexcept {
    return robot_ && other.robot_ && robot_->same_model(*other.robot_);
  }

 protected:
  void bind(const RobotModel& robot);
  /// Binds to the robot model of another task.
  void adopt_robot(const Task& other);
  /// Size and model checks shared by evaluate() implementations.
  bool can_evaluate(const RobotModel& robot, const RobotData& data, const Eigen::Ref<Eigen::VectorXd>& x,
                    const Eigen::Ref<Eigen::MatrixXd>& J) const noexcept;
  /// The same for value() (no Jacobian; an update_positions() is enough).
  bool can_read(const RobotModel& robot, const RobotData& data, const Eigen::Ref<Eigen::VectorXd>& x) const noexcept;

  /// World rotation R and position p (m) of a frame: what the frame tasks start from.
  struct FramePose {
    Eigen::Matrix3d R;
    Eigen::Vector3d p;
  };
  /// The pose of frame frame_id at the last update: InvalidInput unless `checks_passed` (the caller's
  /// can_evaluate() or can_read()), else RobotModel::frame_pose's status.
  static Status frame_pose(bool checks_passed, const RobotModel& robot, const RobotData& data, int frame_id,
                           FramePose& pose) noexcept;

 private:
  std::string name_;
  int dim_;
  int nq_ = 0;
  std::shared_ptr<const RobotModel> robot_;
};

using TaskPtr = std::shared_ptr<const Task>;

/// World position of a frame origin (m = 3).
class PositionTask final : public Task {
 public:
  /// name: default the frame name.
  PositionTask(const RobotModel& robot, const std::string& frame, std::string name = "");
  Status evaluate(const RobotModel& robot, RobotData& data, Eigen::Ref<Eigen::VectorXd> x,
                  Eigen::Ref<Eigen::MatrixXd> J) const noexcept override;
  Status value(const RobotModel& robot, const RobotData& data, Eigen::Ref<Eigen::VectorXd> x) const noexcept override;
  std::vector<TaskBlock> blocks() const override { return {{"position", 0, 3}}; }
  const char* kind() const noexcept override { return "position"; }
  const std::string& frame() const noexcept { return frame_; }
  int frame_id() const noexcept { return frame_id_; }

 private:
  std::string frame_;
  int frame_id_;
};

/// The coordinate maps of a pose task, which depend only on its reference rotation R_ref (no
/// robot): x = [p; φ] with φ = log(R_refᵀ R). PoseTask holds one; it is also usable alone (the
/// Python PoseTask computes errors of a task not yet bound to a robot with it).
class PoseCoordinates {
 public:
  /// reference_rotation: a rotation matrix (RᵀR = I to 1e-8, det > 0); throws
  /// std::invalid_argument otherwise, naming `owner` (e.g. "PoseTask 'ee'").
  explicit PoseCoordinates(const Eigen::Matrix3d& reference_rotation = Eigen::Matrix3d::Identity(),
                           const std::string& owner = "PoseCoordinates");

  /// x = [p; log(R_refᵀ R)] of a world pose.
  Eigen::Matrix<double, 6, 1> coordinates(const Eigen::Vector3d& position, const Eigen::Matrix3d& rotation) const noexcept;
  /// World rotation R = R_ref exp(φ) of task coordinates x (6).
  Eigen::Matrix3d rotation(const Eigen::Ref<const Eigen::VectorXd>& x) const noexcept;
  /// ẋ (6) for an origin velocity v and angular velocity ω, both in world axes (IV-G).
  Eigen::Matrix<double, 6, 1> twist_to_rate(const Eigen::Ref<const Eigen::VectorXd>& x, const Eigen::Vector3d& v,
                                            const Eigen::Vector3d& omega) const noexcept;
  /// Geodesic rotation error log(Rᵀ R_d) (3), rad.
  Eigen::Vector3d rotation_error(const Eigen::Ref<const Eigen::VectorXd>& x_desired,
                                 const Eigen::Ref<const Eigen::VectorXd>& x) const noexcept;
  /// e = [x_d,p − x_p; J_r⁻¹(φ) log(Rᵀ R_d)] (6). InvalidInput on sizes ≠ 6 or a non-finite e.
  Status error(const Eigen::Ref<const Eigen::VectorXd>& x_desired, const Eigen::Ref<const Eigen::VectorXd>& x,
               Eigen::Ref<Eigen::VectorXd> e) const noexcept;

  const Eigen::Matrix3d& reference_rotation() const noexcept { return reference_rotation_; }

 private:
  Eigen::Matrix3d reference_rotation_;
};

/// 6-D pose [world position; exponential coordinates of R_refᵀ R] (m = 6).
class PoseTask final : public Task {
 public:
  /// reference_rotation: a rotation matrix (RᵀR = I to 1e-8, det > 0); throws otherwise.
  PoseTask(const RobotModel& robot, const std::string& frame,
           const Eigen::Matrix3d& reference_rotation = Eigen::Matrix3d::Identity(), std::string name = "");
  Status evaluate(const RobotModel& robot, RobotData& data, Eigen::Ref<Eigen::VectorXd> x,
                  Eigen::Ref<Eigen::MatrixXd> J) const noexcept override;
  Status value(const RobotModel& robot, const RobotData& data, Eigen::Ref<Eigen::VectorXd> x) const noexcept override;
  /// [x_d,p − x_p; J_r⁻¹(φ) log(Rᵀ R_d)].
  Status error(const Eigen::Ref<const Eigen::VectorXd>& x_desired, const Eigen::Ref<const Eigen::VectorXd>& x,
               Eigen::Ref<Eigen::VectorXd> e) const noexcept override {
    return coordinates_.error(x_desired, x, e);
  }
  std::vector<TaskBlock> blocks() const override { return {{"position", 0, 3}, {"orientation", 3, 3}}; }
  const char* kind() const noexcept override { return "pose"; }

  /// x = [p; log(R_refᵀ R)] of a world pose.
  Eigen::Matrix<double, 6, 1> coordinates(const Eigen::Vector3d& position, const Eigen::Matrix3d& rotation) const noexcept {
    return coordinates_.coordinates(position, rotation);
  }
  /// World rotation R = R_ref exp(φ) of task coordinates x (6).
  Eigen::Matrix3d rotation(const Eigen::Ref<const Eigen::VectorXd>& x) const noexcept { return coordinates_.rotation(x); }
  /// ẋ (6) for an origin velocity v and angular velocity ω, both in world axes (IV-G).
  Eigen::Matrix<double, 6, 1> twist_to_rate(const Eigen::Ref<const Eigen::VectorXd>& x, const Eigen::Vector3d& v,
                                            const Eigen::Vector3d& omega) const noexcept {
    return coordinates_.twist_to_rate(x, v, omega);
  }
  /// Geodesic rotation error log(Rᵀ R_d) (3), rad.
  Eigen::Vector3d rotation_error(const Eigen::Ref<const Eigen::VectorXd>& x_desired,
                                 const Eigen::Ref<const Eigen::VectorXd>& x) const noexcept {
    return coordinates_.rotation_error(x_desired, x);
  }

  const std::string& frame() const noexcept { return frame_; }
  int frame_id() const noexcept { return frame_id_; }
  const Eigen::Matrix3d& reference_rotation() const noexcept { return coordinates_.reference_rotation(); }
  const PoseCoordinates& pose_coordinates() const noexcept { return coordinates_; }

 private:
  std::string frame_;
  int frame_id_;
  PoseCoordinates coordinates_;
};

/// Augmented task: the tasks' x and J stacked in order.
class StackedTask final : public Task {
 public:
  /// Throws if tasks is empty, an entry is null, names repeat, or the tasks were built on
  /// different robot models.
  explicit StackedTask(std::vector<TaskPtr> tasks, std::string name = "stack");
  Status evaluate(const RobotModel& robot, RobotData& data, Eigen::Ref<Eigen::VectorXd> x,
                  Eigen::Ref<Eigen::MatrixXd> J) const noexcept override;
  Status value(const RobotModel& robot, const RobotData& data, Eigen::Ref<Eigen::VectorXd> x) const noexcept override;
  Status error(const Eigen::Ref<const Eigen::VectorXd>& x_desired, const Eigen::Ref<const Eigen::VectorXd>& x,
               Eigen::Ref<Eigen::VectorXd> e) const noexcept override;
  /// Blocks named "<task>.<block>", e.g. "ee.position".
  std::vector<TaskBlock> blocks() const override;
  const char* kind() const noexcept override { return "stack"; }

  const std::vector<TaskPtr>& tasks() const noexcept { return tasks_; }
  /// Offset in x of a task, and optionally of one of its named blocks ("position").
  /// Throws, listing the tasks or the blocks.
  int offset(const std::string& task_name, const std::string& block = "") const;
  /// The task of that name. Throws, listing the tasks.
  const TaskPtr& task(const std::string& task_name) const;

 private:
  std::vector<TaskPtr> tasks_;
  std::vector<int> offsets_;
};

}  // namespace rangeguard::robot

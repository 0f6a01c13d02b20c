#include "rangeguard/robot/tasks.hpp"

#include <Eigen/LU>  // determinant

#include <cmath>
#include <set>
#include <stdexcept>
#include <utility>

#include "rangeguard/se3.hpp"

#include "names.hpp"

namespace rangeguard::robot {

using detail::join_names;

// ------------------------------------------------------------------------------------ base
Task::Task(std::string name, int dim) : name_(std::move(name)), dim_(dim) {}

void Task::bind(const RobotModel& robot) {
  robot_ = std::make_shared<const RobotModel>(robot);
  nq_ = robot.nq();
}

void Task::adopt_robot(const Task& other) {
  robot_ = other.robot_;
  nq_ = other.nq_;
}

bool Task::can_evaluate(const RobotModel& robot, const RobotData& data, const Eigen::Ref<Eigen::VectorXd>& x,
                        const Eigen::Ref<Eigen::MatrixXd>& J) const noexcept {
  return built_for(robot) && data.updated() && x.size() == dim_ && J.rows() == dim_ && J.cols() == nq_;
}

bool Task::can_read(const RobotModel& robot, const RobotData& data, const Eigen::Ref<Eigen::VectorXd>& x) const noexcept {
  return built_for(robot) && data.updated() && x.size() == dim_;
}

Status Task::frame_pose(bool checks_passed, const RobotModel& robot, const RobotData& data, int frame_id,
                        FramePose& pose) noexcept {
  return checks_passed ? robot.frame_pose(data, frame_id, pose.R, pose.p) : Status::InvalidInput;
}

Status Task::value(const RobotModel&, const RobotData&, Eigen::Ref<Eigen::VectorXd>) const noexcept {
  return Status::InvalidInput;
}

Status Task::error(const Eigen::Ref<const Eigen::VectorXd>& x_desired, const Eigen::Ref<const Eigen::VectorXd>& x,
                   Eigen::Ref<Eigen::VectorXd> e) const noexcept {
  if (x_desired.size() != dim_ || x.size() != dim_ || e.size() != dim_) return Status::InvalidInput;
  e = x_desired - x;
  return e.allFinite() ? Status::Solved : Status::InvalidInput;
}

// ------------------------------------------------------------------------------------ position
PositionTask::PositionTask(const RobotModel& robot, const std::string& frame, std::string name)
    : Task(name.empty() ? frame : std::move(name), 3), frame_(frame), frame_id_(robot.frame_id(frame)) {
  bind(robot);
}

Status PositionTask::evaluate(const RobotModel& robot, RobotData& data, Eigen::Ref<Eigen::VectorXd> x,
                              Eigen::Ref<Eigen::MatrixXd> J) const noexcept {
  FramePose pose;
  if (const Status st = frame_pose(can_evaluate(robot, data, x, J), robot, data, frame_id_, pose); st != Status::Solved)
    return st;
  x = pose.p;
  // Linear rows of the LocalWorldAligned frame Jacobian: the origin velocity of the point at
  // offset 0, computed without a 6-row temporary.
  return robot.point_jacobian(data, frame_id_, Eigen::Vector3d::Zero(), pose.p, J, false);
}

Status PositionTask::value(const RobotModel& robot, const RobotData& data, Eigen::Ref<Eigen::VectorXd> x) const noexcept {
  FramePose pose;
  const Status st = frame_pose(can_read(robot, data, x), robot, data, frame_id_, pose);
  if (st == Status::Solved) x = pose.p;
  return st;
}

// ------------------------------------------------------------------------------------ pose
PoseCoordinates::PoseCoordinates(const Eigen::Matrix3d& reference_rotation, const std::string& owner)
    : reference_rotation_(reference_rotation) {
  // numpy.allclose(RᵀR, I, atol=1e-8) as in Python, plus det R > 0 (a reflection has no log).
  bool ok = reference_rotation_.allFinite();
  if (ok) {
    const Eigen::Matrix3d G = reference_rotation_.transpose() * reference_rotation_;
    for (int i = 0; i < 3 && ok; ++i)
      for (int j = 0; j < 3 && ok; ++j)
        ok = std::abs(G(i, j) - (i == j ? 1.0 : 0.0)) <= 1e-8 + 1e-5 * (i == j ? 1.0 : 0.0);
    ok = ok && reference_rotation_.determinant() > 0.0;
  }
  if (!ok)
    throw std::invalid_argument(owner +
                                ": reference_rotation must be a 3x3 rotation matrix (RᵀR = I to 1e-8, det R = +1)");
}

Eigen::Matrix<double, 6, 1> PoseCoordinates::coordinates(const Eigen::Vector3d& position,
                                                         const Eigen::Matrix3d& rotation) const noexcept {
  Eigen::Matrix<double, 6, 1> x;
  x.head<3>() = position;
  x.tail<3>() = se3::log_so3(reference_rotation_.transpose() * rotation);
  return x;
}

Eigen::Matrix3d PoseCoordinates::rotation(const Eigen::Ref<const Eigen::VectorXd>& x) const noexcept {
  return reference_rotation_ * se3::exp_so3(Eigen::Vector3d(x.segment<3>(3)));
}

Eigen::Matrix<double, 6, 1> PoseCoordinates::twist_to_rate(const Eigen::Ref<const Eigen::VectorXd>& x,
                                                           const Eigen::Vector3d& v,
                                                           const Eigen::Vector3d& omega) const noexcept {
  const Eigen::Vector3d phi = x.segment<3>(3);
  const Eigen::Matrix3d R = rotation(x);
  const Eigen::Vector3d omega_body = R.transpose() * omega;
  Eigen::Matrix<double, 6, 1> rate;
  rate.head<3>() = v;
  rate.tail<3>() = se3::right_jacobian_inverse_so3(phi) * omega_body;
  return rate;
}

Eigen::Vector3d PoseCoordinates::rotation_error(const Eigen::Ref<const Eigen::VectorXd>& x_desired,
                                                const Eigen::Ref<const Eigen::VectorXd>& x) const noexcept {
  const Eigen::Matrix3d R = rotation(x);
  const Eigen::Matrix3d R_d = rotation(x_desired);
  return se3::log_so3(R.transpose() * R_d);
}

Status PoseCoordinates::error(const Eigen::Ref<const Eigen::VectorXd>& x_desired,
                              const Eigen::Ref<const Eigen::VectorXd>& x, Eigen::Ref<Eigen::VectorXd> e) const noexcept {
  if (x_desired.size() != 6 || x.size() != 6 || e.size() != 6) return Status::InvalidInput;
  const Eigen::Vector3d e_body = rotation_error(x_desired, x);  // body-frame geodesic error, rad
  e.head<3>() = x_desired.head<3>() - x.head<3>();
  e.tail<3>() = se3::right_jacobian_inverse_so3(Eigen::Vector3d(x.segment<3>(3))) * e_body;
  return e.allFinite() ? Status::Solved : Status::InvalidInput;
}

PoseTask::PoseTask(const RobotModel& robot, const std::string& frame, const Eigen::Matrix3d& reference_rotation,
                   std::string name)
    : Task(name.empty() ? frame : std::move(name), 6),
      frame_(frame),
      frame_id_(robot.frame_id(frame)),
      coordinates_(reference_rotation, "PoseTask '" + this->name() + "'") {
  bind(robot);
}

Status PoseTask::evaluate(const RobotModel& robot, RobotData& data, Eigen::Ref<Eigen::VectorXd> x,
                          Eigen::Ref<Eigen::MatrixXd> J) const noexcept {
  FramePose pose;
  Status st = frame_pose(can_evaluate(robot, data, x, J), robot, data, frame_id_, pose);
  if (st != Status::Solved) return st;
  const Eigen::Matrix3d& R = pose.R;
  const Eigen::Matrix<double, 6, 1> xc = coordinates(pose.p, R);
  x = xc;
  st = robot.frame_jacobian(data, frame_id_, ReferenceFrame::LocalWorldAligned, J);
  if (st != Status::Solved) return st;
  // Angular rows: J_r⁻¹(φ) (Rᵀ J_ω), in Python's order of operations.
  const Eigen::Matrix3d Jr_inv = se3::right_jacobian_inverse_so3(Eigen::Vector3d(xc.tail<3>()));
  for (Eigen::Index c = 0; c < J.cols(); ++c) {
    const Eigen::Vector3d w_body = R.transpose() * Eigen::Vector3d(J.col(c).tail<3>());
    J.col(c).tail<3>() = Jr_inv * w_body;
  }
  return x.allFinite() && J.allFinite() ? Status::Solved : Status::InvalidInput;
}

Status PoseTask::value(const RobotModel& robot, const RobotData& data, Eigen::Ref<Eigen::VectorXd> x) const noexcept {
  FramePose pose;
  if (const Status st = frame_pose(can_read(robot, data, x), robot, data, frame_id_, pose); st != Status::Solved)
    return st;
  x = coordinates(pose.p, pose.R);
  return x.allFinite() ? Status::Solved : Status::InvalidInput;
}

// ------------------------------------------------------------------------------------ stack
namespace {
int total_dim(const std::vector<TaskPtr>& tasks) {
  int d = 0;
  for (const auto& t : tasks)
    if (t) d += t->dim();
  return d;
}
}  // namespace

StackedTask::StackedTask(std::vector<TaskPtr> tasks, std::string name)
    : Task(std::move(name), total_dim(tasks)), tasks_(std::move(tasks)) {
  if (tasks_.empty()) throw std::invalid_argument("StackedTask '" + this->name() + "' needs at least one task");
  std::vector<std::string> names;
  std::set<std::string> seen;
  for (std::size_t i = 0; i < tasks_.size(); ++i) {
    if (!tasks_[i]) throw std::invalid_argument("StackedTask '" + this->name() + "': task " + std::to_string(i) + " is null");
    names.push_back(tasks_[i]->name());
  }
  for (const auto& n : names)
    if (!seen.insert(n).second)
      throw std::invalid_argument("StackedTask '" + this->name() + "': task names must be unique, got " + join_names(names));
  const Task& first = *tasks_.front();
  int off = 0;
  for (const auto& t : tasks_) {
    offsets_.push_back(off);
    off += t->dim();
  }
  // Every task on the same robot model: bind to the first one's and check the others.
  for (std::size_t i = 1; i < tasks_.size(); ++i)
    if (!tasks_[i]->same_robot(first))
      throw std::invalid_argument("StackedTask '" + this->name() + "': task '" + tasks_[i]->name() +
                                  "' was built on another robot model than task '" + first.name() + "'");
  adopt_robot(first);
}

Status StackedTask::evaluate(const RobotModel& robot, RobotData& data, Eigen::Ref<Eigen::VectorXd> x,
                             Eigen::Ref<Eigen::MatrixXd> J) const noexcept {
  if (!can_evaluate(robot, data, x, J)) return Status::InvalidInput;
  for (std::size_t i = 0; i < tasks_.size(); ++i) {
    const int k = tasks_[i]->dim();
    const Status st = tasks_[i]->evaluate(robot, data, x.segment(offsets_[i], k), J.middleRows(offsets_[i], k));
    if (st != Status::Solved) return st;
  }
  return Status::Solved;
}

Status StackedTask::value(const RobotModel& robot, const RobotData& data, Eigen::Ref<Eigen::VectorXd> x) const noexcept {
  if (!built_for(robot) || !data.updated() || x.size() != dim()) return Status::InvalidInput;
  for (std::size_t i = 0; i < tasks_.size(); ++i) {
    const int k = tasks_[i]->dim();
    const Status st = tasks_[i]->value(robot, data, x.segment(offsets_[i], k));
    if (st != Status::Solved) return st;
  }
  return Status::Solved;
}

Status StackedTask::error(const Eigen::Ref<const Eigen::VectorXd>& x_desired, const Eigen::Ref<const Eigen::VectorXd>& x,
                          Eigen::Ref<Eigen::VectorXd> e) const noexcept {
  if (x_desired.size() != dim() || x.size() != dim() || e.size() != dim()) return Status::InvalidInput;
  for (std::size_t i = 0; i < tasks_.size(); ++i) {
    const int k = tasks_[i]->dim();
    const Status st = tasks_[i]->error(x_desired.segment(offsets_[i], k), x.segment(offsets_[i], k), e.segment(offsets_[i], k));
    if (st != Status::Solved) return st;
  }
  return Status::Solved;
}

std::vector<TaskBlock> StackedTask::blocks() const {
  std::vector<TaskBlock> out;
  for (std::size_t i = 0; i < tasks_.size(); ++i)
    for (const auto& b : tasks_[i]->blocks()) out.push_back({tasks_[i]->name() + "." + b.name, offsets_[i] + b.offset, b.size});
  return out;
}

const TaskPtr& StackedTask::task(const std::string& task_name) const {
  for (const auto& t : tasks_)
    if (t->name() == task_name) return t;
  std::vector<std::string> names;
  for (const auto& t : tasks_) names.push_back(t->name());
  throw std::invalid_argument("no task '" + task_name + "' in stack '" + name() + "'; tasks: " + join_names(names));
}

int StackedTask::offset(const std::string& task_name, const std::string& block) const {
  const TaskPtr& t = task(task_name);
  int off = 0;
  for (std::size_t i = 0; i < tasks_.size(); ++i)
    if (tasks_[i] == t) off = offsets_[i];
  if (block.empty()) return off;
  std::vector<std::string> names;
  for (const auto& b : t->blocks()) {
    if (b.name == block) return off + b.offset;
    names.push_back(b.name);
  }
  throw std::invalid_argument("task '" + task_name + "' has no block '" + block + "'; blocks: " + join_names(names));
}

}  // namespace rangeguard::robot

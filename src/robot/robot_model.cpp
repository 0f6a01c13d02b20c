// The only translation unit of the robot layer that includes Pinocchio: URDF parsing and the
// kinematics (forward kinematics, joint and frame Jacobians). Pinocchio's explicit template
// instantiations (PINOCCHIO_ENABLE_TEMPLATE_INSTANTIATION, set by pinocchio::pinocchio_default)
// are used for every algorithm called here: they run the compiled code of libpinocchio_default,
// the same code Python's `pin` runs.
#include <pinocchio/algorithm/frames.hpp>
#include <pinocchio/algorithm/jacobian.hpp>
#include <pinocchio/algorithm/joint-configuration.hpp>
#include <pinocchio/algorithm/kinematics.hpp>
#include <pinocchio/multibody.hpp>
#include <pinocchio/parsers/urdf.hpp>

#include <algorithm>
#include <cmath>
#include <fstream>
#include <set>
#include <sstream>
#include <stdexcept>
#include <utility>

#include "rangeguard/robot/pinocchio_access.hpp"
#include "rangeguard/robot/robot_model.hpp"
#include "rangeguard/se3.hpp"
#include "names.hpp"
#include "simd/kernels.hpp"
#include "urdf_log.hpp"

namespace rangeguard::robot {

struct RobotModel::Impl {
  pinocchio::Model model;
  std::string source;
  std::vector<std::string> joint_names, movable_joint_names, locked_joint_names, frame_names;
  std::map<std::string, double> fixed_joint_positions;
  std::vector<int> idx_q, idx_v;  // per controlled joint, in Pinocchio's vectors
  // supports[f][i]: controlled joint i moves frame f (it is on the frame's chain to the root).
  std::vector<std::vector<char>> supports;
  Eigen::VectorXd lower, upper, velocity;
  Eigen::VectorXd q_full_fixed;  // full configuration with the non-controlled joints held
  JointSelection selection{0};
};

struct RobotData::Impl {
  // The model this data was made for, kept alive by the data: the owner checks compare this pointer
  // with the calling model's, and no other model can be made at the address of one a data still holds.
  std::shared_ptr<const RobotModel::Impl> owner;
  pinocchio::Data data;
  Eigen::VectorXd q_full;
  Eigen::VectorXd q;
  pinocchio::Data::Matrix6x J_full;
  bool updated = false;
  bool jacobians = false;  // the last update computed the joint Jacobians (update(), not update_positions())
};

using detail::join_names;

namespace {


pinocchio::ReferenceFrame to_pinocchio(ReferenceFrame r) {
  switch (r) {
    case ReferenceFrame::World: return pinocchio::WORLD;
    case ReferenceFrame::Local: return pinocchio::LOCAL;
    case ReferenceFrame::LocalWorldAligned: return pinocchio::LOCAL_WORLD_ALIGNED;
  }
  return pinocchio::LOCAL_WORLD_ALIGNED;
}

bool valid_reference(ReferenceFrame r) {
  return r == ReferenceFrame::World || r == ReferenceFrame::Local || r == ReferenceFrame::LocalWorldAligned;
}

bool is_one_dof(const pinocchio::Model& m, pinocchio::JointIndex j) { return m.joints[j].nq() == 1 && m.joints[j].nv() == 1; }

std::shared_ptr<RobotModel::Impl> configure(pinocchio::Model model, std::string source, const RobotModelSettings& s) {
  auto impl = std::make_shared<RobotModel::Impl>();
  impl->model = std::move(model);
  impl->source = std::move(source);
  const pinocchio::Model& m = impl->model;
  const std::string where = "robot '" + impl->source + "'";

  for (pinocchio::JointIndex j = 1; j < static_cast<pinocchio::JointIndex>(m.njoints); ++j)
    if (is_one_dof(m, j)) impl->movable_joint_names.push_back(m.names[j]);
  for (const auto& f : m.frames) impl->frame_names.push_back(f.name);

  // Controlled joints.
  std::vector<std::string> joints = s.joints.empty() ? impl->movable_joint_names : s.joints;
  if (joints.empty())
    throw std::invalid_argument(where + " has no 1-DoF joint to control; allowed: a URDF with revolute or prismatic joints");
  std::set<std::string> seen;
  for (const auto& name : joints) {
    if (!seen.insert(name).second)
      throw std::invalid_argument(where + ": joint '" + name + "' is listed twice in joints " + join_names(joints) +
                                  "; allowed: each controlled joint once");
    if (!m.existJointName(name))
      throw std::invalid_argument(where + ": joint '" + name + "' is not in the model; movable joints: " +
                                  join_names(impl->movable_joint_names));
    const auto jid = m.getJointId(name);
    if (!is_one_dof(m, jid))
      throw std::invalid_argument(where + ": joint '" + name + "' has nq = " + std::to_string(m.joints[jid].nq()) +
                                  ", nv = " + std::to_string(m.joints[jid].nv()) +
                                  "; only 1-DoF joints can be controlled: " + join_names(impl->movable_joint_names));
    impl->joint_names.push_back(name);
    impl->idx_q.push_back(m.joints[jid].idx_q());
    impl->idx_v.push_back(m.joints[jid].idx_v());
  }
  // The URDF parser is called without mimic joints (a <mimic> joint is an independent joint), so the
  // velocity vector has no extended part; point_jacobian relies on it.
  if (m.nvExtended != m.nv)
    throw std::invalid_argument(where + " has mimic joints (nvExtended = " + std::to_string(m.nvExtended) +
                                ", nv = " + std::to_string(m.nv) + "); allowed: a model without mimic joints");
  std::vector<int> controlled(static_cast<std::size_t>(m.njoints), -1);  // Pinocchio joint id -> controlled index
  for (std::size_t i = 0; i < joints.size(); ++i) controlled[m.getJointId(joints[i])] = static_cast<int>(i);
  impl->supports.assign(m.frames.size(), std::vector<char>(joints.size(), 0));
  for (std::size_t f = 0; f < m.frames.size(); ++f)
    for (const auto j : m.supports[m.frames[f].parentJoint])
      if (controlled[j] >= 0) impl->supports[f][static_cast<std::size_t>(controlled[j])] = 1;
  const int n = static_cast<int>(joints.size());
  impl->lower.resize(n);
  impl->upper.resize(n);
  impl->velocity.resize(n);
  for (int i = 0; i < n; ++i) {
    impl->lower(i) = m.lowerPositionLimit(impl->idx_q[i]);
    impl->upper(i) = m.upperPositionLimit(impl->idx_q[i]);
    impl->velocity(i) = m.upperVelocityLimit(impl->idx_v[i]);
    if (impl->lower(i) > impl->upper(i))
      throw std::invalid_argument(where + ": joint '" + joints[static_cast<std::size_t>(i)] + "' has lower limit " +
                                  std::to_string(impl->lower(i)) + " above its upper limit " +
                                  std::to_string(impl->upper(i)) + "; allowed: lower <= upper");
  }
  // Every controlled joint must move its child: a zero <axis> gives a zero (or NaN) motion subspace.
  {
    pinocchio::Data d(m);
    pinocchio::computeJointJacobians(m, d, pinocchio::neutral(m));
    for (int i = 0; i < n; ++i) {
      const double norm = d.J.col(impl->idx_v[static_cast<std::size_t>(i)]).norm();
      if (!(norm > 0.0) || !std::isfinite(norm))
        throw std::invalid_argument(where + ": joint '" + joints[static_cast<std::size_t>(i)] +
                                    "' has a zero or invalid <axis>; allowed: a nonzero axis");
    }
  }

  // Full configuration: neutral, clipped into the finite limits, then the fixed joints.
  Eigen::VectorXd q_full = pinocchio::neutral(m);
  for (Eigen::Index k = 0; k < q_full.size(); ++k) {
    const double lo = m.lowerPositionLimit(k), hi = m.upperPositionLimit(k);
    if (std::isfinite(lo) && std::isfinite(hi)) q_full(k) = std::min(std::max(q_full(k), lo), hi);
  }
  for (const auto& [name, value] : s.fixed_joint_positions) {
    if (!m.existJointName(name))
      throw std::invalid_argument(where + ": fixed joint '" + name + "' is not in the model; movable joints: " +
                                  join_names(impl->movable_joint_names));
    if (seen.count(name))
      throw std::invalid_argument(where + ": joint '" + name +
                                  "' is controlled and cannot also be fixed; allowed: a joint not in joints " + join_names(joints));
    const auto jid = m.getJointId(name);
    if (m.joints[jid].nq() != 1)
      throw std::invalid_argument(where + ": fixed joint '" + name + "' has nq = " + std::to_string(m.joints[jid].nq()) +
                                  "; allowed: a 1-DoF joint");
    if (!std::isfinite(value))
      throw std::invalid_argument(where + ": fixed joint '" + name + "' position " + std::to_string(value) +
                                  " is not finite");
    const double lo = m.lowerPositionLimit(m.joints[jid].idx_q()), hi = m.upperPositionLimit(m.joints[jid].idx_q());
    if (value < lo || value > hi)
      throw std::invalid_argument(where + ": fixed joint '" + name + "' position " + std::to_string(value) +
                                  " is outside its URDF limits [" + std::to_string(lo) + ", " + std::to_string(hi) +
                                  "]; allowed: a position within them");
    q_full(m.joints[jid].idx_q()) = value;
  }
  impl->fixed_joint_positions = s.fixed_joint_positions;
  impl->q_full_fixed = q_full;

  // Locked joints.
  std::vector<int> locked;
  std::set<std::string> locked_seen;
  for (const auto& name : s.locked_joints) {
    if (!locked_seen.insert(name).second)
      throw std::invalid_argument(where + ": locked joint '" + name + "' is listed twice; allowed: each joint once");
    const auto it = std::find(impl->joint_names.begin(), impl->joint_names.end(), name);
    if (it == impl->joint_names.end())
      throw std::invalid_argument(where + ": locked joint '" + name + "' is not a controlled joint; controlled: " +
                                  join_names(impl->joint_names));
    locked.push_back(static_cast<int>(it - impl->joint_names.begin()));
  }
  if (static_cast<int>(locked.size()) == n)
    throw std::invalid_argument(where + ": every controlled joint is locked; allowed: at least one active joint");
  impl->locked_joint_names = s.locked_joints;
  impl->selection = JointSelection(n, locked);
  return impl;
}

}  // namespace

// ------------------------------------------------------------------------------------ construction
namespace {
// The parser's exception text, then what urdfdom logged about the URDF (the actual reason).
std::string with_log(const char* what, const detail::UrdfLogCapture& log) {
  const std::string said = log.messages();
  return said.empty() ? std::string(what) : std::string(what) + " (urdfdom: " + said + ")";
}

// The Pinocchio model build(model) makes from a URDF: an exception of the parser becomes
// std::invalid_argument "URDF <what> could not be parsed: ..." with what urdfdom logged; on success
// the log is forwarded.
template <class Build>
pinocchio::Model parse_urdf(const std::string& what, Build&& build) {
  pinocchio::Model model;
  detail::UrdfLogCapture log;
  try {
    build(model);
  } catch (const std::exception& e) {
    throw std::invalid_argument("URDF " + what + " could not be parsed: " + with_log(e.what(), log));
  }
  log.forward();
  return model;
}
}  // namespace

RobotModel RobotModel::from_urdf_file(const std::string& path, const RobotModelSettings& settings) {
  {
    std::ifstream f(path);
    if (!f.good())
      throw std::invalid_argument("URDF file '" + path + "' cannot be opened; allowed: the path of a readable URDF file");
  }
  pinocchio::Model model =
      parse_urdf("file '" + path + "'", [&](pinocchio::Model& m) { pinocchio::urdf::buildModel(path, m); });
  return RobotModel(configure(std::move(model), path, settings));
}

RobotModel RobotModel::from_urdf_string(const std::string& xml, const RobotModelSettings& settings,
                                        const std::string& source_name) {
  if (xml.find("<robot") == std::string::npos)
    throw std::invalid_argument("URDF " + source_name + " has no <robot> element; allowed: the XML text of a URDF");
  pinocchio::Model model =
      parse_urdf(source_name, [&](pinocchio::Model& m) { pinocchio::urdf::buildModelFromXML(xml, m); });
  return RobotModel(configure(std::move(model), source_name, settings));
}

RobotData RobotModel::make_data() const {
  auto d = std::make_unique<RobotData::Impl>();
  d->owner = impl_;
  d->data = pinocchio::Data(impl_->model);
  d->q_full = impl_->q_full_fixed;
  d->q = Eigen::VectorXd::Zero(nq());
  d->J_full = pinocchio::Data::Matrix6x::Zero(6, impl_->model.nv);
  return RobotData(std::move(d));
}

RobotData::RobotData(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {
  if (!impl_) throw std::invalid_argument("RobotData needs the work memory of a model; use RobotModel::make_data()");
}
RobotData::RobotData(RobotData&&) noexcept = default;
RobotData& RobotData::operator=(RobotData&&) noexcept = default;
RobotData::~RobotData() = default;
bool RobotData::updated() const noexcept { return impl_ && impl_->updated; }
const Eigen::VectorXd& RobotData::q() const noexcept { return impl_->q; }

// ------------------------------------------------------------------------------------ accessors
int RobotModel::nq() const noexcept { return static_cast<int>(impl_->joint_names.size()); }
int RobotModel::n_active() const noexcept { return impl_->selection.n_active(); }
int RobotModel::full_nq() const noexcept { return impl_->model.nq; }
int RobotModel::full_nv() const noexcept { return impl_->model.nv; }
const std::vector<std::string>& RobotModel::joint_names() const noexcept { return impl_->joint_names; }
const std::vector<std::string>& RobotModel::movable_joint_names() const noexcept { return impl_->movable_joint_names; }
const std::map<std::string, double>& RobotModel::fixed_joint_positions() const noexcept {
  return impl_->fixed_joint_positions;
}
const std::vector<std::string>& RobotModel::locked_joint_names() const noexcept { return impl_->locked_joint_names; }
const std::string& RobotModel::source() const noexcept { return impl_->source; }
const Eigen::VectorXd& RobotModel::lower_limits() const noexcept { return impl_->lower; }
const Eigen::VectorXd& RobotModel::upper_limits() const noexcept { return impl_->upper; }
const Eigen::VectorXd& RobotModel::velocity_limits() const noexcept { return impl_->velocity; }
const JointSelection& RobotModel::joint_selection() const noexcept { return impl_->selection; }
const std::vector<std::string>& RobotModel::frame_names() const noexcept { return impl_->frame_names; }
int RobotModel::num_frames() const noexcept { return impl_->model.nframes; }

JointSelection RobotModel::make_joint_selection(const std::vector<std::string>& locked_names) const {
  std::vector<int> locked;
  for (const auto& name : locked_names) locked.push_back(joint_index(name));
  return JointSelection(nq(), locked);
}

int RobotModel::joint_index(const std::string& name) const {
  const auto it = std::find(impl_->joint_names.begin(), impl_->joint_names.end(), name);
  if (it == impl_->joint_names.end())
    throw std::invalid_argument("'" + name + "' is not a controlled joint of robot '" + impl_->source +
                                "'; controlled: " + join_names(impl_->joint_names));
  return static_cast<int>(it - impl_->joint_names.begin());
}

bool RobotModel::has_frame(const std::string& name) const { return impl_->model.existFrame(name); }

int RobotModel::frame_id(const std::string& name) const {
  if (!impl_->model.existFrame(name))
    throw std::invalid_argument("frame '" + name + "' is not in robot '" + impl_->source +
                                "'; frames: " + join_names(impl_->frame_names));
  return static_cast<int>(impl_->model.getFrameId(name));
}

Eigen::VectorXd RobotModel::neutral() const {
  Eigen::VectorXd q(nq());
  for (int i = 0; i < nq(); ++i) q(i) = impl_->q_full_fixed(impl_->idx_q[i]);
  return q;
}

Status RobotModel::full_configuration(const Eigen::Ref<const Eigen::VectorXd>& q,
                                      Eigen::Ref<Eigen::VectorXd> q_full) const noexcept {
  if (q.size() != nq() || q_full.size() != full_nq()) return Status::InvalidInput;
  q_full = impl_->q_full_fixed;
  for (int i = 0; i < nq(); ++i) q_full(impl_->idx_q[i]) = q(i);
  return Status::Solved;
}

Status RobotModel::arm_configuration(const Eigen::Ref<const Eigen::VectorXd>& q_full,
                                     Eigen::Ref<Eigen::VectorXd> q) const noexcept {
  if (q.size() != nq() || q_full.size() != full_nq()) return Status::InvalidInput;
  for (int i = 0; i < nq(); ++i) q(i) = q_full(impl_->idx_q[i]);
  return Status::Solved;
}

// ------------------------------------------------------------------------------------ per step
Status RobotModel::update(RobotData& data, const Eigen::Ref<const Eigen::VectorXd>& q) const noexcept {
  RobotData::Impl& d = data.impl();
  if (d.owner != impl_ || q.size() != nq() || !q.allFinite()) return Status::InvalidInput;
  for (int i = 0; i < nq(); ++i) d.q_full(impl_->idx_q[i]) = q(i);
  pinocchio::computeJointJacobians(impl_->model, d.data, d.q_full);  // also the forward kinematics
  pinocchio::updateFramePlacements(impl_->model, d.data);
  d.q = q;
  d.updated = d.jacobians = true;
  return Status::Solved;
}

Status RobotModel::update_positions(RobotData& data, const Eigen::Ref<const Eigen::VectorXd>& q) const noexcept {
  RobotData::Impl& d = data.impl();
  if (d.owner != impl_ || q.size() != nq() || !q.allFinite()) return Status::InvalidInput;
  for (int i = 0; i < nq(); ++i) d.q_full(impl_->idx_q[i]) = q(i);
  pinocchio::forwardKinematics(impl_->model, d.data, d.q_full);
  pinocchio::updateFramePlacements(impl_->model, d.data);
  d.q = q;
  d.updated = true;
  d.jacobians = false;
  return Status::Solved;
}

namespace {
// d holds an update() by the model m, and frame is one of m's frames.
bool frame_ready(const RobotModel::Impl& m, const RobotData::Impl& d, int frame) noexcept {
  return d.owner.get() == &m && d.updated && frame >= 0 && frame < m.model.nframes;
}
// frame_ready, and the last update computed the joint Jacobians.
bool jacobian_ready(const RobotModel::Impl& m, const RobotData::Impl& d, int frame) noexcept {
  return frame_ready(m, d, frame) && d.jacobians;
}
}  // namespace

Status RobotModel::frame_pose(const RobotData& data, int frame, Eigen::Matrix3d& rotation,
                              Eigen::Vector3d& translation) const noexcept {
  const RobotData::Impl& d = data.impl();
  if (!frame_ready(*impl_, d, frame)) return Status::InvalidInput;
  const auto& M = d.data.oMf[static_cast<std::size_t>(frame)];
  rotation = M.rotation();
  translation = M.translation();
  return Status::Solved;
}

namespace {
// Full-size (6 × nv) frame Jacobian into the data's buffer (frame_ready holds). Pinocchio writes only
// the columns of the joints supporting the frame, so the buffer is zeroed first.
bool full_frame_jacobian(const RobotModel::Impl& m, RobotData::Impl& d, int frame, ReferenceFrame reference) {
  if (!valid_reference(reference)) return false;
  d.J_full.setZero();
  pinocchio::getFrameJacobian(m.model, d.data, static_cast<pinocchio::FrameIndex>(frame), to_pinocchio(reference),
                              d.J_full);
  return true;
}

// LOCAL_WORLD_ALIGNED frame Jacobian columns (v, ω) straight from the world Jacobian of
// computeJointJacobians, as Pinocchio's getFrameJacobian forms them (v = v_world − p_frame × ω, the
// same operations in the same order, so the same bits), and 0 for the joints that do not move the
// frame: without getFrameJacobian's full 6 × nv buffer. Column k is joint joint(k).
template <class JointOf>
void local_world_aligned_columns(const RobotModel::Impl& m, const RobotData::Impl& d, int frame, JointOf joint,
                                 Eigen::Ref<Eigen::MatrixXd> J) noexcept {
  const Eigen::Vector3d& p = d.data.oMf[static_cast<std::size_t>(frame)].translation();
  const std::vector<char>& support = m.supports[static_cast<std::size_t>(frame)];
  for (Eigen::Index k = 0; k < J.cols(); ++k) {
    const int i = joint(k);
    Eigen::Map<Eigen::Matrix<double, 6, 1>> out(J.col(k).data());
    if (support[static_cast<std::size_t>(i)]) {
      const Eigen::Map<const Eigen::Matrix<double, 6, 1>> col(d.data.J.col(m.idx_v[static_cast<std::size_t>(i)]).data());
      out = col;
      out.head<3>().noalias() -= p.cross(Eigen::Vector3d(col.tail<3>()));
    } else {
      out.setZero();
    }
  }
}
}  // namespace

Status RobotModel::frame_jacobian(RobotData& data, int frame, ReferenceFrame reference,
                                  Eigen::Ref<Eigen::MatrixXd> J) const noexcept {
  if (J.rows() != 6 || J.cols() != nq()) return Status::InvalidInput;
  RobotData::Impl& d = data.impl();
  if (!jacobian_ready(*impl_, d, frame)) return Status::InvalidInput;
  if (reference == ReferenceFrame::LocalWorldAligned) {
    local_world_aligned_columns(*impl_, d, frame, [](Eigen::Index k) { return static_cast<int>(k); }, J);
    return Status::Solved;
  }
  if (!full_frame_jacobian(*impl_, d, frame, reference)) return Status::InvalidInput;
  for (int i = 0; i < nq(); ++i) J.col(i) = d.J_full.col(impl_->idx_v[i]);
  return Status::Solved;
}

Status RobotModel::frame_jacobian_active(RobotData& data, int frame, ReferenceFrame reference,
                                         Eigen::Ref<Eigen::MatrixXd> J) const noexcept {
  const auto& active = impl_->selection.active();
  if (J.rows() != 6 || J.cols() != static_cast<Eigen::Index>(active.size())) return Status::InvalidInput;
  RobotData::Impl& d = data.impl();
  if (!jacobian_ready(*impl_, d, frame)) return Status::InvalidInput;
  if (reference == ReferenceFrame::LocalWorldAligned) {
    local_world_aligned_columns(*impl_, d, frame, [&](Eigen::Index k) { return active[static_cast<std::size_t>(k)]; }, J);
    return Status::Solved;
  }
  if (!full_frame_jacobian(*impl_, d, frame, reference)) return Status::InvalidInput;
  for (std::size_t k = 0; k < active.size(); ++k)
    J.col(static_cast<Eigen::Index>(k)) = d.J_full.col(impl_->idx_v[static_cast<std::size_t>(active[k])]);
  return Status::Solved;
}

Status RobotModel::point_jacobian(RobotData& data, int frame, const Eigen::Vector3d& offset, Eigen::Vector3d& position,
                                  Eigen::Ref<Eigen::MatrixXd> J, bool active_columns) const noexcept {
  const auto& active = impl_->selection.active();
  const Eigen::Index cols = active_columns ? static_cast<Eigen::Index>(active.size()) : nq();
  if (J.rows() != 3 || J.cols() != cols || !offset.allFinite()) return Status::InvalidInput;
  const RobotData::Impl& d = data.impl();
  if (!jacobian_ready(*impl_, d, frame)) return Status::InvalidInput;
  const auto& M = d.data.oMf[static_cast<std::size_t>(frame)];
  const Eigen::Vector3d r = M.rotation() * offset;  // frame origin -> point, world axes
  position = M.translation() + r;
  // ṗ = v + ω × r = v − r^ ω, with (v, ω) the frame's LOCAL_WORLD_ALIGNED Jacobian column, formed from
  // the world Jacobian of computeJointJacobians as Pinocchio's getFrameJacobian forms it (v = v_world −
  // p_frame × ω: the same operations in the same order, so the same bits) for the joints that move the
  // frame, and 0 for the others, without getFrameJacobian's full 6 × nv buffer.
  const std::vector<char>& support = impl_->supports[static_cast<std::size_t>(frame)];
  auto joint = [&](Eigen::Index k) {
    return active_columns ? active[static_cast<std::size_t>(k)] : static_cast<int>(k);
  };
  auto world_column = [&](int i) { return d.data.J.col(impl_->idx_v[static_cast<std::size_t>(i)]).data(); };
  Eigen::Index k = 0;
  // Two columns of joints that move the frame at a time, one in each SSE2 lane
  // (simd::point_jacobian_pair): per entry the same products, differences and sums as the column loop
  // below (Eigen's cross products of 3-vectors are these scalar formulas), so the same bits.
  const Eigen::Vector3d& pf = M.translation();
  for (; k + 1 < cols; k += 2) {
    const int ia = joint(k), ib = joint(k + 1);
    if (!support[static_cast<std::size_t>(ia)] || !support[static_cast<std::size_t>(ib)]) break;
    simd::point_jacobian_pair(pf.data(), r.data(), world_column(ia), world_column(ib), J.col(k).data(),
                              J.col(k + 1).data());
  }
  for (; k < cols; ++k) {
    const int i = joint(k);
    Eigen::Map<Eigen::Vector3d> out(J.col(k).data());  // fixed size: no run-time size or alignment paths
    if (support[static_cast<std::size_t>(i)]) {
      const Eigen::Map<const Eigen::Matrix<double, 6, 1>> col(world_column(i));
      const Eigen::Vector3d w = col.tail<3>();
      Eigen::Vector3d v = col.head<3>();
      v.noalias() -= M.translation().cross(w);
      out = v + w.cross(r);
    } else {
      out.setZero();
    }
  }
  return Status::Solved;
}

// ------------------------------------------------------------------------------------ pinocchio access
const pinocchio::Model& pinocchio_model(const RobotModel& robot) noexcept { return robot.impl().model; }
pinocchio::Data& pinocchio_data(RobotData& data) noexcept { return data.impl().data; }

}  // namespace rangeguard::robot

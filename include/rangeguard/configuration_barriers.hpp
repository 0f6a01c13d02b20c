#pragma once
/// \file configuration_barriers.hpp
/// Barriers on the configuration q (docs/design.md §3): constraints h(q) ≥ 0 that
/// are not part of the task vector x (joint position limits, collision spheres on links against
/// the world, pairs of link spheres). Each barrier writes h (num_rows) and ∂h/∂q
/// (num_rows × n_active) from kinematic data the robot layer provides every step:
///
///   q                 the positions of the *active* (non-locked) joints, n_active, rad or m;
///   points            world positions of link points, 3 × P, m (point i = column i);
///   point_jacobians   their linear Jacobians ∂p_i/∂q, 3P × n_active (rows 3i..3i+2 = point i),
///                     active columns only, so locked joints never enter.
///
/// A filter turns them into rows on its QP variable (docs/robot_layer.md):
///
///   −∂h/∂q · J† u ≤ κ h(q)            (u the task velocity, J† the active-column pseudoinverse)
///   −∂h/∂q · V_r Σ_r⁻¹ z ≤ κ h(q)     (range_space, u = U_r z)
///
/// ConfigurationBarrierSet::constraint_rows() forms them from any joint map (J† or V_r Σ_r⁻¹).
///
/// Construction validates and throws std::invalid_argument; evaluate() is noexcept, allocates
/// nothing and returns false when sizes do not match or a value is not finite.

#include <Eigen/Core>
#include <memory>
#include <string>
#include <utility>
#include <vector>

#include "rangeguard/barrier_base.hpp"

namespace rangeguard {

/// Base class of all barriers on the configuration; kappa() (1/s) and name() come from
/// detail::BarrierBase (the constructor refuses a κ that is not finite and > 0).
class ConfigurationBarrier : public detail::BarrierBase {
 public:
  ConfigurationBarrier(double kappa, std::string name) : BarrierBase(kappa, std::move(name)) {}
  virtual ~ConfigurationBarrier() = default;

  /// Rows this barrier adds.
  virtual int num_rows() const noexcept = 0;
  /// Number of active joints this barrier needs exactly (joint limits), or 0 for "any".
  virtual int required_joints() const noexcept { return 0; }
  /// Smallest number of link points P it reads (largest point index + 1), 0 if none.
  virtual int min_points() const noexcept { return 0; }
  /// Writes h (num_rows) and ∂h/∂q (num_rows × n_active). Returns false on a size mismatch
  /// (q.size() ≠ dh_dq.cols(), point_jacobians not 3P × n_active, too few points, h or dh_dq not
  /// num_rows long) or a non-finite input or output; never throws, never allocates.
  virtual bool evaluate(const Eigen::Ref<const Eigen::VectorXd>& q,
                        const Eigen::Ref<const Eigen::Matrix3Xd>& points,
                        const Eigen::Ref<const Eigen::MatrixXd>& point_jacobians,
                        Eigen::Ref<Eigen::VectorXd> h, Eigen::Ref<Eigen::MatrixXd> dh_dq) const noexcept = 0;
  /// Short kind name ("joint_position_limits", "link_sphere_obstacle", ...).
  virtual const char* kind() const noexcept = 0;

 protected:
  /// Common size checks of evaluate() (everything except the barrier-specific point count).
  bool sizes_ok(const Eigen::Ref<const Eigen::VectorXd>& q, const Eigen::Ref<const Eigen::Matrix3Xd>& points,
                const Eigen::Ref<const Eigen::MatrixXd>& point_jacobians, const Eigen::Ref<Eigen::VectorXd>& h,
                const Eigen::Ref<Eigen::MatrixXd>& dh_dq) const noexcept;
};

using ConfigurationBarrierPtr = std::shared_ptr<const ConfigurationBarrier>;

/// A collision sphere attached to a link: the index of its centre in the robot layer's list of
/// link points (robot::LinkPoints) and its radius ρ ≥ 0, m.
struct LinkSphere {
  int point = 0;
  double radius = 0.0;
};

/// A one-row barrier on one link sphere (LinkSphereObstacle, LinkSphereHalfSpace, LinkSphereBox): it
/// reads the sphere's point, so it needs sphere().point + 1 link points, and h is 1-Lipschitz in that
/// point's world position (the sampled-data margin, docs/sampled_data.md, relies on it).
class LinkSphereBarrier : public ConfigurationBarrier {
 public:
  int num_rows() const noexcept final { return 1; }
  int min_points() const noexcept final { return sphere_.point + 1; }
  const char* kind() const noexcept final { return kind_; }
  const LinkSphere& sphere() const { return sphere_; }

 protected:
  /// Checks the sphere (point index >= 0, 0 <= radius <= 1e150); kind is a string literal, returned
  /// by kind().
  LinkSphereBarrier(LinkSphere sphere, double kappa, std::string name, const char* kind);

 private:
  LinkSphere sphere_;
  const char* kind_;
};

/// Joint position limits with a margin δ ≥ 0, two rows per active joint i (rows 2i, 2i+1):
///     h_2i   = q_i − (lower_i + δ),      ∂h/∂q = +e_iᵀ
///     h_2i+1 = (upper_i − δ) − q_i,      ∂h/∂q = −e_iᵀ
/// lower/upper (rad or m) are those of the active joints, in the order of q; finite, with
/// lower_i + δ < upper_i − δ.
class JointPositionLimits final : public ConfigurationBarrier {
 public:
  JointPositionLimits(Eigen::VectorXd lower, Eigen::VectorXd upper, double margin, double kappa,
                      std::string name = "joint_position_limits");
  int num_rows() const noexcept override { return 2 * static_cast<int>(lower_.size()); }
  int required_joints() const noexcept override { return static_cast<int>(lower_.size()); }
  bool evaluate(const Eigen::Ref<const Eigen::VectorXd>& q, const Eigen::Ref<const Eigen::Matrix3Xd>& points,
                const Eigen::Ref<const Eigen::MatrixXd>& point_jacobians, Eigen::Ref<Eigen::VectorXd> h,
                Eigen::Ref<Eigen::MatrixXd> dh_dq) const noexcept override;
  const char* kind() const noexcept override { return "joint_position_limits"; }
  const Eigen::VectorXd& lower() const { return lower_; }
  const Eigen::VectorXd& upper() const { return upper_; }
  double margin() const { return margin_; }
  /// evaluate() without its size checks, for a caller that has made them (ConfigurationBarrierSet::
  /// evaluate): q of size required_joints() = n, h at h[0 … 2n), ∂h/∂q in the 2n rows from dh
  /// (n columns, column stride ld). Never allocates.
  bool evaluate_rows(const Eigen::Ref<const Eigen::VectorXd>& q, double* h, double* dh, Eigen::Index ld) const noexcept;

 private:
  Eigen::VectorXd lower_, upper_;
  double margin_;
};

/// Link sphere (p, ρ) against a world sphere (c, R), as a distance in metres:
///     h = ‖p − c‖ − ρ − R,   ∂h/∂q = eᵀ J_p,  e = (p − c)/‖p − c‖.
/// At p = c exactly the gradient is undefined and is written as 0 (h < 0 there anyway).
class LinkSphereObstacle final : public LinkSphereBarrier {
 public:
  LinkSphereObstacle(LinkSphere sphere, const Eigen::Vector3d& center, double radius, double kappa,
                     std::string name = "link_sphere_obstacle");
  bool evaluate(const Eigen::Ref<const Eigen::VectorXd>& q, const Eigen::Ref<const Eigen::Matrix3Xd>& points,
                const Eigen::Ref<const Eigen::MatrixXd>& point_jacobians, Eigen::Ref<Eigen::VectorXd> h,
                Eigen::Ref<Eigen::MatrixXd> dh_dq) const noexcept override;
  const Eigen::Vector3d& center() const { return center_; }
  double radius() const { return radius_; }

 private:
  Eigen::Vector3d center_;
  double radius_;
};

/// Link sphere (p, ρ) against the half-space nᵀx ≥ d (a wall, a table top):
///     h = nᵀp − d − ρ  (n normalized at construction, d scaled with it),  ∂h/∂q = nᵀ J_p.
class LinkSphereHalfSpace final : public LinkSphereBarrier {
 public:
  LinkSphereHalfSpace(LinkSphere sphere, const Eigen::Vector3d& normal, double d, double kappa,
                      std::string name = "link_sphere_half_space");
  bool evaluate(const Eigen::Ref<const Eigen::VectorXd>& q, const Eigen::Ref<const Eigen::Matrix3Xd>& points,
                const Eigen::Ref<const Eigen::MatrixXd>& point_jacobians, Eigen::Ref<Eigen::VectorXd> h,
                Eigen::Ref<Eigen::MatrixXd> dh_dq) const noexcept override;
  const Eigen::Vector3d& normal() const { return normal_; }
  double d() const { return d_; }
  /// evaluate() without its size checks, for a caller that has made them (ConfigurationBarrierSet::
  /// evaluate): points with at least min_points() columns, point_jacobians with 3 · points.cols() rows; h at
  /// *h, ∂h/∂q in the row at dh with stride ld between its point_jacobians.cols() entries.
  bool evaluate_row(const Eigen::Ref<const Eigen::Matrix3Xd>& points, const Eigen::Ref<const Eigen::MatrixXd>& point_jacobians,
                    double* h, double* dh, Eigen::Index ld) const noexcept;

 private:
  Eigen::Vector3d normal_;
  double d_;
};

/// Link sphere (p, ρ) against a solid box: centre c, rotation R (box axes in world columns;
/// identity = axis-aligned), half extents a > 0, m. With r = Rᵀ(p − c) the point in box axes
/// and r̄ = clamp(r, −a, a) its closest point on the box,
///     outside (r ≠ r̄):  s = ‖r − r̄‖                     (exact Euclidean distance)
///     inside  (r = r̄):  s = max_i (|r_i| − a_i) ≤ 0     (minus the distance to the nearest face)
///     h = s − ρ,   ∂h/∂p = (R g)ᵀ with g = (r − r̄)/s outside, sign(r_k) e_k inside (k the argmax).
/// Smoothness: s is C¹ outside the box and its Hessian there is bounded by 1/s (0 in front of a
/// face, 1/s around an edge or corner), so on {h ≥ 0} with ρ > 0 it is bounded by 1/ρ: the
/// constant M of the between-samples bound (docs/design.md §4) stays finite without rounding the box.
/// Inside the box (h < −ρ, already a collision) s is continuous with a kink where two faces are
/// equally near.
class LinkSphereBox final : public LinkSphereBarrier {
 public:
  /// Oriented box.
  LinkSphereBox(LinkSphere sphere, const Eigen::Vector3d& center, const Eigen::Matrix3d& rotation,
                const Eigen::Vector3d& half_extents, double kappa, std::string name = "link_sphere_box");
  /// Axis-aligned box.
  LinkSphereBox(LinkSphere sphere, const Eigen::Vector3d& center, const Eigen::Vector3d& half_extents,
                double kappa, std::string name = "link_sphere_box");
  bool evaluate(const Eigen::Ref<const Eigen::VectorXd>& q, const Eigen::Ref<const Eigen::Matrix3Xd>& points,
                const Eigen::Ref<const Eigen::MatrixXd>& point_jacobians, Eigen::Ref<Eigen::VectorXd> h,
                Eigen::Ref<Eigen::MatrixXd> dh_dq) const noexcept override;
  const Eigen::Vector3d& center() const { return center_; }
  const Eigen::Matrix3d& rotation() const { return rotation_; }
  const Eigen::Vector3d& half_extents() const { return half_extents_; }
  /// Signed distance s of a world point to the box and its gradient ∂s/∂p (world axes), m.
  double signed_distance(const Eigen::Vector3d& p, Eigen::Vector3d& gradient) const noexcept;

 private:
  Eigen::Vector3d center_;
  Eigen::Matrix3d rotation_;
  Eigen::Vector3d half_extents_;
};

/// Self-collision between two link spheres a and b:
///     h = ‖p_a − p_b‖ − ρ_a − ρ_b,   ∂h/∂q = eᵀ (J_a − J_b),  e = (p_a − p_b)/‖p_a − p_b‖.
/// At p_a = p_b exactly the gradient is written as 0.
class LinkSpherePair final : public ConfigurationBarrier {
 public:
  LinkSpherePair(LinkSphere a, LinkSphere b, double kappa, std::string name = "link_sphere_pair");
  int num_rows() const noexcept override { return 1; }
  int min_points() const noexcept override { return (a_.point > b_.point ? a_.point : b_.point) + 1; }
  bool evaluate(const Eigen::Ref<const Eigen::VectorXd>& q, const Eigen::Ref<const Eigen::Matrix3Xd>& points,
                const Eigen::Ref<const Eigen::MatrixXd>& point_jacobians, Eigen::Ref<Eigen::VectorXd> h,
                Eigen::Ref<Eigen::MatrixXd> dh_dq) const noexcept override;
  const char* kind() const noexcept override { return "link_sphere_pair"; }
  const LinkSphere& a() const { return a_; }
  const LinkSphere& b() const { return b_; }

 private:
  LinkSphere a_, b_;
};

/// An ordered list of configuration barriers, validated once against the sizes of the robot
/// (n_active joints, P link points) and the control period, stacked into one h / ∂h/∂q per step.
class ConfigurationBarrierSet {
 public:
  /// Throws std::invalid_argument if a barrier is null, a joint-limit barrier does not have
  /// n_active joints, a barrier reads a point index ≥ num_points, or (dt > 0) some κ > 1/dt
  /// (the sample-and-hold bound, paper eq. 35) without allow_kappa_above_sample_bound: the same rule,
  /// and the same tolerance, as FilterSettings applies to task barriers. dt = 0: the period is not
  /// known, no κ check.
  ConfigurationBarrierSet(std::vector<ConfigurationBarrierPtr> barriers, int n_active, int num_points,
                          double dt = 0.0, bool allow_kappa_above_sample_bound = false);

  int num_rows() const noexcept { return num_rows_; }
  int n_active() const noexcept { return n_active_; }
  int num_points() const noexcept { return num_points_; }
  const std::vector<ConfigurationBarrierPtr>& barriers() const { return barriers_; }
  /// κ of every row (num_rows), 1/s.
  const Eigen::VectorXd& row_kappa() const { return row_kappa_; }
  /// Index in barriers() of the barrier that owns each row (num_rows).
  const std::vector<int>& row_barrier() const { return row_barrier_; }

  /// Stacked h (num_rows) and ∂h/∂q (num_rows × n_active), barriers in order. False on a size
  /// mismatch or a non-finite value (h and dh_dq are then unspecified).
  bool evaluate(const Eigen::Ref<const Eigen::VectorXd>& q, const Eigen::Ref<const Eigen::Matrix3Xd>& points,
                const Eigen::Ref<const Eigen::MatrixXd>& point_jacobians, Eigen::Ref<Eigen::VectorXd> h,
                Eigen::Ref<Eigen::MatrixXd> dh_dq) const noexcept;

  /// The filter rows A w ≤ b of the barriers for a QP variable w whose joint velocity is
  /// q̇ = joint_map · w: A = −∂h/∂q · joint_map (num_rows × k), b = κ ∘ h. joint_map is J†
  /// (n_active × m, w = u) or V_r Σ_r⁻¹ (n_active × r, w = z in range_space). False on a size
  /// mismatch or a non-finite entry. Allocation-free. With joint_map_upper_triangular
  /// (joint_map(j, c) = 0 for j > c, as RangeBasis::range_to_joint() after its QR path), column c
  /// sums j = 0..c only; a map with a nonzero (or NaN) entry below its diagonal is then refused (false).
  bool constraint_rows(const Eigen::Ref<const Eigen::MatrixXd>& dh_dq, const Eigen::Ref<const Eigen::VectorXd>& h,
                       const Eigen::Ref<const Eigen::MatrixXd>& joint_map, Eigen::Ref<Eigen::MatrixXd> A,
                       Eigen::Ref<Eigen::VectorXd> b, bool joint_map_upper_triangular = false) const noexcept;

  /// ḣ = ∂h/∂q · q̇ for an executed joint velocity q̇ (n_active). False on a size mismatch.
  static bool rate(const Eigen::Ref<const Eigen::MatrixXd>& dh_dq, const Eigen::Ref<const Eigen::VectorXd>& qdot,
                   Eigen::Ref<Eigen::VectorXd> hdot) noexcept;

 private:
  std::vector<ConfigurationBarrierPtr> barriers_;
  std::vector<const LinkSphereHalfSpace*> half_spaces_;  // per barrier: itself if a half-space, else null
  std::vector<const JointPositionLimits*> joint_limits_;  // per barrier: itself if joint limits, else null
  std::vector<int> row_offset_;
  std::vector<int> row_barrier_;
  Eigen::VectorXd row_kappa_;
  int num_rows_ = 0;
  int n_active_ = 0;
  int num_points_ = 0;
};

}  // namespace rangeguard

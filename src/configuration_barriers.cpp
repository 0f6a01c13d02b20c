#include "rangeguard/configuration_barriers.hpp"

#include <Eigen/LU>  // determinant

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <string>
#include <utility>

#include "sample_bound.hpp"
#include "simd/kernels.hpp"

namespace rangeguard {

namespace {
std::string describe(const std::string& name, const char* kind) { return "barrier '" + name + "' (" + kind + ")"; }

/// Coordinates above this are rejected: squares and sums of them must not overflow.
constexpr double kMaxCoordinate = 1e150;

void require_sphere(const LinkSphere& s, const std::string& what) {
  if (s.point < 0)
    throw std::invalid_argument(what + ": link point index = " + std::to_string(s.point) +
                                " is invalid; allowed: an index >= 0 into the robot layer's link points");
  if (!(s.radius >= 0.0) || !std::isfinite(s.radius) || s.radius > kMaxCoordinate)
    throw std::invalid_argument(what + ": link sphere radius = " + std::to_string(s.radius) +
                                " is invalid; allowed: 0 <= radius <= 1e150 (m)");
}

void require_vector(const Eigen::Vector3d& v, const std::string& what) {
  if (!v.allFinite() || v.cwiseAbs().maxCoeff() > kMaxCoordinate)
    throw std::invalid_argument(what + " must be finite with entries of at most 1e150 in absolute value");
}

double sign_of(double v) { return v < 0.0 ? -1.0 : 1.0; }

/// row(k) = g · (column k of the rows 3 point … 3 point + 2 of the point Jacobians), summed
/// (g₀ J₀ₖ + g₁ J₁ₖ) + g₂ J₂ₖ as the product gᵀ J did; with `subtract`, row(k) −= that instead (the
/// pair barrier's second sphere). Returns whether every entry of the row is finite.
/// (The row as its first entry r and the stride out between its cols entries.)
bool gradient_row(const Eigen::Vector3d& g, const Eigen::Ref<const Eigen::MatrixXd>& point_jacobians, int point,
                  double* r, Eigen::Index out, Eigen::Index cols, bool subtract = false) noexcept {
  const double* J = point_jacobians.data() + 3 * point;
  const Eigen::Index stride = point_jacobians.outerStride();
  double finite = 0.0;  // Σ 0 · row(k): 0 unless an entry is infinite or NaN
  for (Eigen::Index k = 0; k < cols; ++k, J += stride, r += out) {
    const double v = g(0) * J[0] + g(1) * J[1] + g(2) * J[2];
    *r = subtract ? *r - v : v;
    finite += *r * 0.0;
  }
  return finite == 0.0;
}

bool gradient_row(const Eigen::Vector3d& g, const Eigen::Ref<const Eigen::MatrixXd>& point_jacobians, int point,
                  Eigen::Ref<Eigen::MatrixXd> row, bool subtract = false) noexcept {
  return gradient_row(g, point_jacobians, point, row.data(), row.outerStride(), row.cols(), subtract);
}
}  // namespace

// ------------------------------------------------------------------------------------ base
bool ConfigurationBarrier::sizes_ok(const Eigen::Ref<const Eigen::VectorXd>& q,
                                    const Eigen::Ref<const Eigen::Matrix3Xd>& points,
                                    const Eigen::Ref<const Eigen::MatrixXd>& point_jacobians,
                                    const Eigen::Ref<Eigen::VectorXd>& h,
                                    const Eigen::Ref<Eigen::MatrixXd>& dh_dq) const noexcept {
  const int rows = num_rows();
  if (h.size() != rows || dh_dq.rows() != rows) return false;
  if (q.size() != dh_dq.cols()) return false;
  if (required_joints() > 0 && q.size() != required_joints()) return false;
  if (points.cols() < min_points()) return false;
  if (min_points() > 0 && (point_jacobians.rows() != 3 * points.cols() || point_jacobians.cols() != dh_dq.cols()))
    return false;
  return true;
}

LinkSphereBarrier::LinkSphereBarrier(LinkSphere sphere, double kappa, std::string name, const char* kind)
    : ConfigurationBarrier(kappa, std::move(name)), sphere_(sphere), kind_(kind) {
  require_sphere(sphere_, describe(this->name(), kind));
}

// ------------------------------------------------------------------------------------ joint limits
JointPositionLimits::JointPositionLimits(Eigen::VectorXd lower, Eigen::VectorXd upper, double margin, double kappa,
                                         std::string name)
    : ConfigurationBarrier(kappa, std::move(name)), lower_(std::move(lower)), upper_(std::move(upper)), margin_(margin) {
  const std::string what = describe(this->name(), kind());
  if (lower_.size() < 1)
    throw std::invalid_argument(what + ": no joints; allowed: lower and upper of size n_active >= 1");
  if (upper_.size() != lower_.size())
    throw std::invalid_argument(what + ": lower has " + std::to_string(lower_.size()) + " entries, upper " +
                                std::to_string(upper_.size()) + "; allowed: the same size n_active");
  if (!(margin >= 0.0) || !std::isfinite(margin))
    throw std::invalid_argument(what + ": margin = " + std::to_string(margin) +
                                " is invalid; allowed: a finite margin >= 0 (rad or m)");
  for (Eigen::Index i = 0; i < lower_.size(); ++i) {
    const std::string joint = what + ": joint " + std::to_string(i);
    if (!std::isfinite(lower_(i)) || !std::isfinite(upper_(i)))
      throw std::invalid_argument(joint + " has a non-finite limit [" + std::to_string(lower_(i)) + ", " +
                                  std::to_string(upper_(i)) + "]; allowed: finite limits (leave an unlimited "
                                  "joint out of the barrier)");
    if (!(lower_(i) + margin < upper_(i) - margin))
      throw std::invalid_argument(joint + ": lower + margin = " + std::to_string(lower_(i) + margin) +
                                  " is not below upper - margin = " + std::to_string(upper_(i) - margin) +
                                  "; allowed: lower + margin < upper - margin");
  }
}

bool JointPositionLimits::evaluate(const Eigen::Ref<const Eigen::VectorXd>& q,
                                   const Eigen::Ref<const Eigen::Matrix3Xd>& points,
                                   const Eigen::Ref<const Eigen::MatrixXd>& point_jacobians,
                                   Eigen::Ref<Eigen::VectorXd> h, Eigen::Ref<Eigen::MatrixXd> dh_dq) const noexcept {
  if (!sizes_ok(q, points, point_jacobians, h, dh_dq)) return false;
  return evaluate_rows(q, h.data(), dh_dq.data(), dh_dq.outerStride());
}

bool JointPositionLimits::evaluate_rows(const Eigen::Ref<const Eigen::VectorXd>& q, double* h, double* dh,
                                        Eigen::Index ld) const noexcept {
  const Eigen::Index n = lower_.size();
  for (Eigen::Index j = 0; j < n; ++j)
    for (Eigen::Index r = 0; r < 2 * n; ++r) dh[j * ld + r] = 0.0;
  double bad = 0.0;  // Σ 0 · h: 0 unless an entry is infinite or NaN
  for (Eigen::Index i = 0; i < n; ++i) {
    h[2 * i] = q(i) - (lower_(i) + margin_);
    h[2 * i + 1] = (upper_(i) - margin_) - q(i);
    dh[i * ld + 2 * i] = 1.0;
    dh[i * ld + 2 * i + 1] = -1.0;
    bad += h[2 * i] * 0.0 + h[2 * i + 1] * 0.0;
  }
  return bad == 0.0;
}

// ------------------------------------------------------------------------------------ sphere vs sphere
LinkSphereObstacle::LinkSphereObstacle(LinkSphere sphere, const Eigen::Vector3d& center, double radius,
                                       double kappa, std::string name)
    : LinkSphereBarrier(sphere, kappa, std::move(name), "link_sphere_obstacle"), center_(center), radius_(radius) {
  const std::string what = describe(this->name(), kind());
  require_vector(center_, what + ": center");
  if (!(radius >= 0.0) || !std::isfinite(radius) || radius > kMaxCoordinate)
    throw std::invalid_argument(what + ": obstacle radius = " + std::to_string(radius) +
                                " is invalid; allowed: 0 <= radius <= 1e150 (m)");
}

bool LinkSphereObstacle::evaluate(const Eigen::Ref<const Eigen::VectorXd>& q,
                                  const Eigen::Ref<const Eigen::Matrix3Xd>& points,
                                  const Eigen::Ref<const Eigen::MatrixXd>& point_jacobians,
                                  Eigen::Ref<Eigen::VectorXd> h, Eigen::Ref<Eigen::MatrixXd> dh_dq) const noexcept {
  if (!sizes_ok(q, points, point_jacobians, h, dh_dq)) return false;
  const Eigen::Vector3d diff = points.col(sphere().point) - center_;
  const double dist = diff.norm();
  h(0) = dist - sphere().radius - radius_;
  if (dist > 0.0)
    return gradient_row(diff / dist, point_jacobians, sphere().point, dh_dq) && std::isfinite(h(0));
  dh_dq.row(0).setZero();
  return std::isfinite(h(0));
}

// ------------------------------------------------------------------------------------ half-space
LinkSphereHalfSpace::LinkSphereHalfSpace(LinkSphere sphere, const Eigen::Vector3d& normal, double d, double kappa,
                                         std::string name)
    : LinkSphereBarrier(sphere, kappa, std::move(name), "link_sphere_half_space"), normal_(normal), d_(d) {
  const std::string what = describe(this->name(), kind());
  if (!normal_.allFinite()) throw std::invalid_argument(what + ": normal must be finite");
  const double norm = normal_.stableNorm();
  if (!(norm > 0.0) || !std::isfinite(norm))
    throw std::invalid_argument(what + ": normal has norm " + std::to_string(norm) +
                                "; allowed: a finite, nonzero normal (it is normalized)");
  if (!std::isfinite(d)) throw std::invalid_argument(what + ": d must be finite (m)");
  normal_ /= norm;
  d_ = d / norm;
  if (!std::isfinite(d_) || std::abs(d_) > kMaxCoordinate)
    throw std::invalid_argument(what + ": d / |normal| must be at most 1e150 in absolute value");
}

bool LinkSphereHalfSpace::evaluate(const Eigen::Ref<const Eigen::VectorXd>& q,
                                   const Eigen::Ref<const Eigen::Matrix3Xd>& points,
                                   const Eigen::Ref<const Eigen::MatrixXd>& point_jacobians,
                                   Eigen::Ref<Eigen::VectorXd> h, Eigen::Ref<Eigen::MatrixXd> dh_dq) const noexcept {
  if (!sizes_ok(q, points, point_jacobians, h, dh_dq)) return false;
  return evaluate_row(points, point_jacobians, h.data(), dh_dq.data(), dh_dq.outerStride());
}

bool LinkSphereHalfSpace::evaluate_row(const Eigen::Ref<const Eigen::Matrix3Xd>& points,
                                       const Eigen::Ref<const Eigen::MatrixXd>& point_jacobians, double* h, double* dh,
                                       Eigen::Index ld) const noexcept {
  *h = normal_.dot(points.col(sphere().point)) - d_ - sphere().radius;
  return gradient_row(normal_, point_jacobians, sphere().point, dh, ld, point_jacobians.cols()) && std::isfinite(*h);
}

// ------------------------------------------------------------------------------------ box
LinkSphereBox::LinkSphereBox(LinkSphere sphere, const Eigen::Vector3d& center, const Eigen::Matrix3d& rotation,
                             const Eigen::Vector3d& half_extents, double kappa, std::string name)
    : LinkSphereBarrier(sphere, kappa, std::move(name), "link_sphere_box"),
      center_(center),
      rotation_(rotation),
      half_extents_(half_extents) {
  const std::string what = describe(this->name(), kind());
  require_vector(center_, what + ": center");
  require_vector(half_extents_, what + ": half_extents");
  if (!(half_extents_.minCoeff() > 0.0))
    throw std::invalid_argument(what + ": half_extents must all be > 0 (m)");
  if (!rotation_.allFinite() || !(rotation_.transpose() * rotation_).isApprox(Eigen::Matrix3d::Identity(), 1e-9) ||
      !(rotation_.determinant() > 0.0))
    throw std::invalid_argument(what + ": rotation must be a rotation matrix (RᵀR = I to 1e-9, det R = +1)");
}

LinkSphereBox::LinkSphereBox(LinkSphere sphere, const Eigen::Vector3d& center, const Eigen::Vector3d& half_extents,
                             double kappa, std::string name)
    : LinkSphereBox(sphere, center, Eigen::Matrix3d::Identity(), half_extents, kappa, std::move(name)) {}

double LinkSphereBox::signed_distance(const Eigen::Vector3d& p, Eigen::Vector3d& gradient) const noexcept {
  const Eigen::Vector3d r = rotation_.transpose() * (p - center_);
  const Eigen::Vector3d closest = r.cwiseMax(-half_extents_).cwiseMin(half_extents_);
  const Eigen::Vector3d out = r - closest;
  const double dist = out.norm();
  Eigen::Vector3d g_local;
  double s;
  if (dist > 0.0) {
    s = dist;
    g_local = out / dist;
  } else {
    int k = 0;
    s = std::abs(r(0)) - half_extents_(0);
    for (int i = 1; i < 3; ++i) {
      const double si = std::abs(r(i)) - half_extents_(i);
      if (si > s) {
        s = si;
        k = i;
      }
    }
    g_local.setZero();
    g_local(k) = sign_of(r(k));
  }
  gradient = rotation_ * g_local;
  return s;
}

bool LinkSphereBox::evaluate(const Eigen::Ref<const Eigen::VectorXd>& q,
                             const Eigen::Ref<const Eigen::Matrix3Xd>& points,
                             const Eigen::Ref<const Eigen::MatrixXd>& point_jacobians, Eigen::Ref<Eigen::VectorXd> h,
                             Eigen::Ref<Eigen::MatrixXd> dh_dq) const noexcept {
  if (!sizes_ok(q, points, point_jacobians, h, dh_dq)) return false;
  Eigen::Vector3d g;
  h(0) = signed_distance(points.col(sphere().point), g) - sphere().radius;
  return gradient_row(g, point_jacobians, sphere().point, dh_dq) && std::isfinite(h(0));
}

// ------------------------------------------------------------------------------------ self-collision
LinkSpherePair::LinkSpherePair(LinkSphere a, LinkSphere b, double kappa, std::string name)
    : ConfigurationBarrier(kappa, std::move(name)), a_(a), b_(b) {
  const std::string what = describe(this->name(), kind());
  require_sphere(a_, what + " sphere a");
  require_sphere(b_, what + " sphere b");
  if (a_.point == b_.point)
    throw std::invalid_argument(what + ": both spheres are on link point " + std::to_string(a_.point) +
                                "; allowed: two different link points");
}

bool LinkSpherePair::evaluate(const Eigen::Ref<const Eigen::VectorXd>& q,
                              const Eigen::Ref<const Eigen::Matrix3Xd>& points,
                              const Eigen::Ref<const Eigen::MatrixXd>& point_jacobians,
                              Eigen::Ref<Eigen::VectorXd> h, Eigen::Ref<Eigen::MatrixXd> dh_dq) const noexcept {
  if (!sizes_ok(q, points, point_jacobians, h, dh_dq)) return false;
  const Eigen::Vector3d diff = points.col(a_.point) - points.col(b_.point);
  const double dist = diff.norm();
  h(0) = dist - a_.radius - b_.radius;
  if (dist > 0.0) {
    const Eigen::Vector3d e = diff / dist;
    gradient_row(e, point_jacobians, a_.point, dh_dq);
    return gradient_row(e, point_jacobians, b_.point, dh_dq, true) && std::isfinite(h(0));
  }
  dh_dq.row(0).setZero();
  return std::isfinite(h(0));
}

// ------------------------------------------------------------------------------------ set
ConfigurationBarrierSet::ConfigurationBarrierSet(std::vector<ConfigurationBarrierPtr> barriers, int n_active,
                                                 int num_points, double dt, bool allow_kappa_above_sample_bound)
    : barriers_(std::move(barriers)), n_active_(n_active), num_points_(num_points) {
  if (n_active < 1)
    throw std::invalid_argument("configuration barriers: n_active = " + std::to_string(n_active) +
                                "; allowed: the number of active joints, >= 1");
  if (num_points < 0)
    throw std::invalid_argument("configuration barriers: num_points = " + std::to_string(num_points) +
                                "; allowed: the number of link points, >= 0");
  if (!(dt >= 0.0) || !std::isfinite(dt))
    throw std::invalid_argument("configuration barriers: dt = " + std::to_string(dt) +
                                "; allowed: the control period in s (> 0), or 0 if unknown");
  int rows = 0;
  for (std::size_t i = 0; i < barriers_.size(); ++i) {
    const auto& b = barriers_[i];
    if (!b) throw std::invalid_argument("configuration barriers: entry " + std::to_string(i) + " is null");
    const std::string what = describe(b->name(), b->kind());
    if (b->required_joints() > 0 && b->required_joints() != n_active)
      throw std::invalid_argument(what + " is for " + std::to_string(b->required_joints()) + " joints, the robot has " +
                                  std::to_string(n_active) + " active joints; allowed: exactly n_active");
    if (b->min_points() > num_points)
      throw std::invalid_argument(what + " reads link point " + std::to_string(b->min_points() - 1) + ", there are " +
                                  std::to_string(num_points) + " link points; allowed: indices 0.." +
                                  std::to_string(num_points - 1));
    detail::check_sample_bound(b->kappa(), dt, allow_kappa_above_sample_bound, what);
    row_offset_.push_back(rows);
    half_spaces_.push_back(dynamic_cast<const LinkSphereHalfSpace*>(b.get()));
    joint_limits_.push_back(dynamic_cast<const JointPositionLimits*>(b.get()));
    for (int r = 0; r < b->num_rows(); ++r) row_barrier_.push_back(static_cast<int>(i));
    rows += b->num_rows();
  }
  num_rows_ = rows;
  row_kappa_.resize(rows);
  for (int r = 0; r < rows; ++r) row_kappa_(r) = barriers_[static_cast<std::size_t>(row_barrier_[r])]->kappa();
}

bool ConfigurationBarrierSet::evaluate(const Eigen::Ref<const Eigen::VectorXd>& q,
                                       const Eigen::Ref<const Eigen::Matrix3Xd>& points,
                                       const Eigen::Ref<const Eigen::MatrixXd>& point_jacobians,
                                       Eigen::Ref<Eigen::VectorXd> h, Eigen::Ref<Eigen::MatrixXd> dh_dq) const noexcept {
  if (q.size() != n_active_ || points.cols() != num_points_ || point_jacobians.rows() != 3 * num_points_ ||
      (num_points_ > 0 && point_jacobians.cols() != n_active_) || h.size() != num_rows_ ||
      dh_dq.rows() != num_rows_ || dh_dq.cols() != n_active_)
    return false;
  // Half-spaces and joint limits (final classes: no override can differ) without the virtual call,
  // the per-barrier size checks made above, and the views; the same arithmetic as their evaluate().
  bool ok = true;
  const Eigen::Index ld = dh_dq.outerStride();
  for (std::size_t i = 0; i < barriers_.size(); ++i) {
    const int off = row_offset_[i];
    if (const LinkSphereHalfSpace* hs = half_spaces_[i]) {
      ok = hs->evaluate_row(points, point_jacobians, h.data() + off, dh_dq.data() + off, ld) && ok;
      continue;
    }
    if (const JointPositionLimits* jl = joint_limits_[i]) {
      ok = jl->evaluate_rows(q, h.data() + off, dh_dq.data() + off, ld) && ok;
      continue;
    }
    const int k = barriers_[i]->num_rows();
    ok = barriers_[i]->evaluate(q, points, point_jacobians, h.segment(off, k), dh_dq.middleRows(off, k)) && ok;
  }
  return ok;
}

bool ConfigurationBarrierSet::constraint_rows(const Eigen::Ref<const Eigen::MatrixXd>& dh_dq,
                                              const Eigen::Ref<const Eigen::VectorXd>& h,
                                              const Eigen::Ref<const Eigen::MatrixXd>& joint_map,
                                              Eigen::Ref<Eigen::MatrixXd> A, Eigen::Ref<Eigen::VectorXd> b,
                                              bool joint_map_upper_triangular) const noexcept {
  if (dh_dq.rows() != num_rows_ || dh_dq.cols() != n_active_ || h.size() != num_rows_ ||
      joint_map.rows() != n_active_ || A.rows() != num_rows_ || A.cols() != joint_map.cols() || b.size() != num_rows_)
    return false;
  // A(r, c) = −Σ_j dh_dq(r, j) joint_map(j, c), each sum from 0 in the order j = 0, 1, … (the
  // rounding of one dot product per entry): simd::negated_product_checked. Plain loops: Eigen's GEMM
  // path for a dynamic product may use a blocking workspace. With an upper triangular joint map,
  // column c sums only j ≤ c (the terms it skips are products with exact zeros).
  const Eigen::Index cols = A.cols(), n = n_active_;
  const bool tri = joint_map_upper_triangular;
  const Eigen::Index js = joint_map.outerStride();
  const double* W = joint_map.data();
  if (tri)  // the promise is checked: an entry below the diagonal that is not 0 (or NaN) is refused
    for (Eigen::Index c = 0; c < cols; ++c)
      for (Eigen::Index j = c + 1; j < n; ++j)
        if (W[c * js + j] != 0.0) return false;
  const bool finite = simd::negated_product_checked(dh_dq.data(), dh_dq.outerStride(), A.rows(), n, W, js, cols, tri,
                                                    A.data(), A.outerStride());
  b = row_kappa_.cwiseProduct(h);
  return finite && b.allFinite();
}

bool ConfigurationBarrierSet::rate(const Eigen::Ref<const Eigen::MatrixXd>& dh_dq,
                                   const Eigen::Ref<const Eigen::VectorXd>& qdot,
                                   Eigen::Ref<Eigen::VectorXd> hdot) noexcept {
  if (dh_dq.cols() != qdot.size() || hdot.size() != dh_dq.rows()) return false;
  // hdot(r) = Σ_j dh_dq(r, j) q̇_j from the first term on, in the order j = 0, 1, … (the rounding of
  // dh_dq.row(r).dot(qdot)), one column at a time so that the loop over the rows is contiguous.
  const Eigen::Index R = dh_dq.rows();
  if (dh_dq.cols() == 0) {
    hdot.setZero();
    return true;
  }
  simd::matvec_rows(dh_dq.data(), dh_dq.outerStride(), R, dh_dq.cols(), qdot.data(), hdot.data());
  return hdot.allFinite();
}

}  // namespace rangeguard

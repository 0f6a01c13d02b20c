#include "rangeguard/barriers.hpp"

#include <climits>
#include <cmath>
#include <stdexcept>
#include <string>
#include <utility>

namespace rangeguard {

namespace {
std::string describe(const std::string& name, const char* kind) { return "barrier '" + name + "' (" + kind + ")"; }

void require_block(const Eigen::VectorXd& v, int offset, const std::string& what) {
  if (v.size() < 1) throw std::invalid_argument(what + ": the position block must have dimension >= 1");
  if (!v.allFinite()) throw std::invalid_argument(what + ": entries must be finite");
  if (offset < 0) throw std::invalid_argument(what + ": offset = " + std::to_string(offset) + " must be >= 0");
  // offset + size must fit an int (min_task_dim() returns it): compare without overflowing.
  if (static_cast<long long>(offset) + static_cast<long long>(v.size()) > static_cast<long long>(INT_MAX))
    throw std::invalid_argument(what + ": offset = " + std::to_string(offset) + " with a block of " +
                                std::to_string(v.size()) + " entries exceeds the largest task dimension " +
                                std::to_string(INT_MAX) + "; allowed: 0 <= offset <= " +
                                std::to_string(static_cast<long long>(INT_MAX) - v.size()));
}
}  // namespace

namespace detail {
BarrierBase::BarrierBase(double kappa, std::string name) : kappa_(kappa), name_(std::move(name)) {
  if (!(kappa > 0.0) || !std::isfinite(kappa))
    throw std::invalid_argument("barrier '" + name_ + "': kappa = " + std::to_string(kappa) +
                                " is invalid; allowed: a finite kappa > 0 (alpha(h) = kappa * h)");
}
}  // namespace detail

BlockBarrier::BlockBarrier(double kappa, std::string name, const Eigen::VectorXd& block, int offset, const char* kind,
                           const char* block_name)
    : Barrier(kappa, std::move(name)), offset_(offset), block_size_(static_cast<int>(block.size())), kind_(kind) {
  require_block(block, offset, describe(this->name(), kind) + " " + block_name);
}

SphereObstacle::SphereObstacle(Eigen::VectorXd center, double radius, double kappa, int offset, std::string name)
    : BlockBarrier(kappa, std::move(name), center, offset, "sphere", "center"), center_(std::move(center)), radius_(radius) {
  const std::string what = describe(this->name(), kind());
  if (!(radius >= 0.0) || !std::isfinite(radius) || radius > kMaxSphereCoordinate)
    throw std::invalid_argument(what + ": radius = " + std::to_string(radius) +
                                " is invalid; allowed: 0 <= radius <= 1e150 (radius^2 must not overflow)");
  if (center_.cwiseAbs().maxCoeff() > kMaxSphereCoordinate)
    throw std::invalid_argument(what + ": center entries must be at most 1e150 in absolute value");
}

bool SphereObstacle::evaluate(const Eigen::Ref<const Eigen::VectorXd>& x, Eigen::Ref<Eigen::VectorXd> h,
                              Eigen::Ref<Eigen::MatrixXd> dh_dx) const noexcept {
  const int k = static_cast<int>(center_.size());
  const auto p = x.segment(offset(), k);
  h(0) = (p - center_).squaredNorm() - radius_ * radius_;
  dh_dx.row(0).setZero();
  dh_dx.row(0).segment(offset(), k) = 2.0 * (p - center_).transpose();
  return std::isfinite(h(0));
}

HalfSpace::HalfSpace(Eigen::VectorXd normal, double d, double kappa, int offset, std::string name)
    : BlockBarrier(kappa, std::move(name), normal, offset, "half_space", "normal"), normal_(std::move(normal)), d_(d) {
  const std::string what = describe(this->name(), kind());
  // stableNorm: a plain norm() overflows for entries above ~1e154 (normal (1e200, 0) would become a
  // zero row) and underflows below ~1e-162.
  const double norm = normal_.stableNorm();
  if (!(norm > 0.0) || !std::isfinite(norm)) throw std::invalid_argument(what + ": the normal must be nonzero");
  if (!std::isfinite(d)) throw std::invalid_argument(what + ": d must be finite");
  normal_ /= norm;
  normal_ /= normal_.norm();  // one more pass: unit norm to rounding after a tiny or huge normal
  d_ = d / norm;
  if (!std::isfinite(d_))
    throw std::invalid_argument(what + ": d / |normal| overflows; scale the normal and d together");
}

bool HalfSpace::evaluate(const Eigen::Ref<const Eigen::VectorXd>& x, Eigen::Ref<Eigen::VectorXd> h,
                         Eigen::Ref<Eigen::MatrixXd> dh_dx) const noexcept {
  const int k = static_cast<int>(normal_.size());
  h(0) = normal_.dot(x.segment(offset(), k)) - d_;
  dh_dx.row(0).setZero();
  dh_dx.row(0).segment(offset(), k) = normal_.transpose();
  return std::isfinite(h(0));
}

FunctionBarrier::FunctionBarrier(ConstraintFunction c, int task_dim, double kappa, std::string name, const char* kind)
    : Barrier(kappa, std::move(name)), c_(std::move(c)), task_dim_(task_dim), kind_(kind) {
  if (!c_) throw std::invalid_argument(describe(this->name(), kind) + ": the constraint function is empty");
  if (task_dim < 1) throw std::invalid_argument(describe(this->name(), kind) + ": task_dim must be >= 1");
}

bool FunctionBarrier::evaluate(const Eigen::Ref<const Eigen::VectorXd>& x, Eigen::Ref<Eigen::VectorXd> h,
                               Eigen::Ref<Eigen::MatrixXd> dh_dx) const noexcept {
  return evaluate_checked(x, h, dh_dx) == InputError::None;
}

InputError FunctionBarrier::evaluate_checked(const Eigen::Ref<const Eigen::VectorXd>& x,
                                             Eigen::Ref<Eigen::VectorXd> h,
                                             Eigen::Ref<Eigen::MatrixXd> dh_dx) const noexcept {
  const int rows = num_rows();
  dh_dx.topRows(rows).setZero();
  if (x.size() != task_dim_ || dh_dx.cols() != task_dim_) {  // the function writes a gradient of task_dim_
    h.head(rows).setConstant(std::nan(""));
    return InputError::StateSize;
  }
  GradientRef grad(dh_dx.row(0).transpose());
  double c = 0.0;
  try {
    c = c_(x, grad);
  } catch (...) {
    h.head(rows).setConstant(std::nan(""));
    dh_dx.topRows(rows).setZero();
    return InputError::BarrierCallbackFailed;
  }
  return write_rows(c, h, dh_dx) ? InputError::None : InputError::BarrierNotFinite;
}

GeneralInequality::GeneralInequality(ConstraintFunction c, int task_dim, double kappa, std::string name)
    : FunctionBarrier(std::move(c), task_dim, kappa, std::move(name), "inequality") {}

bool GeneralInequality::write_rows(double c, Eigen::Ref<Eigen::VectorXd> h,
                                   Eigen::Ref<Eigen::MatrixXd> dh_dx) const noexcept {
  h(0) = c;
  return std::isfinite(h(0)) && dh_dx.row(0).allFinite();
}

RelaxedEquality::RelaxedEquality(ConstraintFunction c, int task_dim, double epsilon, double kappa, std::string name)
    : FunctionBarrier(std::move(c), task_dim, kappa, std::move(name), "relaxed_equality"), epsilon_(epsilon) {
  if (!(epsilon >= 0.0) || !std::isfinite(epsilon))
    throw std::invalid_argument(describe(this->name(), kind()) + ": epsilon = " + std::to_string(epsilon) +
                                " is invalid; allowed: finite epsilon >= 0");
}

bool RelaxedEquality::write_rows(double c, Eigen::Ref<Eigen::VectorXd> h,
                                 Eigen::Ref<Eigen::MatrixXd> dh_dx) const noexcept {
  // h+ = eps - c  (gradient -dc/dx),  h- = eps + c  (gradient +dc/dx)
  dh_dx.row(1) = dh_dx.row(0);
  dh_dx.row(0) = -dh_dx.row(1);
  h(0) = epsilon_ - c;
  h(1) = epsilon_ + c;
  return std::isfinite(c) && dh_dx.topRows(2).allFinite();
}

}  // namespace rangeguard

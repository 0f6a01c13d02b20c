#include "rangeguard/range_basis.hpp"

#include <cmath>
#include <limits>
#include <stdexcept>
#include <string>

namespace rangeguard {

void RankSettings::validate() const {
  if (!(relative_tolerance >= 0.0 && relative_tolerance < 1.0))
    throw std::invalid_argument("RankSettings.relative_tolerance = " + std::to_string(relative_tolerance) +
                                " is invalid; allowed: 0 <= relative_tolerance < 1");
  if (!(absolute_tolerance >= 0.0 && std::isfinite(absolute_tolerance)))
    throw std::invalid_argument("RankSettings.absolute_tolerance = " + std::to_string(absolute_tolerance) +
                                " is invalid; allowed: a finite value >= 0");
}

RangeBasis::RangeBasis(int task_dim, int joint_dim, RankSettings settings)
    : m_(task_dim), n_(joint_dim), settings_(settings) {
  if (task_dim < 1 || joint_dim < 1)
    throw std::invalid_argument("RangeBasis: task_dim and joint_dim must be >= 1 (got " + std::to_string(task_dim) +
                                " x " + std::to_string(joint_dim) + ")");
  settings_.validate();
  svd_ = Eigen::JacobiSVD<Eigen::MatrixXd>(m_, n_, Eigen::ComputeFullU | Eigen::ComputeFullV);
  J_.setZero(m_, n_);
  U_.setZero(m_, m_);
  VSinv_.setZero(n_, std::min(m_, n_));
  pinv_.setZero(n_, m_);
  sigma_.setZero(std::min(m_, n_));
}

Status RangeBasis::compute(const Eigen::Ref<const Eigen::MatrixXd>& J) noexcept {
  if (J.rows() != m_ || J.cols() != n_ || !J.allFinite()) {
    rank_ = 0;
    U_.setIdentity();
    VSinv_.setZero();
    pinv_.setZero();
    sigma_.setZero();
    return Status::InvalidInput;
  }
  // JacobiSVD::compute takes const MatrixXd&: passing the Ref would build a heap temporary.
  J_ = J;
  svd_.compute(J_, Eigen::ComputeFullU | Eigen::ComputeFullV);
  sigma_ = svd_.singularValues();
  U_ = svd_.matrixU();
  const double smax = sigma_.size() > 0 ? sigma_(0) : 0.0;
  const double threshold = std::max(settings_.absolute_tolerance, settings_.relative_tolerance * smax);
  rank_ = 0;
  while (rank_ < sigma_.size() && sigma_(rank_) > threshold) ++rank_;
  const auto& V = svd_.matrixV();
  VSinv_.setZero();
  for (int i = 0; i < rank_; ++i) VSinv_.col(i) = V.col(i) / sigma_(i);
  pinv_.noalias() = VSinv_.leftCols(rank_) * U_.leftCols(rank_).transpose();
  return Status::Solved;
}

double RangeBasis::sigma_min() const { return sigma_.size() > 0 ? sigma_(sigma_.size() - 1) : 0.0; }
double RangeBasis::sigma_max() const { return sigma_.size() > 0 ? sigma_(0) : 0.0; }
double RangeBasis::cond() const {
  const double smin = sigma_min();
  return smin > 0.0 ? sigma_max() / smin : std::numeric_limits<double>::infinity();
}

}  // namespace rangeguard

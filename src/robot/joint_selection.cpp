#include "rangeguard/robot/joint_selection.hpp"

#include <algorithm>
#include <stdexcept>
#include <string>
#include <utility>

namespace rangeguard::robot {

JointSelection::JointSelection(int n, std::vector<int> locked) : n_(n) {
  if (n < 0) throw std::invalid_argument("JointSelection: n = " + std::to_string(n) + "; allowed: n >= 0 joints");
  std::sort(locked.begin(), locked.end());
  locked.erase(std::unique(locked.begin(), locked.end()), locked.end());
  for (int i : locked)
    if (i < 0 || i >= n)
      throw std::invalid_argument("JointSelection: locked joint index " + std::to_string(i) + " out of range 0.." +
                                  std::to_string(n - 1));
  locked_ = std::move(locked);
  for (int i = 0; i < n; ++i)
    if (!std::binary_search(locked_.begin(), locked_.end(), i)) active_.push_back(i);
}

bool JointSelection::is_locked(int i) const noexcept { return std::binary_search(locked_.begin(), locked_.end(), i); }

Status JointSelection::reduce(const Eigen::Ref<const Eigen::MatrixXd>& J, Eigen::Ref<Eigen::MatrixXd> J_active) const noexcept {
  if (J.cols() != n_ || J_active.cols() != n_active() || J_active.rows() != J.rows()) return Status::InvalidInput;
  for (std::size_t k = 0; k < active_.size(); ++k) J_active.col(static_cast<Eigen::Index>(k)) = J.col(active_[k]);
  return Status::Solved;
}

Status JointSelection::select(const Eigen::Ref<const Eigen::VectorXd>& v, Eigen::Ref<Eigen::VectorXd> v_active) const noexcept {
  if (v.size() != n_ || v_active.size() != n_active()) return Status::InvalidInput;
  for (std::size_t k = 0; k < active_.size(); ++k) v_active(static_cast<Eigen::Index>(k)) = v(active_[k]);
  return Status::Solved;
}

Status JointSelection::expand(const Eigen::Ref<const Eigen::VectorXd>& qdot_active, Eigen::Ref<Eigen::VectorXd> qdot) const noexcept {
  if (qdot.size() != n_ || qdot_active.size() != n_active()) return Status::InvalidInput;
  qdot.setZero();
  for (std::size_t k = 0; k < active_.size(); ++k) qdot(active_[k]) = qdot_active(static_cast<Eigen::Index>(k));
  return Status::Solved;
}

}  // namespace rangeguard::robot

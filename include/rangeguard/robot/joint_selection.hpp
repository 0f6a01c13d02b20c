#pragma once
/// \file joint_selection.hpp
/// Which of the n controlled joints the filter may move. Locked (failed, braked) joints keep
/// their position: their Jacobian columns are removed (the filter sees J[:, active],
/// m × n_active) and the filter's joint velocity is expanded back with zeros at them.
/// Same semantics as Python's rangeguard.tasks.JointSelection.

#include <Eigen/Core>
#include <string>
#include <vector>

#include "rangeguard/status.hpp"

namespace rangeguard::robot {

class JointSelection {
 public:
  /// n ≥ 0 joints with the given 0-based indices locked (duplicates are merged, order does not
  /// matter). Throws std::invalid_argument if n < 0 or an index is outside 0..n−1.
  explicit JointSelection(int n, std::vector<int> locked = {});

  int n() const noexcept { return n_; }
  int n_active() const noexcept { return static_cast<int>(active_.size()); }
  /// Ascending indices of the active and of the locked joints.
  const std::vector<int>& active() const noexcept { return active_; }
  const std::vector<int>& locked() const noexcept { return locked_; }
  bool is_locked(int i) const noexcept;

  /// J_active = J[:, active] (J: m × n, J_active: m × n_active). InvalidInput on a size mismatch.
  Status reduce(const Eigen::Ref<const Eigen::MatrixXd>& J, Eigen::Ref<Eigen::MatrixXd> J_active) const noexcept;
  /// v_active = v[active] (v: n, e.g. q or the joint limits).
  Status select(const Eigen::Ref<const Eigen::VectorXd>& v, Eigen::Ref<Eigen::VectorXd> v_active) const noexcept;
  /// qdot (n) with qdot[active] = qdot_active and 0 at the locked joints.
  Status expand(const Eigen::Ref<const Eigen::VectorXd>& qdot_active, Eigen::Ref<Eigen::VectorXd> qdot) const noexcept;

 private:
  int n_;
  std::vector<int> active_, locked_;
};

}  // namespace rangeguard::robot

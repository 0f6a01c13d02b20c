#include "singularity.hpp"

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <string>

namespace rangeguard {

const char* to_string(FilterWarning warning) noexcept {
  switch (warning) {
    case FilterWarning::NearSingular: return "near_singular";
    case FilterWarning::JointRateExtreme: return "joint_rate_extreme";
  }
  return "unknown";
}

void SafetyFilterSettings::validate() const {
  FilterSettings::validate();
  detail::validate_singularity(*this);
}

namespace detail {

void validate_singularity(const SafetyFilterSettings& s) {
  const SingularitySettings& g = s.singularity;
  if (!(g.damping >= 0.0) || !std::isfinite(g.damping))
    throw std::invalid_argument("singularity.damping = " + std::to_string(g.damping) +
                                " is invalid; allowed: 0 (off) or a finite value > 0 (J's units, e.g. m/rad)");
  if (g.damping > 0.0 && s.mode != FeasibilityMode::RangeSpace)
    throw std::invalid_argument(std::string("singularity.damping > 0 needs mode = range_space (mode is ") +
                                to_string(s.mode) + "); allowed: damping = 0 with any mode");
  if (!(g.damping_region >= 0.0) || !std::isfinite(g.damping_region))
    throw std::invalid_argument("singularity.damping_region = " + std::to_string(g.damping_region) +
                                " is invalid; allowed: 0 (damping in every direction) or a finite value > 0 "
                                "(J's units: damping only where sigma_i < damping_region)");
  if (!(g.warning_sigma >= 0.0) || !std::isfinite(g.warning_sigma))
    throw std::invalid_argument("singularity.warning_sigma = " + std::to_string(g.warning_sigma) +
                                " is invalid; allowed: 0 (never) or a finite value > 0 (J's units)");
  if (g.warning_joint_rate.size() > 0) {
    if (g.warning_joint_rate.size() != s.joint_dim)
      throw std::invalid_argument("singularity.warning_joint_rate has " + std::to_string(g.warning_joint_rate.size()) +
                                  " entries; allowed: empty (the joint velocity limits) or joint_dim = " +
                                  std::to_string(s.joint_dim));
    for (Eigen::Index i = 0; i < g.warning_joint_rate.size(); ++i)
      if (!(g.warning_joint_rate(i) > 0.0))
        throw std::invalid_argument("singularity.warning_joint_rate[" + std::to_string(i) + "] = " +
                                    std::to_string(g.warning_joint_rate(i)) +
                                    " is invalid; allowed: > 0 (+inf = no warning for that joint)");
  }
}

double sigma_range_min(const RangeBasis& basis) noexcept {
  const int r = basis.rank();
  return r > 0 ? basis.singular_values()(r - 1) : 0.0;
}

double direction_damping(double sigma, double lambda, double region) noexcept {
  if (region <= 0.0) return lambda;
  if (sigma >= region) return 0.0;
  const double t = sigma / region;
  return lambda * std::sqrt((1.0 - t) * (1.0 + t));
}

void damped_range_maps(const RangeBasis& basis, double lambda, double region, Eigen::Ref<Eigen::MatrixXd> task_map,
                       Eigen::Ref<Eigen::MatrixXd> joint_map, Eigen::Ref<Eigen::VectorXd> effort) noexcept {
  const int r = basis.rank();
  const auto& sigma = basis.singular_values();
  const auto Ur = basis.range();
  const auto VS = basis.range_to_joint();  // columns v_i / σ_i
  for (int i = 0; i < r; ++i) {
    const double li = direction_damping(sigma(i), lambda, region);
    const double norm = std::hypot(sigma(i), li);  // √(σ² + λ_i²) without overflow; σ exactly when λ_i = 0
    const double a = sigma(i) / norm;
    const double e = li / norm;
    task_map.col(i) = a * Ur.col(i);
    joint_map.col(i) = a * VS.col(i);
    effort(i) = e * e;
  }
}

unsigned singularity_warnings(const SafetyFilterSettings& s, bool decomposed, double sigma_r,
                              const Eigen::Ref<const Eigen::VectorXd>* qdot) noexcept {
  unsigned w = 0u;
  if (decomposed && sigma_r < s.singularity.warning_sigma) w |= static_cast<unsigned>(FilterWarning::NearSingular);
  if (qdot) {
    const Eigen::VectorXd& level =
        s.singularity.warning_joint_rate.size() > 0 ? s.singularity.warning_joint_rate : s.joint_velocity_limit;
    // The verification's slack (FilterSettings::verification_tolerance): a limit held as an active
    // row is not a warning.
    const double tau = s.verification_tolerance;
    for (Eigen::Index i = 0; i < level.size(); ++i)
      if (std::isfinite(level(i)) && std::abs((*qdot)(i)) > level(i) + tau * std::max(1.0, level(i))) {
        w |= static_cast<unsigned>(FilterWarning::JointRateExtreme);
        break;
      }
  }
  return w;
}

}  // namespace detail
}  // namespace rangeguard

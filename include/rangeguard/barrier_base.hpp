#pragma once
/// \file barrier_base.hpp
/// What task barriers (barriers.hpp) and configuration barriers (configuration_barriers.hpp) have in
/// common: a name and the class-K gain κ of α(h) = κ h.

#include <string>

namespace rangeguard::detail {

/// Name and gain of a barrier. The constructor throws std::invalid_argument unless κ is finite and > 0.
class BarrierBase {
 public:
  /// Class-K gain κ > 0 of α(h) = κ h, 1/s.
  double kappa() const { return kappa_; }
  const std::string& name() const { return name_; }

 protected:
  BarrierBase(double kappa, std::string name);
  ~BarrierBase() = default;

 private:
  double kappa_;
  std::string name_;
};

}  // namespace rangeguard::detail

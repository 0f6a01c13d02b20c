#pragma once
// The sample-and-hold bound on a barrier's class-K gain (paper eq. 35), one rule for every barrier kind
// (task barriers, configuration barriers, in a filter, in a ConfigurationBarrierSet, in a controller):
// with a known sample time dt > 0, kappa <= 1/dt unless allow_kappa_above_sample_bound is set.
#include <sstream>
#include <stdexcept>
#include <string>

namespace rangeguard::detail {

// Throws std::invalid_argument naming the barrier (`what`), its kappa, the bound and how to pass.
inline void check_sample_bound(double kappa, double dt, bool allow_kappa_above_sample_bound, const std::string& what) {
  if (!(dt > 0.0) || allow_kappa_above_sample_bound) return;
  const double bound = 1.0 / dt;
  if (kappa > bound * (1.0 + 1e-12)) {
    std::ostringstream msg;
    msg << what << ": kappa = " << kappa << " exceeds the sample-and-hold bound 1/dt = " << bound << " (dt = " << dt
        << " s, paper eq. 35); allowed: kappa <= 1/dt = " << bound << ", or allow_kappa_above_sample_bound = true";
    throw std::invalid_argument(msg.str());
  }
}

}  // namespace rangeguard::detail

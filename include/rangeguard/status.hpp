#pragma once
/// \file status.hpp
/// Status codes returned by every real-time call of rangeguard.

#include <array>

namespace rangeguard {

/// Outcome of a solve or filter call.
/// Solved = 0; degraded-but-usable results are positive; failures are negative.
/// On every negative status the filters return their documented safe fallback
/// (u* = 0, qdot* = 0).
enum class Status : int {
  Solved = 0,                ///< optimal to the solver's tolerance
  SolvedRegularized = 1,     ///< solved after adding the configured Hessian regularization
  InvalidInput = -1,         ///< NaN/Inf, wrong sizes, or l > u
  Infeasible = -2,           ///< the constraints admit no point
  NotPositiveDefinite = -3,  ///< Hessian is not (numerically) positive definite
  MaxIterations = -4,        ///< iteration limit reached before optimality
};

/// Every Status value, in declaration order. The Python bindings are tested against it.
inline constexpr std::array<Status, 6> kAllStatuses = {
    Status::Solved,     Status::SolvedRegularized,   Status::InvalidInput,
    Status::Infeasible, Status::NotPositiveDefinite, Status::MaxIterations};

/// Stable snake_case name of a status ("solved", "infeasible", ...).
const char* to_string(Status status) noexcept;

/// True for Solved and every degraded-but-usable (positive) status.
constexpr bool is_success(Status status) noexcept { return static_cast<int>(status) >= 0; }

}  // namespace rangeguard

#pragma once
/// \file status.hpp
/// Status codes returned by every real-time call of rangeguard, and the reason an input was refused.

#include <array>

namespace rangeguard {

/// Outcome of a solve or filter call.
/// Solved = 0; degraded-but-usable results are positive; failures are negative.
/// On every negative status the filters return their documented safe fallback
/// (u* = 0, qdot* = 0).
///
/// Test success with is_success(status) (C++) or rangeguard.is_success(status) / out.ok (Python),
/// never with the status's truth value: Solved is 0. (In Python, bool(Status.X) raises TypeError.)
enum class Status : int {
  Solved = 0,                ///< optimal to the solver's tolerance (and, in the filters, verified)
  SolvedRegularized = 1,     ///< solved after adding the configured Hessian regularization
  /// The constraints admitted no point, and the filter's least-violation recovery
  /// (SafetyFilterSettings::infeasible = LeastViolation, docs/recovery.md) relaxed barrier rows by the
  /// smallest weighted slack (FilterOutput::slack); joint-rate rows hold. Usable, verified like Solved.
  Relaxed = 2,
  InvalidInput = -1,         ///< NaN/Inf, wrong sizes, out-of-range magnitudes, or l > u (see InputError)
  Infeasible = -2,           ///< the constraints admit no point
  NotPositiveDefinite = -3,  ///< Hessian is not (numerically) positive definite
  MaxIterations = -4,        ///< iteration limit reached before optimality
  Busy = -5,                 ///< the object is already in use by another call (concurrent or re-entrant use)
  NumericalError = -6,       ///< the answer is not finite, or fails the post-solve check of the constraints
};

/// Every Status value, in declaration order. The Python bindings are tested against it.
inline constexpr std::array<Status, 9> kAllStatuses = {
    Status::Solved,     Status::SolvedRegularized,   Status::Relaxed,      Status::InvalidInput, Status::Infeasible,
    Status::NotPositiveDefinite, Status::MaxIterations, Status::Busy,    Status::NumericalError};

/// Stable snake_case name of a status ("solved", "infeasible", ...).
const char* to_string(Status status) noexcept;

/// True for Solved and every degraded-but-usable (positive) status.
constexpr bool is_success(Status status) noexcept { return static_cast<int>(status) >= 0; }

/// Why a filter step (or an online setting change) was refused with Status::InvalidInput:
/// which input, and which check. None on every other status.
enum class InputError : int {
  None = 0,                    ///< the inputs passed every check
  OutputSize = 1,              ///< the FilterOutput was not sized by this filter's make_output()
  JacobianShape = 2,           ///< J is not task_dim x joint_dim (e.g. transposed)
  JacobianNotFinite = 3,       ///< J has NaN or Inf entries
  JacobianMagnitude = 4,       ///< an entry of J exceeds kMaxInputMagnitude in absolute value
  StateSize = 5,               ///< x does not have task_dim entries
  StateNotFinite = 6,          ///< x has NaN or Inf entries
  StateMagnitude = 7,          ///< an entry of x exceeds kMaxInputMagnitude
  NominalSize = 8,             ///< u_nom does not have task_dim entries
  NominalNotFinite = 9,        ///< u_nom has NaN or Inf entries
  NominalMagnitude = 10,       ///< an entry of u_nom exceeds kMaxInputMagnitude
  BarrierNotFinite = 11,       ///< a barrier value or gradient is NaN or Inf
  BarrierMagnitude = 12,       ///< a barrier value, gradient entry or κh exceeds kMaxInputMagnitude
  BarrierCallbackFailed = 13,  ///< a user constraint function threw (in Python: raised an exception)
  JointLimitSize = 14,         ///< a new joint-velocity limit does not have joint_dim entries
  JointLimitInvalid = 15,      ///< a new joint-velocity limit entry is not > 0 (NaN included; +inf allowed)
  JointLimitsNotConfigured = 16,  ///< set_joint_velocity_limit on a filter built without limits
  ConfigurationSize = 17,      ///< configuration input (q, link points, point Jacobians) of the wrong size
  ConfigurationMissing = 18,   ///< a filter with configuration barriers was called without configuration input
  BarrierMarginSize = 19,      ///< a barrier margin (set_barrier_margin) does not have one entry per row
  BarrierMarginInvalid = 20,   ///< a barrier margin entry is not finite or is < 0
};

/// Every InputError value, in declaration order. The Python bindings are tested against it.
inline constexpr std::array<InputError, 21> kAllInputErrors = {
    InputError::None,              InputError::OutputSize,        InputError::JacobianShape,
    InputError::JacobianNotFinite, InputError::JacobianMagnitude, InputError::StateSize,
    InputError::StateNotFinite,    InputError::StateMagnitude,    InputError::NominalSize,
    InputError::NominalNotFinite,  InputError::NominalMagnitude,  InputError::BarrierNotFinite,
    InputError::BarrierMagnitude,  InputError::BarrierCallbackFailed, InputError::JointLimitSize,
    InputError::JointLimitInvalid, InputError::JointLimitsNotConfigured, InputError::ConfigurationSize,
    InputError::ConfigurationMissing, InputError::BarrierMarginSize, InputError::BarrierMarginInvalid};

/// Stable snake_case name of an input error ("jacobian_shape", "barrier_callback_failed", ...).
const char* to_string(InputError error) noexcept;

/// One-sentence description of an input error for messages and logs (what was wrong, what is allowed).
const char* describe(InputError error) noexcept;

/// Largest absolute value the filters accept in J, x, u_nom and in barrier values and gradients.
/// Beyond it, products and squares in the QP could overflow; such steps are InvalidInput.
inline constexpr double kMaxInputMagnitude = 1e100;

}  // namespace rangeguard

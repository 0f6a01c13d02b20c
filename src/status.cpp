#include "rangeguard/status.hpp"

namespace rangeguard {

const char* to_string(Status status) noexcept {
  switch (status) {
    case Status::Solved: return "solved";
    case Status::SolvedRegularized: return "solved_regularized";
    case Status::Relaxed: return "relaxed";
    case Status::InvalidInput: return "invalid_input";
    case Status::Infeasible: return "infeasible";
    case Status::NotPositiveDefinite: return "not_positive_definite";
    case Status::MaxIterations: return "max_iterations";
    case Status::Busy: return "busy";
    case Status::NumericalError: return "numerical_error";
  }
  return "unknown";
}

const char* to_string(InputError error) noexcept {
  switch (error) {
    case InputError::None: return "none";
    case InputError::OutputSize: return "output_size";
    case InputError::JacobianShape: return "jacobian_shape";
    case InputError::JacobianNotFinite: return "jacobian_not_finite";
    case InputError::JacobianMagnitude: return "jacobian_magnitude";
    case InputError::StateSize: return "state_size";
    case InputError::StateNotFinite: return "state_not_finite";
    case InputError::StateMagnitude: return "state_magnitude";
    case InputError::NominalSize: return "nominal_size";
    case InputError::NominalNotFinite: return "nominal_not_finite";
    case InputError::NominalMagnitude: return "nominal_magnitude";
    case InputError::BarrierNotFinite: return "barrier_not_finite";
    case InputError::BarrierMagnitude: return "barrier_magnitude";
    case InputError::BarrierCallbackFailed: return "barrier_callback_failed";
    case InputError::JointLimitSize: return "joint_limit_size";
    case InputError::JointLimitInvalid: return "joint_limit_invalid";
    case InputError::JointLimitsNotConfigured: return "joint_limits_not_configured";
    case InputError::ConfigurationSize: return "configuration_size";
    case InputError::ConfigurationMissing: return "configuration_missing";
    case InputError::BarrierMarginSize: return "barrier_margin_size";
    case InputError::BarrierMarginInvalid: return "barrier_margin_invalid";
  }
  return "unknown";
}

const char* describe(InputError error) noexcept {
  switch (error) {
    case InputError::None: return "no input error";
    case InputError::OutputSize:
      return "the output was not sized for this filter; use the filter's make_output()";
    case InputError::JacobianShape: return "J must be task_dim x joint_dim (is it transposed?)";
    case InputError::JacobianNotFinite: return "J has NaN or infinite entries";
    case InputError::JacobianMagnitude: return "an entry of J exceeds 1e100 in absolute value";
    case InputError::StateSize: return "x must have task_dim entries";
    case InputError::StateNotFinite: return "x has NaN or infinite entries";
    case InputError::StateMagnitude: return "an entry of x exceeds 1e100 in absolute value";
    case InputError::NominalSize: return "u_nom must have task_dim entries";
    case InputError::NominalNotFinite: return "u_nom has NaN or infinite entries";
    case InputError::NominalMagnitude: return "an entry of u_nom exceeds 1e100 in absolute value";
    case InputError::BarrierNotFinite: return "a barrier value or gradient is NaN or infinite";
    case InputError::BarrierMagnitude:
      return "a barrier value, gradient entry or kappa*h exceeds 1e100 in absolute value";
    case InputError::BarrierCallbackFailed:
      return "a barrier's constraint function raised an exception or returned a malformed result";
    case InputError::JointLimitSize: return "the joint velocity limit must have joint_dim entries";
    case InputError::JointLimitInvalid:
      return "every joint velocity limit must be > 0 (+inf = unlimited; NaN is not allowed)";
    case InputError::JointLimitsNotConfigured:
      return "the filter was built without joint velocity limits; build it with limits to change them online";
    case InputError::ConfigurationSize:
      return "configuration input must be q (joint_dim active joints), link points 3 x P and their Jacobians "
             "3P x joint_dim, with P the configuration barrier set's num_points";
    case InputError::ConfigurationMissing:
      return "the filter has configuration barriers; call filter(J, x, u_nom, q, points, point_jacobians, out)";
    case InputError::BarrierMarginSize:
      return "barrier margins need one entry per task-barrier row and one per configuration row";
    case InputError::BarrierMarginInvalid: return "every barrier margin must be finite and >= 0";
  }
  return "unknown input error";
}

}  // namespace rangeguard

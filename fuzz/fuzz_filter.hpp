#pragma once
// What the filter harnesses (SafetyFilter, JointSpaceFilter) share around their settings: the sizes
// that open every input, the contract's context, and one step's (J, x, u_nom) with its checks.
#include <Eigen/Core>
#include <cstdio>
#include <cstdlib>

#include "filter_checks.hpp"
#include "fuzz_barriers.hpp"
#include "fuzz_input.hpp"
#include "rangeguard/safety_filter.hpp"

namespace rangeguard_fuzz {

/// Settings (SafetyFilterSettings, JointSpaceFilterSettings) with the sizes of the first two bytes:
/// task_dim in [1, 12], then joint_dim in [1, 9].
template <class Settings>
Settings decode_sizes(FuzzInput& in) {
  Settings s;
  s.task_dim = in.integer(1, 12);
  s.joint_dim = in.integer(1, 9);
  return s;
}

/// The contract's context for a filter with settings s (after decode_common_settings): its joint
/// velocity limit and the documented verification floor.
inline rangeguard_checks::CheckContext check_context(const rangeguard::FilterSettings& s) {
  rangeguard_checks::CheckContext ctx;
  ctx.joint_velocity_limit = s.joint_velocity_limit;
  ctx.certificate_absolute_floor = s.verification_tolerance;
  return ctx;
}

/// One filter() call's inputs: J (task_dim x joint_dim of s), x and u_nom (task_dim), each after a
/// flag byte that allows the special values.
struct StepInput {
  Eigen::MatrixXd J;
  Eigen::VectorXd x, u_nom;
};

inline StepInput decode_step(FuzzInput& in, const rangeguard::FilterSettings& s) {
  const int m = s.task_dim, n = s.joint_dim;
  StepInput step;
  step.J = in.matrix(m, n, in.flag());
  step.x = in.vector(m, in.flag());
  step.u_nom = in.vector(m, in.flag());
  return step;
}

/// Runs filter.filter() on the step and aborts (a finding) if the output breaks the contract, after
/// printing the case.
template <class Filter>
void check_step(Filter& filter, const rangeguard_checks::CheckContext& ctx, const StepInput& step,
                rangeguard::FilterOutput& out) {
  const rangeguard::Status st = filter.filter(step.J, step.x, step.u_nom, out);
  const char* why = rangeguard_checks::check_filter_output(ctx, step.J, step.x, step.u_nom, st, out);
  if (why) dump_case(filter.settings(), step.J, step.x, step.u_nom, out, ctx.barriers);
  RG_FUZZ_CHECK(why == nullptr, why);
}

}  // namespace rangeguard_fuzz

#include "rangeguard/joint_space_filter.hpp"

#include <cmath>
#include <limits>
#include <stdexcept>
#include <string>
#include <utility>

#include "filter_common.hpp"

namespace rangeguard {

namespace {
const JointSpaceFilterSettings& validated(const JointSpaceFilterSettings& s) {
  s.validate();
  if (!(s.regularization >= 0.0) || !std::isfinite(s.regularization))
    throw std::invalid_argument("regularization = " + std::to_string(s.regularization) +
                                " is invalid; allowed: 0 (none, the paper's eq. 37) or a finite value > 0");
  return s;
}
}  // namespace

JointSpaceFilter::JointSpaceFilter(JointSpaceFilterSettings settings, std::vector<BarrierPtr> barriers)
    : settings_(validated(settings)),
      barriers_(std::move(barriers)),
      num_barrier_rows_(detail::validate_barriers(settings_, barriers_)),
      solver_(settings_.joint_dim, 0, num_barrier_rows_ + static_cast<int>(settings_.joint_velocity_limit.size()),
              settings_.qp),
      result_(solver_.make_result()) {
  if (settings_.regularization > 0.0) solver_.set_pivot_floor(0.5 * settings_.regularization);
  const int m = settings_.task_dim, n = settings_.joint_dim;
  nin_ = num_barrier_rows_ + static_cast<int>(settings_.joint_velocity_limit.size());
  G_.setZero(num_barrier_rows_, m);
  hval_.setZero(num_barrier_rows_);
  WJ_.setZero(m, n);
  H_.setZero(n, n);
  g_.setZero(n);
  C_.setZero(nin_, n);
  l_.setZero(nin_);
  uvec_.setZero(nin_);
  empty_eq_.setZero(0, n);
  empty_beq_.setZero(0);
  work_.setZero(m);
  const int nl = static_cast<int>(settings_.joint_velocity_limit.size());
  if (nl > 0) {
    C_.bottomRows(nl).setIdentity();
    l_.tail(nl) = -settings_.joint_velocity_limit;
    uvec_.tail(nl) = settings_.joint_velocity_limit;
  }
}

FilterOutput JointSpaceFilter::make_output() const {
  return detail::make_output(settings_.task_dim, settings_.joint_dim, num_barrier_rows_,
                             settings_.joint_velocity_limit.size() > 0);
}

Status JointSpaceFilter::assemble(const Eigen::Ref<const Eigen::MatrixXd>& J,
                                  const Eigen::Ref<const Eigen::VectorXd>& x,
                                  const Eigen::Ref<const Eigen::VectorXd>& u_nom, InputError& error) noexcept {
  error = detail::check_inputs(settings_, J, x, u_nom);
  if (error != InputError::None) {
    hval_.setConstant(std::numeric_limits<double>::quiet_NaN());  // nothing was evaluated this step
    return Status::InvalidInput;
  }
  error = detail::evaluate_barriers(barriers_, x, hval_, G_);
  if (error != InputError::None) return Status::InvalidInput;
  // H = JᵀWJ + λI, g = −JᵀW u_nom.
  if (settings_.weight.size() == 0)
    WJ_ = J;
  else
    WJ_.noalias() = settings_.weight * J;
  H_.noalias() = J.transpose() * WJ_;
  H_.diagonal().array() += settings_.regularization;
  g_.noalias() = WJ_.transpose() * u_nom;  // negated in place: -(A * b) would allocate a temporary
  g_ *= -1.0;
  const int nb = num_barrier_rows_;
  if (nb > 0) {
    C_.topRows(nb).noalias() = G_ * J;
    C_.topRows(nb) *= -1.0;
    detail::set_barrier_bounds(barriers_, hval_, l_.head(nb), uvec_.head(nb));
  }
  const int nl = static_cast<int>(settings_.joint_velocity_limit.size());
  if (nl > 0) {  // identity rows (norm 1): the QP holds them in rad/s already
    l_.tail(nl) = -settings_.joint_velocity_limit;
    uvec_.tail(nl) = settings_.joint_velocity_limit;
  }
  return Status::Solved;
}

Status JointSpaceFilter::filter(const Eigen::Ref<const Eigen::MatrixXd>& J,
                                const Eigen::Ref<const Eigen::VectorXd>& x,
                                const Eigen::Ref<const Eigen::VectorXd>& u_nom, FilterOutput& out) noexcept {
  const auto t0 = detail::Clock::now();
  const int m = settings_.task_dim, n = settings_.joint_dim, nb = num_barrier_rows_;
  const int nl = static_cast<int>(settings_.joint_velocity_limit.size());
  const bool sized = detail::output_matches(out, m, n, nb, nl);
  detail::BusyGuard guard(busy_);
  if (const Status entry = detail::check_step_entry(out, sized, guard, t0); entry != Status::Solved) return entry;
  out.iterations = 0;
  out.solve_time_us = 0.0;
  out.rank = -1;
  out.sigma_min = 0.0;
  InputError error = InputError::None;
  Status status = assemble(J, x, u_nom, error);
  out.decomposition_time_us = detail::elapsed_us(t0);
  out.h = hval_;
  if (status != Status::Solved) {
    detail::set_fallback(out, status, error);  // iterations and solve time stay this call's (0)
    out.total_time_us = detail::elapsed_us(t0);
    return status;
  }
  // Solved in q̇ / s, s the power of two nearest the unconstrained q̇'s size ‖g‖∞ / max diag(H) or
  // the velocity violated barrier rows demand, so that the solver's absolute tolerances are relative
  // (as in SafetyFilter::scale_problem; ½ vᵀHv + (g/s)ᵀv, l/s ≤ C v ≤ u/s, q̇ = s v).
  const double hmax = H_.diagonal().maxCoeff();
  const double scale = detail::power_of_two_scale(std::max(
      hmax > 0.0 ? g_.cwiseAbs().maxCoeff() / hmax : 0.0, detail::demanded_velocity(C_, uvec_, nb)));
  g_ /= scale;
  l_ /= scale;
  uvec_ /= scale;
  status = solver_.solve(H_, g_, empty_eq_, empty_beq_, C_, l_, uvec_, result_);
  out.iterations = result_.iterations;
  out.solve_time_us = result_.solve_time_us;
  if (!is_success(status)) {
    detail::set_fallback(out, status);
    out.total_time_us = detail::elapsed_us(t0);
    return status;
  }
  out.qdot = result_.x() * scale;
  out.u.noalias() = J * out.qdot;
  out.u_exec = out.u;
  out.hdot.noalias() = G_ * out.u_exec;
  const double request = u_nom.size() ? u_nom.cwiseAbs().maxCoeff() : 0.0;
  // The QP's row tolerance is allowed in the task's units (the rows ∂h/∂x and the request), as for
  // SafetyFilter: a row of −∂h/∂x J with an entry of 1e54 met to the QP's tolerance per unit-normalised
  // row may still miss the certificate by far more than any double answer needs to (NumericalError).
  if (!detail::verify_step(settings_, barriers_, hval_, G_, G_, out.u_exec, request,
                           std::numeric_limits<double>::infinity(), J, out)) {
    detail::set_fallback(out, Status::NumericalError);
    out.total_time_us = detail::elapsed_us(t0);
    return Status::NumericalError;
  }
  detail::report_active(result_, nb, nl, out);
  out.qp_cost = detail::weighted_cost(settings_.weight, out.u, u_nom, work_);
  out.status = settings_.regularization > 0.0 ? Status::SolvedRegularized : status;
  out.input_error = InputError::None;
  out.total_time_us = detail::elapsed_us(t0);
  return out.status;
}

Status JointSpaceFilter::set_joint_velocity_limit(const Eigen::Ref<const Eigen::VectorXd>& limit,
                                                  InputError* error) noexcept {
  return detail::set_joint_limit(busy_, settings_, limit, error);  // assemble() copies it into the bounds
}

QpProblem JointSpaceFilter::build_problem(const Eigen::Ref<const Eigen::MatrixXd>& J,
                                          const Eigen::Ref<const Eigen::VectorXd>& x,
                                          const Eigen::Ref<const Eigen::VectorXd>& u_nom) {
  detail::BusyGuard guard(busy_);
  if (!guard.owned()) throw std::runtime_error("build_problem: the filter is busy with another call");
  InputError error = InputError::None;
  if (assemble(J, x, u_nom, error) != Status::Solved)
    throw std::invalid_argument(std::string(detail::kBuildProblemInputError) + ": " + describe(error));
  return detail::copy_problem(H_, g_, empty_eq_, empty_beq_, C_, l_, uvec_);
}

}  // namespace rangeguard

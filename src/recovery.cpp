// SafetyFilter: least-violation recovery of infeasible steps and per-row barrier margins
// (docs/recovery.md, docs/sampled_data.md). The rest of the filter is in safety_filter.cpp.
#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>
#include <string>

#include "filter_common.hpp"
#include "rangeguard/safety_filter.hpp"

namespace rangeguard {

namespace {
constexpr double kInf = std::numeric_limits<double>::infinity();
// Weight of the tracking term in the least-violation stage, relative to the largest slack weight and
// to H's largest diagonal entry: small enough that the slack is the least violation to ~1e-6 relative
// (docs/recovery.md), large enough that the stage's Hessian passes the solver's definiteness test.
constexpr double kTrackingWeight = 1e-8;
}  // namespace

const char* to_string(InfeasibleResponse response) noexcept {
  switch (response) {
    case InfeasibleResponse::Stop: return "stop";
    case InfeasibleResponse::LeastViolation: return "least_violation";
  }
  return "unknown";
}

InfeasibleResponse infeasible_response_from_string(const std::string& name) {
  for (InfeasibleResponse r : {InfeasibleResponse::Stop, InfeasibleResponse::LeastViolation})
    if (name == to_string(r)) return r;
  throw std::invalid_argument("unknown infeasible response '" + name + "'; allowed: stop, least_violation");
}

namespace detail {
int relaxation_variables(const SafetyFilterSettings& s, int soft_rows) noexcept {
  return s.infeasible == InfeasibleResponse::LeastViolation ? s.task_dim + soft_rows : 0;
}
}  // namespace detail

void SafetyFilter::allocate_recovery() {
  const int nb = num_barrier_rows_, nc = num_config_rows_, ns = nb + nc;
  const auto response = settings_.infeasible;
  if (response != InfeasibleResponse::Stop && response != InfeasibleResponse::LeastViolation)
    throw std::invalid_argument("infeasible = " + std::to_string(static_cast<int>(response)) +
                                " is invalid; allowed: stop, least_violation");
  const auto& w = settings_.relaxation_weight;
  if (w.size() != 0) {
    if (w.size() != ns)
      throw std::invalid_argument("relaxation_weight has " + std::to_string(w.size()) +
                                  " entries; allowed: empty (1 per row) or one per barrier row = " +
                                  std::to_string(nb) + " task-barrier rows + " + std::to_string(nc) +
                                  " configuration rows");
    for (Eigen::Index i = 0; i < w.size(); ++i)
      if (!(w(i) > 0.0) || !std::isfinite(w(i)))
        throw std::invalid_argument("relaxation_weight[" + std::to_string(i) + "] = " + std::to_string(w(i)) +
                                    " is invalid; allowed: finite and > 0");
  }
  margin_.setZero(nb);
  config_margin_.setZero(nc);
  offset_.setZero(nb);
  config_offset_.setZero(nc);
  slack_.setZero(ns);
  if (response != InfeasibleResponse::LeastViolation) return;
  if (w.size())
    relax_weight_ = w;
  else
    relax_weight_.setOnes(ns);
  const int nvar = relax_solver_.max_variables(), rows = relax_solver_.max_inequalities();
  Hx_.setZero(nvar, nvar);
  gx_.setZero(nvar);
  Cx_.setZero(rows, nvar);
  lx_.setZero(rows);
  ux_.setZero(rows);
  Aeqx_.setZero(relax_solver_.max_equalities(), nvar);
  beqx_.setZero(relax_solver_.max_equalities());
}

// Least-violation stage in w = (v, σ):
//   minimize  ½ ε (v − v_nom)ᵀ H (v − v_nom) + ½ Σ ω_k σ_k²      (ε = kTrackingWeight · max ω / max diag H)
//   s.t.      A_eq v = 0,  hard rows l ≤ C v ≤ u,  soft rows C_k v − σ_k ≤ u_k,  σ ≥ 0.
// The soft rows are the task-barrier rows [0, nb) and the configuration rows [nb + nl, nb + nl + nc).
void SafetyFilter::assemble_relaxation() noexcept {
  const int nb = num_barrier_rows_, nc = num_config_rows_, ns = nb + nc;
  const int nl = static_cast<int>(settings_.joint_velocity_limit.size());
  const int nv = nvar_, nw = nvar_ + ns;
  const auto H = hessian();  // nv = nvar_
  const double hmax = nv > 0 ? H.diagonal().maxCoeff() : 1.0;
  const double eps = kTrackingWeight * relax_weight_.maxCoeff() / (hmax > 0.0 ? hmax : 1.0);
  auto Hx = Hx_.topLeftCorner(nw, nw);
  Hx.setZero();
  Hx.topLeftCorner(nv, nv) = H;
  Hx.topLeftCorner(nv, nv) *= eps;
  for (int k = 0; k < ns; ++k) Hx(nv + k, nv + k) = relax_weight_(k);
  gx_.head(nv) = g_.head(nv);
  gx_.head(nv) *= eps;
  gx_.segment(nv, ns).setZero();

  auto Cx = Cx_.topLeftCorner(nin_ + ns, nw);
  Cx.setZero();
  Cx.topLeftCorner(nin_, nv) = C_.topLeftCorner(nin_, nv);
  lx_.head(nin_) = l_.head(nin_);
  ux_.head(nin_) = uvec_.head(nin_);
  for (int k = 0; k < ns; ++k) {
    const int row = k < nb ? k : nl + k;  // QP row of soft row k
    Cx(row, nv + k) = -1.0;               // C_k v − σ_k ≤ u_k
    Cx(nin_ + k, nv + k) = 1.0;           // σ_k ≥ 0
    lx_(nin_ + k) = 0.0;
    ux_(nin_ + k) = kInf;
  }
  if (neq_ > 0) {
    auto A = Aeqx_.topLeftCorner(neq_, nw);
    A.setZero();
    A.leftCols(nv) = Aeq_.topLeftCorner(neq_, nv);
    beqx_.head(neq_).setZero();
  }
}

Status SafetyFilter::solve_least_violation(int& iterations, double& solve_time_us) noexcept {
  const int nb = num_barrier_rows_, nc = num_config_rows_, ns = nb + nc;
  const int nl = static_cast<int>(settings_.joint_velocity_limit.size());
  const int nv = nvar_, nw = nvar_ + ns;
  iterations = 0;
  solve_time_us = 0.0;
  if (ns == 0) return Status::Infeasible;  // nothing to relax: hard rows alone conflict
  assemble_relaxation();
  Status status = relax_solver_.solve(Hx_.topLeftCorner(nw, nw), gx_.head(nw), Aeqx_.topLeftCorner(neq_, nw),
                                      beqx_.head(neq_), Cx_.topLeftCorner(nin_ + ns, nw), lx_.head(nin_ + ns),
                                      ux_.head(nin_ + ns), relax_result_);
  iterations += relax_result_.iterations;
  solve_time_us += relax_result_.solve_time_us;
  if (!is_success(status)) return status;
  // The slack of each soft row is the violation its stage-1 point v₁ needs: v₁ is then feasible for
  // the relaxed QP (up to rounding), which is solved for the closest velocity with that slack fixed.
  const auto w = relax_result_.x();
  for (int k = 0; k < ns; ++k) {
    const int row = k < nb ? k : nl + k;
    double cv = 0.0;
    for (int j = 0; j < nv; ++j) cv += C_(row, j) * w(j);
    const double s = cv - uvec_(row);
    // plus the rounding of cv − u and of u + s (4 ε of the terms), so that v₁ stays feasible for the
    // relaxed row after the sum is rounded, even when stage 2 runs at a much smaller scale (below)
    const double rounding = 4.0 * std::numeric_limits<double>::epsilon() * (std::abs(cv) + std::abs(uvec_(row)));
    slack_(k) = s > 0.0 && std::isfinite(s) ? s + rounding : 0.0;
    uvec_(row) += slack_(k);
  }
  // The velocity scale was chosen for the demand of the violated rows; relaxed, they may demand far
  // less (a row asking for 2.7e12 relaxed to 1e-5), and the other rows' bounds would then sit below
  // the QP's absolute tolerance (found by fuzz_safety_filter: a relaxed wall row answered 15 m/s off
  // at scale 2.2e12). Stage 2 is solved at the scale of the relaxed problem (powers of two: exact).
  {
    const int first_config = nb + nl;
    const double old_scale = velocity_scale_;
    const double demand =
        old_scale * std::max(detail::demanded_velocity(C_.topLeftCorner(nb, nv), uvec_.head(nb), nb),
                             detail::demanded_velocity(C_.block(first_config, 0, nc, nv),
                                                       uvec_.segment(first_config, nc), nc));
    const double new_scale = detail::power_of_two_scale(std::max(request_, demand));
    const double factor = old_scale / new_scale;
    if (factor != 1.0) {
      g_.head(nv) *= factor;
      l_.head(nin_) *= factor;
      uvec_.head(nin_) *= factor;
      slack_.head(ns) *= factor;
      velocity_scale_ = new_scale;
    }
  }
  status = solver_.solve(hessian(), g_.head(nv), Aeq_.topLeftCorner(neq_, nv), beq_.head(neq_),
                         C_.topLeftCorner(nin_, nv), l_.head(nin_), uvec_.head(nin_), result_);
  iterations += result_.iterations;
  solve_time_us += result_.solve_time_us;
  return status;
}

void SafetyFilter::set_bound_offsets(bool relaxed) noexcept {
  const int nb = num_barrier_rows_, nc = num_config_rows_;
  for (int i = 0; i < nb; ++i) offset_(i) = (relaxed ? slack_(i) * velocity_scale_ : 0.0) - margin_(i);
  for (int i = 0; i < nc; ++i)
    config_offset_(i) = (relaxed ? slack_(nb + i) * velocity_scale_ : 0.0) - config_margin_(i);
}

void SafetyFilter::report_rows(FilterOutput& out, bool relaxed) const noexcept {
  const int nb = num_barrier_rows_, nc = num_config_rows_;
  int i = 0;
  for (const BarrierPtr& b : barriers_)
    for (int k = 0; k < b->num_rows(); ++k, ++i) {
      out.slack(i) = relaxed ? slack_(i) * velocity_scale_ : 0.0;
      out.hdot_certified(i) = -(b->kappa() * hval_(i) - margin_(i) + out.slack(i));
    }
  if (nc == 0) return;
  const auto& kappa = configuration_->row_kappa();
  for (int j = 0; j < nc; ++j) {
    out.configuration_slack(j) = relaxed ? slack_(nb + j) * velocity_scale_ : 0.0;
    out.configuration_hdot_certified(j) = -(kappa(j) * hc_(j) - config_margin_(j) + out.configuration_slack(j));
  }
}

Status SafetyFilter::set_barrier_margin(const Eigen::Ref<const Eigen::VectorXd>& task_margin,
                                        const Eigen::Ref<const Eigen::VectorXd>& configuration_margin,
                                        InputError* error) noexcept {
  detail::BusyGuard guard(busy_);
  if (!guard.owned()) return Status::Busy;
  InputError e = InputError::None;
  if (task_margin.size() != num_barrier_rows_ || configuration_margin.size() != num_config_rows_) {
    e = InputError::BarrierMarginSize;
  } else {
    for (Eigen::Index i = 0; i < task_margin.size(); ++i)
      if (!(task_margin(i) >= 0.0) || !std::isfinite(task_margin(i))) e = InputError::BarrierMarginInvalid;
    for (Eigen::Index i = 0; i < configuration_margin.size(); ++i)
      if (!(configuration_margin(i) >= 0.0) || !std::isfinite(configuration_margin(i)))
        e = InputError::BarrierMarginInvalid;
  }
  if (error) *error = e;
  if (e != InputError::None) return Status::InvalidInput;
  margin_ = task_margin;  // same sizes: no allocation
  config_margin_ = configuration_margin;
  has_margin_ = (margin_.size() > 0 && margin_.maxCoeff() > 0.0) ||
                (config_margin_.size() > 0 && config_margin_.maxCoeff() > 0.0);
  return Status::Solved;
}

QpProblem SafetyFilter::build_relaxation_problem(const Eigen::Ref<const Eigen::MatrixXd>& J,
                                                 const Eigen::Ref<const Eigen::VectorXd>& x,
                                                 const Eigen::Ref<const Eigen::VectorXd>& u_nom) {
  return build_relaxation(J, x, u_nom, ConfigurationViews{});
}

QpProblem SafetyFilter::build_relaxation_problem(const Eigen::Ref<const Eigen::MatrixXd>& J,
                                                 const Eigen::Ref<const Eigen::VectorXd>& x,
                                                 const Eigen::Ref<const Eigen::VectorXd>& u_nom,
                                                 const Eigen::Ref<const Eigen::VectorXd>& q,
                                                 const Eigen::Ref<const Eigen::Matrix3Xd>& points,
                                                 const Eigen::Ref<const Eigen::MatrixXd>& point_jacobians) {
  return build_relaxation(J, x, u_nom, ConfigurationViews{&q, &points, &point_jacobians});
}

QpProblem SafetyFilter::build_relaxation(const Eigen::Ref<const Eigen::MatrixXd>& J,
                                         const Eigen::Ref<const Eigen::VectorXd>& x,
                                         const Eigen::Ref<const Eigen::VectorXd>& u_nom, const ConfigurationViews& c) {
  if (settings_.infeasible != InfeasibleResponse::LeastViolation)
    throw std::invalid_argument("build_relaxation_problem: the filter's infeasible response is stop; allowed: "
                                "a filter built with infeasible = least_violation");
  detail::BusyGuard guard(busy_);
  if (!guard.owned()) throw std::runtime_error("build_relaxation_problem: the filter is busy with another call");
  InputError error = InputError::None;
  if (assemble(J, x, u_nom, c, error) != Status::Solved)
    throw std::invalid_argument(std::string(detail::kBuildProblemInputError) + ": " + describe(error));
  assemble_relaxation();
  const int ns = num_barrier_rows_ + num_config_rows_, nw = nvar_ + ns;
  return detail::copy_problem(Hx_.topLeftCorner(nw, nw), gx_.head(nw), Aeqx_.topLeftCorner(neq_, nw),
                              beqx_.head(neq_), Cx_.topLeftCorner(nin_ + ns, nw), lx_.head(nin_ + ns),
                              ux_.head(nin_ + ns));
}

}  // namespace rangeguard

// SafetyFilter's members, by concern: the least-violation recovery of infeasible steps, the per-row
// barrier margins and the relaxed QP of build_relaxation_problem() (docs/recovery.md, docs/sampled_data.md). The filter
// step itself is in safety_filter.cpp.
#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>
#include <string>

#include "filter_common.hpp"
#include "rangeguard/safety_filter.hpp"
#include "safety_filter_workspace.hpp"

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
  ws_->margin.setZero(nb);
  ws_->config_margin.setZero(nc);
  ws_->offset.setZero(nb);
  ws_->config_offset.setZero(nc);
  ws_->slack.setZero(ns);
  if (response != InfeasibleResponse::LeastViolation) return;
  if (w.size())
    ws_->relax_weight = w;
  else
    ws_->relax_weight.setOnes(ns);
  const int nvar = ws_->relax_solver.max_variables(), rows = ws_->relax_solver.max_inequalities();
  ws_->Hx.setZero(nvar, nvar);
  ws_->gx.setZero(nvar);
  ws_->Cx.setZero(rows, nvar);
  ws_->lx.setZero(rows);
  ws_->ux.setZero(rows);
  ws_->Aeqx.setZero(ws_->relax_solver.max_equalities(), nvar);
  ws_->beqx.setZero(ws_->relax_solver.max_equalities());
}

// Least-violation stage in w = (v, σ):
//   minimize  ½ ε (v − v_nom)ᵀ H (v − v_nom) + ½ Σ ω_k σ_k²      (ε = kTrackingWeight · max ω / max diag H)
//   s.t.      A_eq v = 0,  hard rows l ≤ C v ≤ u,  soft rows C_k v − σ_k ≤ u_k,  σ ≥ 0.
// The soft rows are the task-barrier rows [0, nb) and the configuration rows [nb + nl, nb + nl + nc).
void SafetyFilter::assemble_relaxation() noexcept {
  const int nb = num_barrier_rows_, nc = num_config_rows_, ns = nb + nc;
  const int nl = static_cast<int>(settings_.joint_velocity_limit.size());
  const int nv = ws_->nvar, nw = ws_->nvar + ns;
  const auto H = ws_->hessian();  // nv = nvar
  const double hmax = nv > 0 ? H.diagonal().maxCoeff() : 1.0;
  const double eps = kTrackingWeight * ws_->relax_weight.maxCoeff() / (hmax > 0.0 ? hmax : 1.0);
  auto Hx = ws_->Hx.topLeftCorner(nw, nw);
  Hx.setZero();
  Hx.topLeftCorner(nv, nv) = H;
  Hx.topLeftCorner(nv, nv) *= eps;
  for (int k = 0; k < ns; ++k) Hx(nv + k, nv + k) = ws_->relax_weight(k);
  ws_->gx.head(nv) = ws_->g.head(nv);
  ws_->gx.head(nv) *= eps;
  ws_->gx.segment(nv, ns).setZero();

  auto Cx = ws_->Cx.topLeftCorner(ws_->nin + ns, nw);
  Cx.setZero();
  Cx.topLeftCorner(ws_->nin, nv) = ws_->C.topLeftCorner(ws_->nin, nv);
  ws_->lx.head(ws_->nin) = ws_->l.head(ws_->nin);
  ws_->ux.head(ws_->nin) = ws_->uvec.head(ws_->nin);
  for (int k = 0; k < ns; ++k) {
    const int row = k < nb ? k : nl + k;  // QP row of soft row k
    Cx(row, nv + k) = -1.0;               // C_k v − σ_k ≤ u_k
    Cx(ws_->nin + k, nv + k) = 1.0;           // σ_k ≥ 0
    ws_->lx(ws_->nin + k) = 0.0;
    ws_->ux(ws_->nin + k) = kInf;
  }
  if (ws_->neq > 0) {
    auto A = ws_->Aeqx.topLeftCorner(ws_->neq, nw);
    A.setZero();
    A.leftCols(nv) = ws_->Aeq.topLeftCorner(ws_->neq, nv);
    ws_->beqx.head(ws_->neq).setZero();
  }
}

Status SafetyFilter::solve_least_violation(int& iterations, double& solve_time_us) noexcept {
  const int nb = num_barrier_rows_, nc = num_config_rows_, ns = nb + nc;
  const int nl = static_cast<int>(settings_.joint_velocity_limit.size());
  const int nv = ws_->nvar, nw = ws_->nvar + ns;
  iterations = 0;
  solve_time_us = 0.0;
  if (ns == 0) return Status::Infeasible;  // nothing to relax: hard rows alone conflict
  assemble_relaxation();
  Status status = ws_->relax_solver.solve(ws_->Hx.topLeftCorner(nw, nw), ws_->gx.head(nw), ws_->Aeqx.topLeftCorner(ws_->neq, nw),
                                      ws_->beqx.head(ws_->neq), ws_->Cx.topLeftCorner(ws_->nin + ns, nw), ws_->lx.head(ws_->nin + ns),
                                      ws_->ux.head(ws_->nin + ns), ws_->relax_result);
  iterations += ws_->relax_result.iterations;
  solve_time_us += ws_->relax_result.solve_time_us;
  if (!is_success(status)) return status;
  // The slack of each soft row is the violation its stage-1 point v₁ needs: v₁ is then feasible for
  // the relaxed QP (up to rounding), which is solved for the closest velocity with that slack fixed.
  const auto w = ws_->relax_result.x();
  for (int k = 0; k < ns; ++k) {
    const int row = k < nb ? k : nl + k;
    double cv = 0.0;
    for (int j = 0; j < nv; ++j) cv += ws_->C(row, j) * w(j);
    const double s = cv - ws_->uvec(row);
    // plus the rounding of cv − u and of u + s (4 ε of the terms), so that v₁ stays feasible for the
    // relaxed row after the sum is rounded, even when stage 2 runs at a much smaller scale (below)
    const double rounding = 4.0 * std::numeric_limits<double>::epsilon() * (std::abs(cv) + std::abs(ws_->uvec(row)));
    ws_->slack(k) = s > 0.0 && std::isfinite(s) ? s + rounding : 0.0;
    ws_->uvec(row) += ws_->slack(k);
  }
  // The velocity scale was chosen for the demand of the violated rows; relaxed, they may demand far
  // less (a row asking for 2.7e12 relaxed to 1e-5), and the other rows' bounds would then sit below
  // the QP's absolute tolerance (found by fuzz_safety_filter: a relaxed wall row answered 15 m/s off
  // at scale 2.2e12). Stage 2 is solved at the scale of the relaxed problem (powers of two: exact).
  {
    const int first_config = nb + nl;
    const double old_scale = ws_->velocity_scale;
    const double demand =
        old_scale * std::max(detail::demanded_velocity(ws_->C.topLeftCorner(nb, nv), ws_->uvec.head(nb), nb),
                             detail::demanded_velocity(ws_->C.block(first_config, 0, nc, nv),
                                                       ws_->uvec.segment(first_config, nc), nc));
    const double new_scale = detail::power_of_two_scale(std::max(ws_->request, demand));
    const double factor = old_scale / new_scale;
    if (factor != 1.0) {
      ws_->g.head(nv) *= factor;
      ws_->l.head(ws_->nin) *= factor;
      ws_->uvec.head(ws_->nin) *= factor;
      ws_->slack.head(ns) *= factor;
      ws_->velocity_scale = new_scale;
    }
  }
  status = ws_->solver.solve(ws_->hessian(), ws_->g.head(nv), ws_->Aeq.topLeftCorner(ws_->neq, nv), ws_->beq.head(ws_->neq),
                         ws_->C.topLeftCorner(ws_->nin, nv), ws_->l.head(ws_->nin), ws_->uvec.head(ws_->nin), ws_->result);
  iterations += ws_->result.iterations;
  solve_time_us += ws_->result.solve_time_us;
  return status;
}

void SafetyFilter::set_bound_offsets(bool relaxed) noexcept {
  const int nb = num_barrier_rows_, nc = num_config_rows_;
  for (int i = 0; i < nb; ++i) ws_->offset(i) = (relaxed ? ws_->slack(i) * ws_->velocity_scale : 0.0) - ws_->margin(i);
  for (int i = 0; i < nc; ++i)
    ws_->config_offset(i) = (relaxed ? ws_->slack(nb + i) * ws_->velocity_scale : 0.0) - ws_->config_margin(i);
}

void SafetyFilter::report_rows(FilterOutput& out, bool relaxed) const noexcept {
  const int nb = num_barrier_rows_, nc = num_config_rows_;
  int i = 0;
  for (const BarrierPtr& b : barriers_)
    for (int k = 0; k < b->num_rows(); ++k, ++i) {
      out.slack(i) = relaxed ? ws_->slack(i) * ws_->velocity_scale : 0.0;
      out.hdot_certified(i) = -(b->kappa() * ws_->hval(i) - ws_->margin(i) + out.slack(i));
    }
  if (nc == 0) return;
  const auto& kappa = configuration_->row_kappa();
  for (int j = 0; j < nc; ++j) {
    out.configuration_slack(j) = relaxed ? ws_->slack(nb + j) * ws_->velocity_scale : 0.0;
    out.configuration_hdot_certified(j) = -(kappa(j) * ws_->hc(j) - ws_->config_margin(j) + out.configuration_slack(j));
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
  ws_->margin = task_margin;  // same sizes: no allocation
  ws_->config_margin = configuration_margin;
  ws_->has_margin = (ws_->margin.size() > 0 && ws_->margin.maxCoeff() > 0.0) ||
                (ws_->config_margin.size() > 0 && ws_->config_margin.maxCoeff() > 0.0);
  return Status::Solved;
}

}  // namespace rangeguard

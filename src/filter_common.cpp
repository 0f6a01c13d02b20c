#include "filter_common.hpp"

#include <Eigen/Cholesky>
#include <cmath>
#include <limits>
#include <sstream>
#include <stdexcept>
#include <string>

namespace rangeguard {

const char* to_string(FeasibilityMode mode) noexcept {
  switch (mode) {
    case FeasibilityMode::None: return "none";
    case FeasibilityMode::NullspacePair: return "nullspace_pair";
    case FeasibilityMode::Equality: return "equality";
    case FeasibilityMode::RangeSpace: return "range_space";
  }
  return "unknown";
}

FeasibilityMode feasibility_mode_from_string(const std::string& name) {
  for (FeasibilityMode m : {FeasibilityMode::None, FeasibilityMode::NullspacePair, FeasibilityMode::Equality,
                            FeasibilityMode::RangeSpace})
    if (name == to_string(m)) return m;
  throw std::invalid_argument("unknown feasibility mode '" + name +
                              "'; allowed: none, nullspace_pair, equality, range_space");
}

void FilterSettings::validate() const {
  if (task_dim < 1) throw std::invalid_argument("task_dim = " + std::to_string(task_dim) + " is invalid; allowed: >= 1");
  if (joint_dim < 1)
    throw std::invalid_argument("joint_dim = " + std::to_string(joint_dim) + " is invalid; allowed: >= 1");
  if (weight.size() > 0) {
    if (weight.rows() != task_dim || weight.cols() != task_dim) {
      std::ostringstream msg;
      msg << "weight is " << weight.rows() << " x " << weight.cols() << "; allowed: empty (identity) or "
          << task_dim << " x " << task_dim << " (task_dim x task_dim)";
      throw std::invalid_argument(msg.str());
    }
    if (!weight.allFinite()) throw std::invalid_argument("weight has non-finite entries");
    const double scale = std::max(1.0, weight.cwiseAbs().maxCoeff());
    if ((weight - weight.transpose()).cwiseAbs().maxCoeff() > 1e-12 * scale)
      throw std::invalid_argument("weight must be symmetric");
    Eigen::LLT<Eigen::MatrixXd> llt(weight);
    if (llt.info() != Eigen::Success || llt.matrixLLT().diagonal().minCoeff() <= 1e-12 * std::sqrt(scale))
      throw std::invalid_argument("weight must be positive definite (W > 0)");
  }
  if (joint_velocity_limit.size() > 0) {
    if (joint_velocity_limit.size() != joint_dim)
      throw std::invalid_argument("joint_velocity_limit has " + std::to_string(joint_velocity_limit.size()) +
                                  " entries; allowed: empty (no limits) or joint_dim = " + std::to_string(joint_dim));
    for (int i = 0; i < joint_velocity_limit.size(); ++i)
      if (!(joint_velocity_limit(i) > 0.0))
        throw std::invalid_argument("joint_velocity_limit[" + std::to_string(i) + "] = " +
                                    std::to_string(joint_velocity_limit(i)) +
                                    " is invalid; allowed: > 0 (+inf = unlimited)");
  }
  if (!(dt >= 0.0) || !std::isfinite(dt))
    throw std::invalid_argument("dt = " + std::to_string(dt) + " is invalid; allowed: 0 (unknown) or a sample time > 0 s");
  rank.validate();
  qp.validate();
}

namespace detail {

int validate_barriers(const FilterSettings& settings, const std::vector<BarrierPtr>& barriers) {
  int rows = 0;
  for (std::size_t i = 0; i < barriers.size(); ++i) {
    const BarrierPtr& b = barriers[i];
    if (!b) throw std::invalid_argument("barrier #" + std::to_string(i) + " is null");
    const std::string what = "barrier '" + b->name() + "' (" + b->kind() + ")";
    if (b->min_task_dim() > settings.task_dim)
      throw std::invalid_argument(what + " needs a task of dimension >= " + std::to_string(b->min_task_dim()) +
                                  " but task_dim = " + std::to_string(settings.task_dim));
    if (settings.dt > 0.0 && !settings.allow_kappa_above_sample_bound) {
      const double bound = 1.0 / settings.dt;
      if (b->kappa() > bound * (1.0 + 1e-12)) {
        std::ostringstream msg;
        msg << what << ": kappa = " << b->kappa() << " exceeds the sample-and-hold bound 1/dt = " << bound
            << " (dt = " << settings.dt << " s, paper eq. 35); use kappa <= " << bound
            << " or set allow_kappa_above_sample_bound = true";
        throw std::invalid_argument(msg.str());
      }
    }
    rows += b->num_rows();
  }
  return rows;
}

bool evaluate_barriers(const std::vector<BarrierPtr>& barriers, const Eigen::Ref<const Eigen::VectorXd>& x,
                       Eigen::Ref<Eigen::VectorXd> h, Eigen::Ref<Eigen::MatrixXd> G) noexcept {
  bool ok = true;
  int row = 0;
  for (const BarrierPtr& b : barriers) {
    const int k = b->num_rows();
    ok = b->evaluate(x, h.segment(row, k), G.middleRows(row, k)) && ok;
    row += k;
  }
  return ok;
}

FilterOutput make_output(int m, int n, int barrier_rows, bool has_joint_limits) {
  FilterOutput out;
  out.u.setZero(m);
  out.qdot.setZero(n);
  out.u_exec.setZero(m);
  out.h.setZero(barrier_rows);
  out.hdot.setZero(barrier_rows);
  out.barrier_active.setZero(barrier_rows);
  out.joint_limit_active.setZero(has_joint_limits ? n : 0);
  return out;
}

void set_fallback(FilterOutput& out, Status status) noexcept {
  out.u.setZero();
  out.qdot.setZero();
  out.u_exec.setZero();
  out.hdot.setZero();
  out.barrier_active.setZero();
  out.joint_limit_active.setZero();
  out.num_active = 0;
  out.qp_cost = 0.0;
  out.status = status;
}

bool output_matches(const FilterOutput& out, int m, int n, int barrier_rows, int limit_rows) noexcept {
  return out.u.size() == m && out.qdot.size() == n && out.u_exec.size() == m && out.h.size() == barrier_rows &&
         out.hdot.size() == barrier_rows && out.barrier_active.size() == barrier_rows &&
         out.joint_limit_active.size() == limit_rows;
}

void set_barrier_bounds(const std::vector<BarrierPtr>& barriers, const Eigen::Ref<const Eigen::VectorXd>& h,
                        Eigen::Ref<Eigen::VectorXd> l, Eigen::Ref<Eigen::VectorXd> u) noexcept {
  l.setConstant(-std::numeric_limits<double>::infinity());
  int i = 0;
  for (const BarrierPtr& b : barriers)
    for (int k = 0; k < b->num_rows(); ++k, ++i) u(i) = b->kappa() * h(i);
}

void report_active(const QpResult& result, int barrier_rows, int limit_rows, FilterOutput& out) noexcept {
  const auto active = result.active();
  for (int i = 0; i < barrier_rows; ++i) out.barrier_active(i) = active(i) != 0 ? 1 : 0;
  for (int i = 0; i < limit_rows; ++i) out.joint_limit_active(i) = active(barrier_rows + i);
  out.num_active = result.num_active;
}

bool inputs_valid(const FilterSettings& s, const Eigen::Ref<const Eigen::MatrixXd>& J,
                  const Eigen::Ref<const Eigen::VectorXd>& x, const Eigen::Ref<const Eigen::VectorXd>& u_nom) noexcept {
  return J.rows() == s.task_dim && J.cols() == s.joint_dim && x.size() == s.task_dim && u_nom.size() == s.task_dim &&
         J.allFinite() && x.allFinite() && u_nom.allFinite();
}

double weighted_cost(const Eigen::MatrixXd& weight, const Eigen::Ref<const Eigen::VectorXd>& u,
                     const Eigen::Ref<const Eigen::VectorXd>& u_nom, Eigen::Ref<Eigen::VectorXd> work) noexcept {
  work = u - u_nom;
  if (weight.size() == 0) return 0.5 * work.squaredNorm();
  double cost = 0.0;  // explicit loops: a product expression here would allocate a temporary
  for (Eigen::Index j = 0; j < work.size(); ++j) cost += work(j) * weight.col(j).dot(work);
  return 0.5 * cost;
}

QpProblem copy_problem(const Eigen::Ref<const Eigen::MatrixXd>& H, const Eigen::Ref<const Eigen::VectorXd>& g,
                       const Eigen::Ref<const Eigen::MatrixXd>& A_eq, const Eigen::Ref<const Eigen::VectorXd>& b_eq,
                       const Eigen::Ref<const Eigen::MatrixXd>& C, const Eigen::Ref<const Eigen::VectorXd>& l,
                       const Eigen::Ref<const Eigen::VectorXd>& u) {
  QpProblem p;
  p.H = H;
  p.g = g;
  p.A_eq = A_eq;
  p.b_eq = b_eq;
  p.C = C;
  p.l = l;
  p.u = u;
  return p;
}

}  // namespace detail
}  // namespace rangeguard

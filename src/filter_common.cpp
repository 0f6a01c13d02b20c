#include "filter_common.hpp"
#include "sample_bound.hpp"

#include <Eigen/Cholesky>
#include <cmath>
#include <cstdint>
#include <cstring>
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
  if (!(verification_tolerance > 0.0) || !std::isfinite(verification_tolerance))
    throw std::invalid_argument("verification_tolerance = " + std::to_string(verification_tolerance) +
                                " is invalid; allowed: a finite value > 0");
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
    if (b->required_task_dim() > 0 && b->required_task_dim() != settings.task_dim)
      throw std::invalid_argument(what + " was made with task_dim = " + std::to_string(b->required_task_dim()) +
                                  " but the filter has task_dim = " + std::to_string(settings.task_dim) +
                                  "; its constraint function's gradient must have exactly task_dim entries");
    if (b->min_task_dim() > settings.task_dim || b->min_task_dim() < 1)
      throw std::invalid_argument(what + " needs a task of dimension >= " + std::to_string(b->min_task_dim()) +
                                  " but task_dim = " + std::to_string(settings.task_dim));
    check_sample_bound(b->kappa(), settings.dt, settings.allow_kappa_above_sample_bound, what);
    rows += b->num_rows();
  }
  return rows;
}

InputError evaluate_barriers(const std::vector<BarrierPtr>& barriers, const Eigen::Ref<const Eigen::VectorXd>& x,
                             Eigen::Ref<Eigen::VectorXd> h, Eigen::Ref<Eigen::MatrixXd> G) noexcept {
  InputError first = InputError::None;
  int row = 0;
  for (const BarrierPtr& b : barriers) {
    const int k = b->num_rows();
    InputError e = b->evaluate_checked(x, h.segment(row, k), G.middleRows(row, k));
    if (e == InputError::None) {
      for (int i = row; i < row + k; ++i)
        if (!(std::abs(h(i)) <= kMaxInputMagnitude) || !(std::abs(b->kappa() * h(i)) <= kMaxInputMagnitude) ||
            !(G.row(i).cwiseAbs().maxCoeff() <= kMaxInputMagnitude))
          e = InputError::BarrierMagnitude;
    } else if (e == InputError::StateSize) {
      e = InputError::BarrierNotFinite;  // cannot happen inside a filter: sizes are checked when it is built
    }
    if (first == InputError::None) first = e;
    row += k;
  }
  return first;
}

namespace {
// Sizes each vector to `size` entries, all zero (allocates).
template <typename... Vectors>
void zero_vectors(Eigen::Index size, Vectors&... vectors) {
  (vectors.setZero(size), ...);
}

// Zeroes each vector at its size, in the order given (no allocation).
template <typename... Vectors>
void zero_entries(Vectors&... vectors) noexcept {
  (vectors.setZero(), ...);
}
}  // namespace

FilterOutput make_output(int m, int n, int barrier_rows, bool has_joint_limits, int configuration_rows) {
  FilterOutput out;
  zero_vectors(m, out.u, out.u_exec);
  zero_vectors(n, out.qdot);
  zero_vectors(barrier_rows, out.h, out.hdot, out.barrier_active, out.slack, out.hdot_certified);
  zero_vectors(has_joint_limits ? n : 0, out.joint_limit_active);
  zero_vectors(configuration_rows, out.configuration_h, out.configuration_hdot, out.configuration_active,
               out.configuration_slack, out.configuration_hdot_certified);
  return out;
}

void set_scalar_failure(FilterOutput& out, Status status, InputError error) noexcept {
  out.status = status;
  out.input_error = error;
  out.iterations = 0;
  out.num_active = 0;
  out.qp_cost = 0.0;
  out.rank = -1;
  out.sigma_min = 0.0;
  out.sigma_max = 0.0;
  out.sigma_range_min = 0.0;
  out.sigma_exact = true;
  out.max_abs_qdot = 0.0;
  out.warnings = 0u;
  out.decomposition_time_us = 0.0;
  out.solve_time_us = 0.0;
}

void set_fallback(FilterOutput& out, Status status, InputError error) noexcept {
  zero_entries(out.u, out.qdot, out.u_exec, out.hdot, out.barrier_active, out.joint_limit_active,
               out.configuration_hdot, out.configuration_active, out.slack, out.configuration_slack,
               out.hdot_certified, out.configuration_hdot_certified);
  out.num_active = 0;
  out.qp_cost = 0.0;
  out.max_abs_qdot = 0.0;
  out.warnings &= ~static_cast<unsigned>(FilterWarning::JointRateExtreme);  // the fallback q̇ = 0
  out.status = status;
  out.input_error = status == Status::InvalidInput ? error : InputError::None;
}

bool output_matches(const FilterOutput& out, int m, int n, int barrier_rows, int limit_rows,
                    int configuration_rows) noexcept {
  return out.u.size() == m && out.qdot.size() == n && out.u_exec.size() == m && out.h.size() == barrier_rows &&
         out.hdot.size() == barrier_rows && out.barrier_active.size() == barrier_rows &&
         out.joint_limit_active.size() == limit_rows && out.configuration_h.size() == configuration_rows &&
         out.configuration_hdot.size() == configuration_rows && out.configuration_active.size() == configuration_rows &&
         out.slack.size() == barrier_rows && out.configuration_slack.size() == configuration_rows &&
         out.hdot_certified.size() == barrier_rows && out.configuration_hdot_certified.size() == configuration_rows;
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

void report_configuration_active(const QpResult& result, int first, FilterOutput& out) noexcept {
  const auto active = result.active();
  for (Eigen::Index i = 0; i < out.configuration_active.size(); ++i)
    out.configuration_active(i) = active(first + i) != 0 ? 1 : 0;
}

namespace {
// 0 = finite and within kMaxInputMagnitude, 1 = not finite, 2 = too large, for a column-major matrix
// (rows x cols, column stride ld).
int magnitude_class(const double* data, Eigen::Index rows, Eigen::Index cols, Eigen::Index ld) noexcept {
  // The common case first: every |v| <= kMaxInputMagnitude (false for NaN); only a failing matrix
  // takes the loop below, which tells not finite from too large.
  if (simd::all_within(data, rows, cols, ld, kMaxInputMagnitude)) return 0;
  int result = 0;
  for (Eigen::Index j = 0; j < cols; ++j)
    for (Eigen::Index i = 0; i < rows; ++i) {
      const double v = std::abs(data[j * ld + i]);
      if (!(v <= kMaxInputMagnitude)) {
        if (!(v < std::numeric_limits<double>::infinity())) return 1;  // +inf or NaN
        result = 2;
      }
    }
  return result;
}
}  // namespace

Status refuse_step(FilterOutput& out, bool sized, std::chrono::steady_clock::time_point t0) noexcept {
  const Status status = sized ? Status::Busy : Status::InvalidInput;
  set_scalar_failure(out, status, sized ? InputError::None : InputError::OutputSize);
  if (sized) {
    set_fallback(out, status);
    out.h.setConstant(std::numeric_limits<double>::quiet_NaN());
    out.configuration_h.setConstant(std::numeric_limits<double>::quiet_NaN());
  }
  out.total_time_us = elapsed_us(t0);
  return status;
}

bool within_input_magnitude(const Eigen::Ref<const Eigen::MatrixXd>& m) noexcept {
  return magnitude_class(m.data(), m.rows(), m.cols(), m.outerStride()) == 0;
}

InputError check_inputs(const FilterSettings& s, const Eigen::Ref<const Eigen::MatrixXd>& J,
                        const Eigen::Ref<const Eigen::VectorXd>& x, const Eigen::Ref<const Eigen::VectorXd>& u_nom,
                        InputMaxima* maxima) noexcept {
  if (J.rows() != s.task_dim || J.cols() != s.joint_dim) return InputError::JacobianShape;
  if (x.size() != s.task_dim) return InputError::StateSize;
  if (u_nom.size() != s.task_dim) return InputError::NominalSize;
  InputMaxima m;
  if (!simd::scan_entries(J.data(), J.rows(), J.cols(), J.outerStride(), m.jacobian)) return InputError::JacobianNotFinite;
  if (!(m.jacobian <= kMaxInputMagnitude)) return InputError::JacobianMagnitude;
  switch (magnitude_class(x.data(), x.size(), 1, x.size())) {
    case 1: return InputError::StateNotFinite;
    case 2: return InputError::StateMagnitude;
    default: break;
  }
  if (!simd::scan_entries(u_nom.data(), u_nom.size(), 1, u_nom.size(), m.nominal)) return InputError::NominalNotFinite;
  if (!(m.nominal <= kMaxInputMagnitude)) return InputError::NominalMagnitude;
  if (maxima) *maxima = m;
  return InputError::None;
}

InputError check_joint_limit(const FilterSettings& s, const Eigen::Ref<const Eigen::VectorXd>& limit) noexcept {
  if (s.joint_velocity_limit.size() == 0) return InputError::JointLimitsNotConfigured;
  if (limit.size() != s.joint_dim) return InputError::JointLimitSize;
  for (Eigen::Index i = 0; i < limit.size(); ++i)
    if (!(limit(i) > 0.0)) return InputError::JointLimitInvalid;
  return InputError::None;
}

Status set_joint_limit(BusyFlag& busy, FilterSettings& s, const Eigen::Ref<const Eigen::VectorXd>& limit,
                       InputError* error) noexcept {
  BusyGuard guard(busy);
  if (!guard.owned()) return Status::Busy;
  const InputError e = check_joint_limit(s, limit);
  if (error) *error = e;
  if (e != InputError::None) return Status::InvalidInput;
  s.joint_velocity_limit = limit;  // same size: no allocation
  return Status::Solved;
}

// The velocity scale at which row i's QP tolerance is meaningful: the QP holds every row to
// tol · variable_scale (one scale for the whole step, the largest demand), but a row whose own
// demand |κh| / ‖row‖ and the request are far smaller needs its tolerance at its own scale. A row
// of demand 6 beside one of 5.7e19 was otherwise accepted 10 units off (found by
// fuzz_safety_filter); such a step is NumericalError instead.
static double row_scale(double variable_scale, double request, double kh, double row_norm) noexcept {
  if (!(row_norm > 0.0)) return variable_scale;
  const double own = std::max(request, std::abs(kh) / row_norm);
  return std::min(variable_scale, std::max(own, std::numeric_limits<double>::min()));
}

bool verify_step(const FilterSettings& s, const std::vector<BarrierPtr>& barriers,
                 const Eigen::Ref<const Eigen::VectorXd>& h, const Eigen::Ref<const Eigen::MatrixXd>& G,
                 const Eigen::Ref<const Eigen::MatrixXd>& barrier_rows,
                 const Eigen::Ref<const Eigen::VectorXd>& u_barrier, double request, double variable_scale,
                 const Eigen::Ref<const Eigen::MatrixXd>& J, const FilterOutput& out,
                 const Eigen::VectorXd* bound_offset, const Eigen::VectorXd* rate_lower,
                 const Eigen::VectorXd* rate_upper) noexcept {
  const double tau = s.verification_tolerance;
  double unused;
  if (!simd::scan_entries(out.u.data(), out.u.size(), 1, out.u.size(), unused) ||
      !simd::scan_entries(out.qdot.data(), out.qdot.size(), 1, out.qdot.size(), unused) ||
      !simd::scan_entries(out.u_exec.data(), out.u_exec.size(), 1, out.u_exec.size(), unused) ||
      !simd::scan_entries(out.hdot.data(), out.hdot.size(), 1, out.hdot.size(), unused))
    return false;  // a non-finite velocity or rate
  const auto& lim = s.joint_velocity_limit;
  if (rate_lower) {
    // (q̇ is finite here; an infinite side holds: inf + τ max(1, inf) is inf)
    const double *lo = rate_lower->data(), *hi = rate_upper->data(), *q = out.qdot.data();
    for (Eigen::Index i = 0; i < lim.size(); ++i)
      if (!(q[i] <= hi[i] + tau * std::max(1.0, std::abs(hi[i]))) || !(q[i] >= lo[i] - tau * std::max(1.0, std::abs(lo[i]))))
        return false;
  } else {
    for (Eigen::Index i = 0; i < lim.size(); ++i)
      if (std::isfinite(lim(i)) && !(std::abs(out.qdot(i)) <= lim(i) + tau * std::max(1.0, lim(i)))) return false;
  }
  const double row_tol = std::max(tau, 10.0 * s.qp.feasibility_tolerance);
  // Checked with u_exec = J q̇: its entry j carries the rounding of Σ_k J_jk q̇_k, at most
  // n ε Σ_k |J_jk q̇_k|. On near-singular J a large q̇ makes this larger than τ (σ 1e-2 beside 1e6,
  // q̇ ≈ 1e9: about 0.4 per entry), so row i allows Σ_j |∂h_i/∂x_j| · 2n ε (|J| |q̇|)_j (a factor 2 of
  // margin), formed only for a row that fails without it.
  const bool executed = u_barrier.data() == out.u_exec.data();
  const double exec_eps = 2.0 * static_cast<double>(out.qdot.size()) * std::numeric_limits<double>::epsilon();
  int i = 0;
  for (const BarrierPtr& b : barriers)
    for (int k = 0; k < b->num_rows(); ++k, ++i) {
      const double kh = b->kappa() * h(i) + (bound_offset ? (*bound_offset)(i) : 0.0);
      // ∂h_i/∂x · u, Σ_j |∂h_i/∂x_j u_j| and Σ_j |∂h_i/∂x_j|, explicit loop (no temporaries)
      double gu = 0.0, gu_abs = 0.0, g_abs = 0.0;
      for (Eigen::Index j = 0; j < G.cols(); ++j) {
        gu += G(i, j) * u_barrier(j);
        gu_abs += std::abs(G(i, j) * u_barrier(j));
        g_abs += std::abs(G(i, j));
      }
      const double violation = -gu - kh;
      // τ relative to the terms' size (rounding of ∂h/∂x · u at large velocities), plus the rounding
      // of u itself, which is relative to the request u_nom even where u is near zero (64 ε, or τ if
      // smaller), never below the absolute floor τ and the QP's own row tolerance.
      const double request_rounding = std::min(tau, 64.0 * std::numeric_limits<double>::epsilon());
      const double row_norm = barrier_rows.row(i).norm();
      const double allowed = tau * (1.0 + std::abs(kh) + gu_abs) + request_rounding * g_abs * request +
                             row_tol * row_norm * row_scale(variable_scale, request, kh, row_norm);
      if (violation <= allowed) continue;
      if (!executed) return false;
      double exec_rounding = 0.0;  // Σ_j |∂h_i/∂x_j| (|J| |q̇|)_j
      for (Eigen::Index j = 0; j < G.cols(); ++j) {
        double jq = 0.0;
        for (Eigen::Index k = 0; k < J.cols(); ++k) jq += std::abs(J(j, k) * out.qdot(k));
        exec_rounding += std::abs(G(i, j)) * jq;
      }
      if (!(violation <= allowed + exec_eps * exec_rounding)) return false;
    }
  return true;
}

namespace {
/// The sums verify_configuration needs for the B rows i0 … i0 + B − 1: Σ_j G(i, j) q̇_j,
/// Σ_j |G(i, j) q̇_j|, Σ_j |rows(i, j)| and Σ_j rows(i, j)². Each is summed from 0 in the order
/// j = 0, 1, … (the rounding of one loop per row). B = 2 with SSE2: the two rows side by side in one
/// register, loaded down the columns (contiguous) instead of along a row (strided).
template <int B>
struct ConfigurationRowSums {
  static_assert(B == 1 || B == 2, "one row, or two side by side");
  double gq[B], gq_abs[B], r_abs[B], r_sq[B];
  ConfigurationRowSums(const Eigen::Ref<const Eigen::MatrixXd>& G, const Eigen::Ref<const Eigen::VectorXd>& qdot,
                       const Eigen::Ref<const Eigen::MatrixXd>& rows, Eigen::Index i0) noexcept {
    const double *g = G.data() + i0, *q = qdot.data(), *rw = rows.data() + i0;
    const Eigen::Index ldg = G.outerStride(), ldr = rows.outerStride(), ng = G.cols(), nr = rows.cols();
    if constexpr (B == 2)
      simd::row_pair_sums(g, ldg, ng, q, rw, ldr, nr, gq, gq_abs, r_abs, r_sq);
    else
      simd::row_sums_scalar<B>(g, ldg, ng, q, rw, ldr, nr, gq, gq_abs, r_abs, r_sq);
  }
};
}  // namespace

bool verify_configuration(const FilterSettings& s, const Eigen::Ref<const Eigen::VectorXd>& kappa,
                          const Eigen::Ref<const Eigen::VectorXd>& c, const Eigen::Ref<const Eigen::MatrixXd>& G,
                          const Eigen::Ref<const Eigen::MatrixXd>& rows, const Eigen::Ref<const Eigen::VectorXd>& qdot,
                          double request, double variable_scale, const Eigen::VectorXd* bound_offset) noexcept {
  const double tau = s.verification_tolerance;
  const double row_tol = std::max(tau, 10.0 * s.qp.feasibility_tolerance);
  const double request_rounding = std::min(tau, 64.0 * std::numeric_limits<double>::epsilon());
  auto holds = [&](Eigen::Index i, double gq, double gq_abs, double r_abs, double r_sq) {
    const double kh = kappa(i) * c(i) + (bound_offset ? (*bound_offset)(i) : 0.0);
    const double row_norm = std::sqrt(r_sq);
    const double allowed = tau * (1.0 + std::abs(kh) + gq_abs) + request_rounding * r_abs * request +
                           row_tol * row_norm * row_scale(variable_scale, request, kh, row_norm);
    return -gq - kh <= allowed;
  };
  const Eigen::Index R = c.size();
  Eigen::Index i = 0;
  for (; i + 2 <= R; i += 2) {
    const ConfigurationRowSums<2> sums(G, qdot, rows, i);
    for (int t = 0; t < 2; ++t)
      if (!holds(i + t, sums.gq[t], sums.gq_abs[t], sums.r_abs[t], sums.r_sq[t])) return false;
  }
  for (; i < R; ++i) {
    const ConfigurationRowSums<1> sums(G, qdot, rows, i);
    if (!holds(i, sums.gq[0], sums.gq_abs[0], sums.r_abs[0], sums.r_sq[0])) return false;
  }
  return true;
}

double power_of_two_scale(double magnitude) noexcept {
  if (!(magnitude > 0.0) || !std::isfinite(magnitude)) return 1.0;
  if (magnitude >= std::numeric_limits<double>::min()) {
    // Normal: 2^⌊log2 magnitude⌋ is magnitude with its mantissa bits cleared (what frexp/ldexp give).
    std::uint64_t bits;
    std::memcpy(&bits, &magnitude, sizeof bits);
    bits &= 0xfff0000000000000ULL;
    double power;
    std::memcpy(&power, &bits, sizeof power);
    return power;
  }
  int exponent = 0;
  std::frexp(magnitude, &exponent);
  return std::ldexp(1.0, exponent - 1);
}

double demanded_velocity(const Eigen::Ref<const Eigen::MatrixXd>& C, const Eigen::Ref<const Eigen::VectorXd>& upper,
                         int rows) noexcept {
  double v = 0.0;
  for (int i = 0; i < rows; ++i)
    if (upper(i) < 0.0) {
      const double norm = C.row(i).norm();
      if (norm > 0.0) v = std::max(v, -upper(i) / norm);
    }
  return v;
}

double weighted_cost(const Eigen::MatrixXd& weight, const Eigen::Ref<const Eigen::VectorXd>& u,
                     const Eigen::Ref<const Eigen::VectorXd>& u_nom, Eigen::Ref<Eigen::VectorXd> work) noexcept {
  if (weight.size() == 0) {
    double cost = 0.0;  // one loop: Eigen's difference and reduction cost more at these sizes
    for (Eigen::Index j = 0; j < u.size(); ++j) {
      const double d = u(j) - u_nom(j);
      cost += d * d;
    }
    return 0.5 * cost;
  }
  work = u - u_nom;
  double cost = 0.0;  // explicit loops: a product expression here would allocate a temporary
  for (Eigen::Index j = 0; j < work.size(); ++j) cost += work(j) * weight.col(j).dot(work);
  return 0.5 * cost;
}

QpProblem copy_problem(const Eigen::Ref<const Eigen::MatrixXd>& H, const Eigen::Ref<const Eigen::VectorXd>& g,
                       const Eigen::Ref<const Eigen::MatrixXd>& A_eq, const Eigen::Ref<const Eigen::VectorXd>& b_eq,
                       const Eigen::Ref<const Eigen::MatrixXd>& C, const Eigen::Ref<const Eigen::VectorXd>& l,
                       const Eigen::Ref<const Eigen::VectorXd>& u) {
  return QpProblem{H, g, A_eq, b_eq, C, l, u};
}

}  // namespace detail
}  // namespace rangeguard

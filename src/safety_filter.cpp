// SafetyFilter's members, split by concern over two files. This one: construction, the filter step
// (input checks, decomposition of J, QP assembly and scaling, solve, executed velocities,
// verification, the output) and the QP copies of build_problem() / build_relaxation_problem() (build()).
// recovery.cpp: the least-violation recovery of infeasible steps, the per-row barrier margins and the
// relaxed QP. The work memory is
// SafetyFilter::Workspace (safety_filter_workspace.hpp); the helpers both filters share are in
// filter_common.hpp, the singularity maps and warnings in singularity.hpp.
#include "rangeguard/safety_filter.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>
#include <string>
#include <utility>

#include "filter_common.hpp"
#include "sample_bound.hpp"
#include "safety_filter_workspace.hpp"
#include "singularity.hpp"

namespace rangeguard {

namespace {
constexpr double kInf = std::numeric_limits<double>::infinity();

int max_inequalities(const SafetyFilterSettings& s, int barrier_rows, int configuration_rows) {
  int rows = barrier_rows + static_cast<int>(s.joint_velocity_limit.size()) + configuration_rows;
  if (s.mode == FeasibilityMode::NullspacePair) rows += 2 * s.task_dim;
  return rows;
}

// The factor on feasibility_tolerance of every inequality row when a step's verification fails: the
// problem is solved once more with each row held 100 times tighter (SafetyFilter::run).
constexpr double kRetryTolerance = 1e-2;

// Sizes of the least-violation QP (src/recovery.cpp): all rows plus σ ≥ 0 per soft row; none with Stop.
bool recovers(const SafetyFilterSettings& s) { return s.infeasible == InfeasibleResponse::LeastViolation; }
int relaxation_equalities(const SafetyFilterSettings& s) {
  return recovers(s) && s.mode == FeasibilityMode::Equality ? s.task_dim : 0;
}
int relaxation_inequalities(const SafetyFilterSettings& s, int barrier_rows, int configuration_rows) {
  return recovers(s) ? max_inequalities(s, barrier_rows, configuration_rows) + barrier_rows + configuration_rows : 0;
}

const SafetyFilterSettings& validated(const SafetyFilterSettings& s) {
  s.validate();
  return s;
}

// Row count of a configuration set, after checking it against the settings.
int validate_configuration(const SafetyFilterSettings& s, const ConfigurationBarrierSet* set) {
  if (!set) return 0;
  if (set->n_active() != s.joint_dim)
    throw std::invalid_argument("configuration barrier set was made for n_active = " + std::to_string(set->n_active()) +
                                " joints but the filter has joint_dim = " + std::to_string(s.joint_dim) +
                                "; allowed: n_active = joint_dim (the active, non-locked joints)");
  for (const auto& b : set->barriers())
    detail::check_sample_bound(b->kappa(), s.dt, s.allow_kappa_above_sample_bound,
                               "configuration barrier '" + b->name() + "' (" + b->kind() + ")");
  return set->num_rows();
}
// The range basis's settings: the user's, with the QR path's σ floor raised to where the singularity
// settings act (RankSettings::qr_sigma_floor), so that a QR-path call never needs singular values.
RankSettings basis_settings(const SafetyFilterSettings& s) {
  RankSettings r = s.rank;
  const SingularitySettings& g = s.singularity;
  double floor = std::max(r.qr_sigma_floor, g.warning_sigma);
  if (s.mode == FeasibilityMode::RangeSpace && g.damping > 0.0)
    floor = std::max(floor, g.damping_region > 0.0 ? g.damping_region : std::numeric_limits<double>::infinity());
  r.qr_sigma_floor = floor;
  return r;
}

// q̇ = M v with joint-rate limits: a q̇_i beyond its limit by no more than the rounding of its own
// evaluation, 64 k ε Σ_k |M_ik v_k| (k terms), is set to the limit (its sign kept). Near a singularity
// the rows of M (J†, ‖·‖ ≈ 1/σ_r) times a solution of size |v| carry ε |v| / σ_r of rounding, which a
// QP answer exact to rounding (an active row) cannot get below: at σ_r = 1e-7 and |v| = 10 that is
// 2e-8 rad/s, beyond the 1e-9 rad/s verification. The executed velocity is computed from the held q̇
// afterwards (u_exec = J q̇), so what is verified is what is executed.
void hold_rates_at_limits(const Eigen::Ref<const Eigen::MatrixXd>& M, const double* v, const Eigen::VectorXd& lower,
                          const Eigen::VectorXd& upper, Eigen::VectorXd& qdot) noexcept {
  const Eigen::Index rows = upper.size(), k = M.cols();
  for (Eigen::Index i = 0; i < rows; ++i) {
    const double q = qdot[i];
    // the side exceeded (neither for a rate within its bounds, an infinite bound, or NaN: verified later)
    const double side = q > upper[i] ? upper[i] : q < lower[i] ? lower[i] : q;
    if (!(side != q)) continue;
    double a = 0.0;
    for (Eigen::Index j = 0; j < k; ++j) a += std::abs(M(i, j) * v[j]);
    if (std::abs(q - side) <= 64.0 * static_cast<double>(k) * std::numeric_limits<double>::epsilon() * a) qdot[i] = side;
  }
}

}  // namespace

SafetyFilter::Workspace::Workspace(const SafetyFilterSettings& s, int barrier_rows, int configuration_rows)
    : basis(s.task_dim, s.joint_dim, basis_settings(s)),
      solver(s.task_dim, s.mode == FeasibilityMode::Equality ? s.task_dim : 0,
             max_inequalities(s, barrier_rows, configuration_rows), s.qp),
      result(solver.make_result()),
      relax_solver(detail::relaxation_variables(s, barrier_rows + configuration_rows), relaxation_equalities(s),
                   relaxation_inequalities(s, barrier_rows, configuration_rows), s.qp),
      relax_result(relax_solver.make_result()) {}

SafetyFilter::SafetyFilter(SafetyFilterSettings settings, std::vector<BarrierPtr> barriers,
                           std::shared_ptr<const ConfigurationBarrierSet> configuration)
    : settings_(validated(settings)),
      barriers_(std::move(barriers)),
      num_barrier_rows_(detail::validate_barriers(settings_, barriers_)),
      configuration_(std::move(configuration)),
      num_config_rows_(validate_configuration(settings_, configuration_.get())),
      ws_(std::make_unique<Workspace>(settings_, num_barrier_rows_, num_config_rows_)) {
  const int m = settings_.task_dim;
  allocate_recovery();
  weight_is_identity_ = settings_.weight.size() == 0 || settings_.weight.isIdentity(0.0);
  const int rows = max_inequalities(settings_, num_barrier_rows_, num_config_rows_);
  ws_->G.setZero(num_barrier_rows_, m);
  ws_->hval.setZero(num_barrier_rows_);
  ws_->Gc.setZero(num_config_rows_, settings_.joint_dim);
  ws_->hc.setZero(num_config_rows_);
  ws_->H.setZero(m, m);
  ws_->g.setZero(m);
  ws_->C.setZero(rows, m);
  ws_->l.setZero(rows);
  ws_->uvec.setZero(rows);
  ws_->row_tol.setOnes(rows);
  ws_->rate_hi = settings_.joint_velocity_limit;
  ws_->rate_lo = -settings_.joint_velocity_limit;
  ws_->Aeq.setZero(m, m);
  ws_->beq.setZero(m);
  ws_->WU.setZero(m, m);
  ws_->wun.setZero(m);
  ws_->zs.setZero(m);
  ws_->wn.setZero(settings_.joint_dim);
  if (settings_.singularity.damping > 0.0) {
    ws_->TU.setZero(m, m);
    ws_->TJ.setZero(settings_.joint_dim, m);
    ws_->effort.setZero(m);
  }
}

SafetyFilter::SafetyFilter(const SafetyFilter& other) = default;
SafetyFilter::SafetyFilter(SafetyFilter&& other) noexcept = default;
SafetyFilter& SafetyFilter::operator=(const SafetyFilter& other) { return detail::assign_copy(*this, other); }
SafetyFilter& SafetyFilter::operator=(SafetyFilter&& other) noexcept = default;
SafetyFilter::~SafetyFilter() = default;

const RangeBasis& SafetyFilter::range_basis() const noexcept { return ws_->basis; }
const Eigen::VectorXd& SafetyFilter::barrier_margin() const noexcept { return ws_->margin; }
const Eigen::VectorXd& SafetyFilter::configuration_margin() const noexcept { return ws_->config_margin; }

Eigen::Block<const Eigen::MatrixXd, Eigen::Dynamic, Eigen::Dynamic, true> SafetyFilter::task_map() const {
  const Workspace& w = *ws_;
  return w.damped ? w.TU.leftCols(w.basis.rank()) : w.basis.range();
}

Eigen::Block<const Eigen::MatrixXd, Eigen::Dynamic, Eigen::Dynamic, true> SafetyFilter::joint_map() const {
  const Workspace& w = *ws_;
  return w.damped ? w.TJ.leftCols(w.basis.rank()) : w.basis.range_to_joint();
}

FilterOutput SafetyFilter::make_output() const {
  return detail::make_output(settings_.task_dim, settings_.joint_dim, num_barrier_rows_,
                             settings_.joint_velocity_limit.size() > 0, num_config_rows_);
}

InputError SafetyFilter::evaluate_configuration(const ConfigurationViews& c) noexcept {
  if (num_config_rows_ == 0) return InputError::None;
  if (!c.q) return InputError::ConfigurationMissing;
  const auto& q = *c.q;
  const auto& points = *c.points;
  const auto& pj = *c.point_jacobians;
  const int n = settings_.joint_dim, P = configuration_->num_points();
  if (q.size() != n || points.cols() != P || pj.rows() != 3 * P || pj.cols() != n)
    return InputError::ConfigurationSize;
  if (!configuration_->evaluate(q, points, pj, ws_->hc, ws_->Gc)) return InputError::BarrierNotFinite;
  const auto& kappa = configuration_->row_kappa();
  for (int i = 0; i < num_config_rows_; ++i)
    if (!(std::abs(ws_->hc(i)) <= kMaxInputMagnitude) || !(std::abs(kappa(i) * ws_->hc(i)) <= kMaxInputMagnitude))
      return InputError::BarrierMagnitude;
  if (!detail::within_input_magnitude(ws_->Gc)) return InputError::BarrierMagnitude;  // every entry of ∂c/∂q
  return InputError::None;
}

Status SafetyFilter::assemble(const Eigen::Ref<const Eigen::MatrixXd>& J, const Eigen::Ref<const Eigen::VectorXd>& x,
                              const Eigen::Ref<const Eigen::VectorXd>& u_nom, const ConfigurationViews& c,
                              InputError& error, bool reuse_decomposition) noexcept {
  constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
  ws_->nvar = ws_->neq = ws_->nin = 0;
  ws_->decomposed = false;
  const bool reuse = reuse_decomposition && ws_->basis_current;
  ws_->basis_current = false;
  detail::InputMaxima maxima;
  error = detail::check_inputs(settings_, J, x, u_nom, &maxima);
  if (error != InputError::None) {
    ws_->hval.setConstant(kNaN);  // nothing was evaluated this step
    ws_->hc.setConstant(kNaN);
    return Status::InvalidInput;
  }
  ws_->request = maxima.nominal;  // ‖u_nom‖∞
  if (!reuse && ws_->basis.compute_prescanned(J, maxima.jacobian) != Status::Solved) {  // J was scanned by check_inputs
    ws_->hval.setConstant(kNaN);
    ws_->hc.setConstant(kNaN);
    error = InputError::JacobianNotFinite;
    return Status::InvalidInput;
  }
  ws_->decomposed = ws_->basis_current = true;
  error = detail::evaluate_barriers(barriers_, x, ws_->hval, ws_->G);
  const InputError config_error = evaluate_configuration(c);
  if (config_error != InputError::None) ws_->hc.setConstant(kNaN);
  if (error == InputError::None) error = config_error;
  if (error != InputError::None) return Status::InvalidInput;

  const int m = settings_.task_dim, n = settings_.joint_dim, r = ws_->basis.rank();
  const int nb = num_barrier_rows_;
  const int nl = static_cast<int>(settings_.joint_velocity_limit.size());
  const bool range_space = settings_.mode == FeasibilityMode::RangeSpace;
  ws_->nvar = range_space ? r : m;
  // Damped execution (singularity.damping = λ > 0, RangeSpace only; docs/singularity.md): the maps
  // U_r and V_r Σ_r⁻¹ below become U_r diag(a) and V_r diag(a) Σ_r⁻¹, a_i = σ_i/√(σ_i² + λ²), and the
  // Hessian gains diag(λ²/(σ_i² + λ²)), i.e. the QP minimizes ½‖u_exec − u_nom‖²_W + ½λ²‖q̇‖² (per
  // direction λ_i with a damping region).
  // After the QR path (σ_min ≥ damping_region certified) no direction is damped: the plain maps.
  ws_->damped = range_space && settings_.singularity.damping > 0.0 && !ws_->basis.used_qr();
  if (ws_->damped) detail::damped_range_maps(ws_->basis, settings_.singularity.damping, settings_.singularity.damping_region, ws_->TU,
                                          ws_->TJ, ws_->effort);
  // After the QR path (m ≥ n, well conditioned) U_r = J X with X = R⁻¹ = range_to_joint(), upper
  // triangular, and RangeBasis leaves U_r unformed (range_is_implicit()): with W = I every product
  // with U_r is taken through J and X here (g, the barrier rows, u = J q̇), and U_r is never formed.
  ws_->implicit_range = range_space && !ws_->damped && weight_is_identity_ && ws_->basis.range_is_implicit();

  // Objective. Variable u: H = W, g = −W u_nom. Variable z (u = U_r z): H = U_rᵀ W U_r, g = −U_rᵀ W u_nom.
  // H is stored contiguously (nvar × nvar in H's first entries); the QP is told when it is I
  // (QpSolveOptions::hessian_is_identity, from the workspace's identity_n).
  Eigen::Map<Eigen::MatrixXd> H(ws_->H.data(), ws_->nvar, ws_->nvar);
  auto g = ws_->g.head(ws_->nvar);
  if (ws_->implicit_range) {
    set_identity_hessian();
    // g = −U_rᵀ u_nom = −Xᵀ (Jᵀ u_nom); column k of X has its entries 0..k.
    double* w = ws_->wn.data();
    for (int j = 0; j < n; ++j)
      w[j] = detail::dot_task(J.data() + static_cast<std::ptrdiff_t>(j) * J.outerStride(), u_nom.data(), m);
    const auto X = ws_->basis.range_to_joint();
    for (int k = 0; k < r; ++k)
      g[k] = -simd::dot_pairs<0>(X.data() + static_cast<std::ptrdiff_t>(k) * X.outerStride(), w, k + 1);
  } else if (range_space) {
    const auto Ur = task_map();
    if (weight_is_identity_) {
      set_identity_hessian();  // damped: diag(a_i² + λ²/(σ_i² + λ²)) = I
      const double* ur = Ur.data();
      for (int k = 0; k < r; ++k)  // g = −U_rᵀ u_nom
        g[k] = -simd::dot_pairs<0>(ur + static_cast<std::ptrdiff_t>(k) * Ur.outerStride(), u_nom.data(), m);
    } else {
      ws_->identity_n = -1;
      auto WU = ws_->WU.leftCols(r);
      WU.noalias() = settings_.weight * Ur;
      H.noalias() = Ur.transpose() * WU;
      if (ws_->damped) H.diagonal() += ws_->effort.head(r);
      g.noalias() = WU.transpose() * u_nom;
      g *= -1.0;
    }
  } else if (weight_is_identity_) {
    set_identity_hessian();
    g = -u_nom;
  } else {
    ws_->identity_n = -1;
    H = settings_.weight;
    g.noalias() = settings_.weight * u_nom;
    g *= -1.0;
  }

  // Inequality rows: barriers, then joint-rate limits, then (nullspace_pair) ±Nᵀ.
  int row = 0;
  if (nb > 0) {
    if (ws_->implicit_range) {
      // Row i of −G U_r = −(Xᵀ (Jᵀ G_iᵀ))ᵀ, as g above: t = Jᵀ G_iᵀ, then entry j = −X(0..j, j) · t(0..j).
      const Eigen::Index ldg = ws_->G.outerStride(), ldc = ws_->C.outerStride();
      const auto X = ws_->basis.range_to_joint();
      double *t = ws_->wn.data(), *grow = ws_->zs.data();  // (zs is free until compute_velocities)
      for (int i = 0; i < nb; ++i) {
        const double* gi = ws_->G.data() + i;
        if (ldg != 1) {
          for (int k = 0; k < m; ++k) grow[k] = gi[k * ldg];
          gi = grow;
        }
        for (int j = 0; j < n; ++j)
          t[j] = detail::dot_task(J.data() + static_cast<std::ptrdiff_t>(j) * J.outerStride(), gi, m);
        for (int j = 0; j < r; ++j)
          ws_->C.data()[i + j * ldc] = -simd::dot_pairs<0>(X.data() + static_cast<std::ptrdiff_t>(j) * X.outerStride(), t, j + 1);
      }
    } else if (range_space) {
      // −(G T)_{ij} = −Σ_k G_ik T_kj, summed in the order k = 0, 1, … as Eigen's coefficient-based
      // product of these sizes does (the same bits), without its dynamic-size setup.
      const auto T = task_map();
      simd::negated_product(ws_->G.data(), ws_->G.outerStride(), nb, T.data(), T.outerStride(), ws_->nvar, m,
                            ws_->C.data(), ws_->C.outerStride());
    } else {
      ws_->C.block(0, 0, nb, ws_->nvar) = -ws_->G;  // −∂h/∂x u ≤ κ h
    }
    detail::set_barrier_bounds(barriers_, ws_->hval, ws_->l.head(nb), ws_->uvec.head(nb));
    if (ws_->has_margin) ws_->uvec.head(nb) -= ws_->margin;  // −∂h/∂x u ≤ κh − μ (docs/sampled_data.md)
    row = nb;
  }
  if (nl > 0) {
    // Plain loops: at these sizes the setup of Eigen's dynamic block assignments costs more than the copies.
    const Eigen::Ref<const Eigen::MatrixXd> T = range_space ? Eigen::Ref<const Eigen::MatrixXd>(joint_map())
                                                            : Eigen::Ref<const Eigen::MatrixXd>(ws_->basis.pinv());
    const double* t = T.data();
    double* c = ws_->C.data() + row;
    const Eigen::Index ldt = T.outerStride(), ldc = ws_->C.outerStride();
    for (int j = 0; j < ws_->nvar; ++j) simd::copy(c + j * ldc, t + j * ldt, n);
    simd::copy(ws_->l.data() + row, ws_->rate_lo.data(), n);
    simd::copy(ws_->uvec.data() + row, ws_->rate_hi.data(), n);
    row += n;
  }
  if (num_config_rows_ > 0) {
    // −∂c/∂q · (joint map) w ≤ κ c, with q̇ = V_r Σ_r⁻¹ z (range_space) or J† u.
    const int nc = num_config_rows_;
    if (range_space)
      configuration_->constraint_rows(ws_->Gc, ws_->hc, joint_map(), ws_->C.block(row, 0, nc, ws_->nvar), ws_->uvec.segment(row, nc),
                                      !ws_->damped && ws_->basis.range_to_joint_upper_triangular());
    else
      configuration_->constraint_rows(ws_->Gc, ws_->hc, ws_->basis.pinv(), ws_->C.block(row, 0, nc, ws_->nvar), ws_->uvec.segment(row, nc));
    ws_->l.segment(row, nc).setConstant(-kInf);
    if (ws_->has_margin) ws_->uvec.segment(row, nc) -= ws_->config_margin;
    row += nc;
  }
  if (settings_.mode == FeasibilityMode::NullspacePair && r < m) {
    const int k = m - r;
    const auto N = ws_->basis.nullspace();
    ws_->C.block(row, 0, k, m) = N.transpose();
    ws_->C.block(row + k, 0, k, m) = -N.transpose();
    ws_->l.segment(row, 2 * k).setConstant(-kInf);
    ws_->uvec.segment(row, 2 * k).setZero();
    row += 2 * k;
  }
  ws_->nin = row;
  if (settings_.mode == FeasibilityMode::Equality) {
    ws_->neq = m - r;
    ws_->Aeq.topRows(ws_->neq) = ws_->basis.nullspace().transpose();  // b_eq stays the zero set in the constructor
  }
  return Status::Solved;
}

Status SafetyFilter::filter(const Eigen::Ref<const Eigen::MatrixXd>& J, const Eigen::Ref<const Eigen::VectorXd>& x,
                            const Eigen::Ref<const Eigen::VectorXd>& u_nom, FilterOutput& out) noexcept {
  return run(J, x, u_nom, ConfigurationViews{}, out);
}

Status SafetyFilter::filter(const Eigen::Ref<const Eigen::MatrixXd>& J, const Eigen::Ref<const Eigen::VectorXd>& x,
                            const Eigen::Ref<const Eigen::VectorXd>& u_nom, const Eigen::Ref<const Eigen::VectorXd>& q,
                            const Eigen::Ref<const Eigen::Matrix3Xd>& points,
                            const Eigen::Ref<const Eigen::MatrixXd>& point_jacobians, FilterOutput& out) noexcept {
  return run(J, x, u_nom, ConfigurationViews{&q, &points, &point_jacobians}, out);
}

Status SafetyFilter::refilter(const Eigen::Ref<const Eigen::MatrixXd>& J, const Eigen::Ref<const Eigen::VectorXd>& x,
                              const Eigen::Ref<const Eigen::VectorXd>& u_nom, FilterOutput& out) noexcept {
  return run(J, x, u_nom, ConfigurationViews{}, out, true);
}

Status SafetyFilter::refilter(const Eigen::Ref<const Eigen::MatrixXd>& J, const Eigen::Ref<const Eigen::VectorXd>& x,
                              const Eigen::Ref<const Eigen::VectorXd>& u_nom, const Eigen::Ref<const Eigen::VectorXd>& q,
                              const Eigen::Ref<const Eigen::Matrix3Xd>& points,
                              const Eigen::Ref<const Eigen::MatrixXd>& point_jacobians, FilterOutput& out) noexcept {
  return run(J, x, u_nom, ConfigurationViews{&q, &points, &point_jacobians}, out, true);
}

namespace {
// q̇ beyond [lo, hi] by more than half the verification tolerance τ (an infinite side is never exceeded:
// inf + τ max(1, inf) is inf; NaN is not exceeded here, the verification refuses it).
inline bool beyond(double q, double lo, double hi, double half_tau) noexcept {
  return q > hi + half_tau * std::max(1.0, std::abs(hi)) || q < lo - half_tau * std::max(1.0, std::abs(lo));
}
}  // namespace

inline bool SafetyFilter::rate_exceeded(int i, double qdot) const noexcept {
  return beyond(qdot, ws_->rate_lo(i), ws_->rate_hi(i), 0.5 * settings_.verification_tolerance);
}

inline bool SafetyFilter::rates_exceeded(const Eigen::VectorXd& qdot) const noexcept {
  const double *lo = ws_->rate_lo.data(), *hi = ws_->rate_hi.data(), *q = qdot.data();
  const double half_tau = 0.5 * settings_.verification_tolerance;
  for (int i = 0; i < settings_.joint_dim; ++i)
    if (beyond(q[i], lo[i], hi[i], half_tau)) return true;
  return false;
}

Status SafetyFilter::run(const Eigen::Ref<const Eigen::MatrixXd>& J, const Eigen::Ref<const Eigen::VectorXd>& x,
                         const Eigen::Ref<const Eigen::VectorXd>& u_nom, const ConfigurationViews& c,
                         FilterOutput& out, bool reuse_decomposition) noexcept {
  const auto t0 = detail::Clock::now();
  const int m = settings_.task_dim, n = settings_.joint_dim, nb = num_barrier_rows_;
  const int nl = static_cast<int>(settings_.joint_velocity_limit.size());
  const int nc = num_config_rows_;
  const bool sized = detail::output_matches(out, m, n, nb, nl, nc);
  detail::BusyGuard guard(busy_);
  if (const Status entry = detail::check_step_entry(out, sized, guard, t0); entry != Status::Solved) return entry;
  out.iterations = 0;
  out.solve_time_us = 0.0;
  InputError error = InputError::None;
  Status status = assemble(J, x, u_nom, c, error, reuse_decomposition);
  // One clock read ends the assembly (and the scaling below) and starts the QP's solve time.
  const auto t1 = detail::Clock::now();
  out.decomposition_time_us = std::chrono::duration<double, std::micro>(t1 - t0).count();
  // rank = -1, sigma_min = 0 where J was not decomposed (basis then still holds an older J).
  out.rank = ws_->decomposed ? ws_->basis.rank() : -1;
  // After the QR path the certified bounds (it is taken only where they show σ_r ≥ warning_sigma, so
  // the warning is decided as with the SVD), else the singular values.
  const bool bounds = ws_->decomposed && ws_->basis.used_qr();  // certified σ_min ≥ warning_sigma then
  out.sigma_exact = !bounds;
  out.sigma_min = !ws_->decomposed ? 0.0 : bounds ? ws_->basis.sigma_min_lower_bound() : ws_->basis.sigma_min();
  out.sigma_max = !ws_->decomposed ? 0.0 : bounds ? ws_->basis.sigma_max_upper_bound() : ws_->basis.sigma_max();
  out.sigma_range_min = !ws_->decomposed ? 0.0 : bounds ? ws_->basis.sigma_min_lower_bound() : detail::sigma_range_min(ws_->basis);
  out.max_abs_qdot = 0.0;
  out.warnings = detail::singularity_warnings(settings_, ws_->decomposed, out.sigma_range_min, nullptr);
  out.h = ws_->hval;
  out.configuration_h = ws_->hc;
  if (status != Status::Solved) {
    detail::set_fallback(out, status, error);
    out.total_time_us = detail::elapsed_us(t0);
    return status;
  }

  scale_problem();
  QpSolveOptions qp_options;  // H = I when H holds it (set_identity_hessian); QP timed from t1
  qp_options.hessian_is_identity = ws_->identity_n == ws_->nvar;
  qp_options.start_time = t1;
  status = ws_->solver.solve(ws_->hessian(), ws_->g.head(ws_->nvar), ws_->Aeq.topLeftCorner(ws_->neq, ws_->nvar),
                             ws_->beq.head(ws_->neq), ws_->C.topLeftCorner(ws_->nin, ws_->nvar), ws_->l.head(ws_->nin),
                             ws_->uvec.head(ws_->nin), ws_->result, qp_options);
  out.iterations = ws_->result.iterations;
  out.solve_time_us = ws_->result.solve_time_us;
  bool relaxed = false;
  if (status == Status::Infeasible && settings_.infeasible == InfeasibleResponse::LeastViolation) {
    // Recovery (src/recovery.cpp): least violation of the barrier rows, then tracking with it fixed.
    int iterations = 0;
    double time_us = 0.0;
    status = solve_least_violation(iterations, time_us);
    out.iterations += iterations;
    out.solve_time_us += time_us;
    relaxed = is_success(status);
  }
  if (!is_success(status)) {
    detail::set_fallback(out, status);
    out.total_time_us = detail::elapsed_us(t0);
    return status;
  }

  // Mode None executes J J† û, which may break the barriers by design: its barrier rows are checked
  // with the optimizer's û; every other mode with what the robot executes.
  const bool none = settings_.mode == FeasibilityMode::None;
  const double request = ws_->request;  // ‖u_nom‖∞ (assemble)
  // Rows with a margin or a slack are checked against their own bound κh − μ + s.
  const bool shifted = relaxed || ws_->has_margin;
  bool retry = false;
  for (;; retry = true) {
    compute_velocities(J, out);
    if (nl > 0 && rates_exceeded(out.qdot)) {
      status = hold_joint_rates(J, nb, status, out, retry);  // joint-rate rows follow the barrier rows
      if (!is_success(status)) {
        if (retry) status = Status::NumericalError;  // the first answer's failure: its verification
        break;
      }
    }
    detail::small_matvec(ws_->G, out.u_exec, out.hdot);
    if (nc > 0) ConfigurationBarrierSet::rate(ws_->Gc, out.qdot, out.configuration_hdot);
    if (shifted) set_bound_offsets(relaxed);
    if (detail::verify_step(settings_, barriers_, ws_->hval, ws_->G, ws_->C.topLeftCorner(nb, ws_->nvar),
                            none ? out.u : out.u_exec, request, ws_->velocity_scale, J, out,
                            shifted ? &ws_->offset : nullptr, &ws_->rate_lo, &ws_->rate_hi) &&
        (nc == 0 || detail::verify_configuration(settings_, configuration_->row_kappa(), ws_->hc, ws_->Gc,
                                                 ws_->C.block(nb + nl, 0, nc, ws_->nvar), out.qdot, request,
                                                 ws_->velocity_scale, shifted ? &ws_->config_offset : nullptr)))
      break;
    status = Status::NumericalError;
    if (retry || relaxed) break;
    // Once: the same problem with every inequality row held to kRetryTolerance of the QP's tolerance
    // (what the executed velocity adds to a row, J J† u − u, grows with the tolerance that the modes
    // solving in u hold Nᵀu = 0 to, and a rate row's with 1/σ_r).
    ws_->row_tol.head(ws_->nin).setConstant(kRetryTolerance);
    status = solve_qp_again(out, ws_->row_tol.data());
    if (!is_success(status)) {
      status = Status::NumericalError;  // (the first answer was found; it failed its verification)
      break;
    }
  }
  if (retry) ws_->row_tol.setOnes();
  if (!is_success(status)) {
    detail::set_fallback(out, status);
    out.total_time_us = detail::elapsed_us(t0);
    return status;
  }
  detail::report_active(ws_->result, nb, nl, out);
  if (nc > 0) detail::report_configuration_active(ws_->result, nb + nl, out);
  out.qp_cost = detail::weighted_cost(settings_.weight, out.u, u_nom, ws_->wun);
  report_rows(out, relaxed);
  if (relaxed) status = Status::Relaxed;
  out.max_abs_qdot = n > 0 ? out.qdot.cwiseAbs().maxCoeff() : 0.0;
  if (settings_.singularity.warning_joint_rate.size() > 0) {
    const Eigen::Ref<const Eigen::VectorXd> qdot(out.qdot);
    out.warnings = detail::singularity_warnings(settings_, true, out.sigma_range_min, &qdot);
  }
  // Else the warning level is joint_velocity_limit, which verify_step has just held q̇ to with the
  // same slack: JointRateExtreme cannot be set, and NearSingular was decided above.
  out.status = status;
  out.input_error = InputError::None;
  out.total_time_us = detail::elapsed_us(t0);
  return status;
}

void SafetyFilter::set_identity_hessian() noexcept {
  if (ws_->identity_n == ws_->nvar) return;  // H holds this identity from an earlier call
  Eigen::Map<Eigen::MatrixXd>(ws_->H.data(), ws_->nvar, ws_->nvar).setIdentity();
  ws_->identity_n = ws_->nvar;
}

void SafetyFilter::compute_velocities(const Eigen::Ref<const Eigen::MatrixXd>& J, FilterOutput& out) noexcept {
  if (settings_.mode == FeasibilityMode::RangeSpace) {
    // z s first (s a power of two: exact), then u = U_r (z s) and q̇ = V_r Σ_r⁻¹ (z s).
    const double* z = ws_->result.x().data();
    for (int k = 0; k < ws_->nvar; ++k) ws_->zs[k] = z[k] * ws_->velocity_scale;
    const auto zs = ws_->zs.head(ws_->nvar);
    // After the QR path (m ≥ n) the joint map is R⁻¹: at n = 7 (9 x 7, 7 x 7) its zeros below the
    // diagonal are skipped.
    const auto T = joint_map();
    // The triangular product at the sizes of simd::TriangularJointMaps; false: none of them.
    auto triangular = [&](auto kn) {
      constexpr int kN = decltype(kn)::value;
      if constexpr (kN > 0)
        simd::matvec_columns<kN, true>(T.data(), T.outerStride(), kN, ws_->nvar, ws_->zs.data(), out.qdot.data());
      return kN > 0;
    };
    if (ws_->damped || !ws_->basis.range_to_joint_upper_triangular() ||
        !simd::dispatch(simd::TriangularJointMaps{}, static_cast<int>(T.rows()), triangular))
      detail::small_matvec(T, zs, out.qdot);
    if (settings_.joint_velocity_limit.size() > 0) hold_rates_at_limits(T, ws_->zs.data(), ws_->rate_lo, ws_->rate_hi, out.qdot);
    if (ws_->implicit_range) {  // u = U_r z = J X z = J q̇ = u_exec
      detail::small_matvec(J, out.qdot, out.u_exec);
      out.u = out.u_exec;
      return;
    }
    detail::small_matvec(task_map(), zs, out.u);
  } else {
    out.u = ws_->result.x() * ws_->velocity_scale;
    detail::small_matvec(ws_->basis.pinv(), out.u, out.qdot);
    if (settings_.joint_velocity_limit.size() > 0)
      hold_rates_at_limits(ws_->basis.pinv(), out.u.data(), ws_->rate_lo, ws_->rate_hi, out.qdot);
  }
  detail::small_matvec(J, out.qdot, out.u_exec);
}

// The QP holds each joint-rate side (a row fixed as the equality q̇_i = ±q̇_lim,i too) to
// feasibility_tolerance per unit-normalised row: s · tol · ‖C_i‖ rad/s in the joint's units (C_i the
// row in the scaled variables, s the velocity scale), plus the rounding of the row's product.
// Near-singular J (‖C_i‖ ≈ 1/σ_r) with a large request (s ≫ q̇_lim) makes that more than the
// verification's 1e-9 rad/s. A rate beyond its limit by no more than that is set to the limit,
// which the QP has met to its tolerance; the caller recomputes the executed velocity from it and
// every barrier row is then verified with it. A larger excess is left for the verification to
// refuse. Returns whether a rate changed.
bool SafetyFilter::hold_rates_within_tolerance(int first, Eigen::VectorXd& qdot) noexcept {
  const double tol = settings_.qp.feasibility_tolerance, eps = std::numeric_limits<double>::epsilon();
  const double* v = ws_->result.x().data();
  bool held = false;
  for (int i = 0; i < settings_.joint_dim; ++i) {
    const double q = qdot(i);
    const double side = q > ws_->rate_hi(i) ? ws_->rate_hi(i) : q < ws_->rate_lo(i) ? ws_->rate_lo(i) : q;
    if (!(side != q)) continue;  // within the bounds, an infinite bound, or NaN (verified later)
    const int row = first + i;
    double norm_sq = 0.0, terms = 0.0;
    for (int j = 0; j < ws_->nvar; ++j) {
      norm_sq += ws_->C(row, j) * ws_->C(row, j);
      terms += std::abs(ws_->C(row, j) * v[j]);
    }
    const double allowed = ws_->velocity_scale * (tol * std::sqrt(norm_sq) + 1e3 * eps * terms);
    if (std::abs(q - side) <= allowed) {
      qdot(i) = side;
      held = true;
    }
  }
  return held;
}

// Joint-rate rows in rad/s; called when a rate exceeds its limit (rates_exceeded). The QP holds a row
// to feasibility_tolerance · ‖row‖, and a row of J† has norm ≈ 1/σ_r, so an inactive row may exceed
// its limit by up to 1e-10/σ_r rad/s. First the same problem is solved with the joint-rate rows held
// to a tenth of the verification's tolerance in rad/s (hold_rates_tighter; if that solve fails, the
// first problem again). A row that still exceeds its limit by more than the verification tolerance
// is exceeded by the optimum of the problem without that row, so the optimum of the full problem has
// the row active: it is re-solved with those rows as equalities q̇_i = ±q̇_lim,i. Each pass fixes at
// least one new row, so at most n passes. Fixing several rows at once can be wrong (one row's excess
// may come from another's): if a re-solve fails, the rows are released and the problem is solved as
// before the passes. Every re-solve uses the same tolerance factors. A rate still beyond its limit by
// no more than the QP's tolerance on its row is then held at the limit (hold_rates_within_tolerance);
// the caller verifies every barrier row with the executed velocity. Returns `status` (the first
// solve's) or the status of the last re-solve; a failure leaves the output to the caller.
Status SafetyFilter::hold_joint_rates(const Eigen::Ref<const Eigen::MatrixXd>& J, int first, Status status,
                                      FilterOutput& out, bool retry) noexcept {
  const int n = settings_.joint_dim;
  // The tolerance factors of the re-solves below: the retry's on every row, else none (all 1).
  const double* base = retry ? ws_->row_tol.data() : nullptr;
  const double* factors = base;
  if (hold_rates_tighter(first, retry ? kRetryTolerance : 1.0)) {
    const Status tightened = solve_qp_again(out, ws_->row_tol.data());
    if (is_success(tightened)) {
      factors = ws_->row_tol.data();
      status = tightened;
    } else {
      if (retry) ws_->row_tol.segment(first, n).setConstant(kRetryTolerance);  // the retry's factors again
      status = solve_qp_again(out, base);  // the first answer again
      if (!is_success(status)) return status;
    }
    compute_velocities(J, out);
  }
  bool fixed_any = false;
  for (int pass = 0; pass < n; ++pass) {
    bool changed = false;
    for (int i = 0; i < n; ++i) {
      if (!rate_exceeded(i, out.qdot(i))) continue;
      const double side = (out.qdot(i) > ws_->rate_hi(i) ? ws_->rate_hi(i) : ws_->rate_lo(i)) / ws_->velocity_scale;
      if (ws_->l(first + i) == side && ws_->uvec(first + i) == side) continue;  // fixed already
      ws_->l(first + i) = ws_->uvec(first + i) = side;
      changed = fixed_any = true;
    }
    if (!changed) break;
    status = solve_qp_again(out, factors);
    if (!is_success(status)) {
      for (int i = 0; i < n; ++i) {  // release every fixed row: the problem as solved before the passes
        ws_->l(first + i) = ws_->rate_lo(i) / ws_->velocity_scale;
        ws_->uvec(first + i) = ws_->rate_hi(i) / ws_->velocity_scale;
      }
      status = solve_qp_again(out, factors);
      if (!is_success(status)) return status;
      compute_velocities(J, out);
      break;
    }
    compute_velocities(J, out);
  }
  if (fixed_any && hold_rates_within_tolerance(first, out.qdot)) detail::small_matvec(J, out.qdot, out.u_exec);
  return status;
}

// The QP holds row i to tol per unit-normalised row: s · tol · ‖C_i‖ rad/s for a joint-rate row (C_i in
// the scaled variables, s the velocity scale), which near-singular J (‖C_i‖ ≈ 1/σ_r) with a large
// request makes up to rad/s. Factors t_i = 0.1 τ max(1, q̇_lim,i) / (s tol ‖C_i‖) (at most 1) on
// the joint-rate rows hold each to a tenth of the verification's tolerance τ in rad/s instead.
// Factors are capped at `cap` (1, or the retry's factor on every row). Returns false when no factor is
// below the cap (the same problem again).
bool SafetyFilter::hold_rates_tighter(int first, double cap) noexcept {
  const double tol = settings_.qp.feasibility_tolerance, tau = settings_.verification_tolerance;
  bool tighter = false;
  for (int i = 0; i < settings_.joint_dim; ++i) {
    const int row = first + i;
    double norm_sq = 0.0;
    for (int j = 0; j < ws_->nvar; ++j) norm_sq += ws_->C(row, j) * ws_->C(row, j);
    // the verification's slack on the row, τ max(1, |bound|), with the larger finite side
    double bound = 1.0;
    if (std::isfinite(ws_->rate_hi(i))) bound = std::max(bound, std::abs(ws_->rate_hi(i)));
    if (std::isfinite(ws_->rate_lo(i))) bound = std::max(bound, std::abs(ws_->rate_lo(i)));
    double t = 0.1 * tau * bound / (ws_->velocity_scale * tol * std::sqrt(norm_sq));
    if (!(t < cap)) t = cap;  // (a zero row, or one held tightly enough already)
    t = std::max(t, 1e-250);
    ws_->row_tol(row) = t;
    tighter = tighter || t < cap;
  }
  return tighter;
}

Status SafetyFilter::solve_qp_again(FilterOutput& out, const double* row_tolerance_factor) noexcept {
  Workspace& w = *ws_;
  QpSolveOptions options;
  options.row_tolerance_factor = row_tolerance_factor;
  const Status status = w.solver.solve(w.hessian(), w.g.head(w.nvar), w.Aeq.topLeftCorner(w.neq, w.nvar),
                                       w.beq.head(w.neq), w.C.topLeftCorner(w.nin, w.nvar), w.l.head(w.nin),
                                       w.uvec.head(w.nin), w.result, options);
  out.iterations += w.result.iterations;
  out.solve_time_us += w.result.solve_time_us;
  return status;
}

// The QP's tolerances are absolute (1e-10 per unit-normalised row), so a step whose velocities are
// 1e-8 would be solved to 1 % and one whose velocities are 1e8 beyond double precision. The QP is
// therefore solved in v = u / s: ½ vᵀHv + (g/s)ᵀv, l/s ≤ C v ≤ u/s (the objective is scaled by 1/s²,
// the equalities Nᵀ v = 0 are homogeneous), with s the power of two nearest the larger of ‖u_nom‖∞
// and the task velocity the violated barrier rows demand (|κh| / ‖row‖ where κh < 0). A power of two
// makes the scaling exact in floating point; s = 1 when both are 0.
void SafetyFilter::scale_problem() noexcept {
  const double request = ws_->request;  // ‖u_nom‖∞ (assemble)
  // Task-barrier rows (first) and configuration rows (after the joint-rate rows): their κh does not
  // depend on the task, so a violated configuration row demands |κc| / ‖row‖ like a task row.
  const int first_config = num_barrier_rows_ + static_cast<int>(settings_.joint_velocity_limit.size());
  const double demand = std::max(
      detail::demanded_velocity(ws_->C.topLeftCorner(num_barrier_rows_, ws_->nvar), ws_->uvec.head(num_barrier_rows_),
                                num_barrier_rows_),
      detail::demanded_velocity(ws_->C.block(first_config, 0, num_config_rows_, ws_->nvar),
                                ws_->uvec.segment(first_config, num_config_rows_), num_config_rows_));
  ws_->velocity_scale = detail::power_of_two_scale(std::max(request, demand));
  if (ws_->velocity_scale == 1.0) return;
  const double inv = 1.0 / ws_->velocity_scale;  // exact (a power of two)
  double *g = ws_->g.data(), *lo = ws_->l.data(), *hi = ws_->uvec.data();
  for (int i = 0; i < ws_->nvar; ++i) g[i] *= inv;
  for (int i = 0; i < ws_->nin; ++i) {
    lo[i] *= inv;
    hi[i] *= inv;
  }
}

Status SafetyFilter::set_joint_velocity_limit(const Eigen::Ref<const Eigen::VectorXd>& limit,
                                              InputError* error) noexcept {
  detail::BusyGuard guard(busy_);
  if (!guard.owned()) return Status::Busy;
  const InputError e = detail::check_joint_limit(settings_, limit);
  if (error) *error = e;
  if (e != InputError::None) return Status::InvalidInput;
  settings_.joint_velocity_limit = limit;  // same sizes: no allocation
  ws_->rate_hi = limit;
  ws_->rate_lo = -limit;
  return Status::Solved;
}

Status SafetyFilter::set_joint_velocity_bounds(const Eigen::Ref<const Eigen::VectorXd>& lower,
                                               const Eigen::Ref<const Eigen::VectorXd>& upper, InputError* error) noexcept {
  detail::BusyGuard guard(busy_);
  if (!guard.owned()) return Status::Busy;
  const Eigen::VectorXd& lim = settings_.joint_velocity_limit;
  InputError e = InputError::None;
  if (lim.size() == 0) e = InputError::JointLimitsNotConfigured;
  else if (lower.size() != lim.size() || upper.size() != lim.size()) e = InputError::JointLimitSize;
  else
    for (Eigen::Index i = 0; i < lim.size(); ++i)  // (false for NaN)
      if (!(-lim(i) <= lower(i) && lower(i) <= upper(i) && upper(i) <= lim(i))) e = InputError::JointLimitInvalid;
  if (error) *error = e;
  if (e != InputError::None) return Status::InvalidInput;
  ws_->rate_lo = lower;  // same sizes: no allocation
  ws_->rate_hi = upper;
  return Status::Solved;
}

const Eigen::VectorXd& SafetyFilter::joint_velocity_lower() const noexcept { return ws_->rate_lo; }
const Eigen::VectorXd& SafetyFilter::joint_velocity_upper() const noexcept { return ws_->rate_hi; }

QpProblem SafetyFilter::build(const Eigen::Ref<const Eigen::MatrixXd>& J, const Eigen::Ref<const Eigen::VectorXd>& x,
                              const Eigen::Ref<const Eigen::VectorXd>& u_nom, const ConfigurationViews& c,
                              bool relaxation) {
  const char* what = relaxation ? "build_relaxation_problem" : "build_problem";
  if (relaxation && settings_.infeasible != InfeasibleResponse::LeastViolation)
    throw std::invalid_argument(std::string(what) + ": the filter's infeasible response is stop; allowed: "
                                "a filter built with infeasible = least_violation");
  detail::BusyGuard guard(busy_);
  if (!guard.owned()) throw std::runtime_error(std::string(what) + ": the filter is busy with another call");
  InputError error = InputError::None;
  if (assemble(J, x, u_nom, c, error) != Status::Solved)
    throw std::invalid_argument(std::string(detail::kBuildProblemInputError) + ": " + describe(error));
  Workspace& w = *ws_;
  if (!relaxation)
    return detail::copy_problem(w.hessian(), w.g.head(w.nvar), w.Aeq.topLeftCorner(w.neq, w.nvar), w.beq.head(w.neq),
                                w.C.topLeftCorner(w.nin, w.nvar), w.l.head(w.nin), w.uvec.head(w.nin));
  assemble_relaxation();
  const int ns = num_barrier_rows_ + num_config_rows_, nw = w.nvar + ns;
  return detail::copy_problem(w.Hx.topLeftCorner(nw, nw), w.gx.head(nw), w.Aeqx.topLeftCorner(w.neq, nw),
                              w.beqx.head(w.neq), w.Cx.topLeftCorner(w.nin + ns, nw), w.lx.head(w.nin + ns),
                              w.ux.head(w.nin + ns));
}

}  // namespace rangeguard

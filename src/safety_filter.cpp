#include "rangeguard/safety_filter.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>
#include <string>
#include <utility>

#include "filter_common.hpp"
#include "sample_bound.hpp"
#include "singularity.hpp"

namespace rangeguard {

namespace {
constexpr double kInf = std::numeric_limits<double>::infinity();

int max_inequalities(const SafetyFilterSettings& s, int barrier_rows, int configuration_rows) {
  int rows = barrier_rows + static_cast<int>(s.joint_velocity_limit.size()) + configuration_rows;
  if (s.mode == FeasibilityMode::NullspacePair) rows += 2 * s.task_dim;
  return rows;
}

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
void hold_rates_at_limits(const Eigen::Ref<const Eigen::MatrixXd>& M, const double* v, const Eigen::VectorXd& limit,
                          Eigen::VectorXd& qdot) noexcept {
  const Eigen::Index rows = limit.size(), k = M.cols();
  for (Eigen::Index i = 0; i < rows; ++i) {
    const double lim = limit[i], q = qdot[i];
    if (!(std::abs(q) > lim)) continue;  // within the limit, an infinite limit, or NaN (verified later)
    double a = 0.0;
    for (Eigen::Index j = 0; j < k; ++j) a += std::abs(M(i, j) * v[j]);
    if (std::abs(q) - lim <= 64.0 * static_cast<double>(k) * std::numeric_limits<double>::epsilon() * a)
      qdot[i] = std::copysign(lim, q);
  }
}

}  // namespace

SafetyFilter::SafetyFilter(SafetyFilterSettings settings, std::vector<BarrierPtr> barriers,
                           std::shared_ptr<const ConfigurationBarrierSet> configuration)
    : settings_(validated(settings)),
      barriers_(std::move(barriers)),
      num_barrier_rows_(detail::validate_barriers(settings_, barriers_)),
      configuration_(std::move(configuration)),
      num_config_rows_(validate_configuration(settings_, configuration_.get())),
      basis_(settings_.task_dim, settings_.joint_dim, basis_settings(settings_)),
      solver_(settings_.task_dim, settings_.mode == FeasibilityMode::Equality ? settings_.task_dim : 0,
              max_inequalities(settings_, num_barrier_rows_, num_config_rows_), settings_.qp),
      result_(solver_.make_result()),
      relax_solver_(detail::relaxation_variables(settings_, num_barrier_rows_ + num_config_rows_),
                    relaxation_equalities(settings_),
                    relaxation_inequalities(settings_, num_barrier_rows_, num_config_rows_), settings_.qp),
      relax_result_(relax_solver_.make_result()) {
  const int m = settings_.task_dim;
  allocate_recovery();
  weight_is_identity_ = settings_.weight.size() == 0 || settings_.weight.isIdentity(0.0);
  const int rows = max_inequalities(settings_, num_barrier_rows_, num_config_rows_);
  G_.setZero(num_barrier_rows_, m);
  hval_.setZero(num_barrier_rows_);
  Gc_.setZero(num_config_rows_, settings_.joint_dim);
  hc_.setZero(num_config_rows_);
  H_.setZero(m, m);
  g_.setZero(m);
  C_.setZero(rows, m);
  l_.setZero(rows);
  uvec_.setZero(rows);
  Aeq_.setZero(m, m);
  beq_.setZero(m);
  WU_.setZero(m, m);
  wun_.setZero(m);
  zs_.setZero(m);
  wn_.setZero(settings_.joint_dim);
  if (settings_.singularity.damping > 0.0) {
    TU_.setZero(m, m);
    TJ_.setZero(settings_.joint_dim, m);
    effort_.setZero(m);
  }
}

Eigen::Block<const Eigen::MatrixXd, Eigen::Dynamic, Eigen::Dynamic, true> SafetyFilter::task_map() const {
  return damped_ ? TU_.leftCols(basis_.rank()) : basis_.range();
}

Eigen::Block<const Eigen::MatrixXd, Eigen::Dynamic, Eigen::Dynamic, true> SafetyFilter::joint_map() const {
  return damped_ ? TJ_.leftCols(basis_.rank()) : basis_.range_to_joint();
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
  if (!configuration_->evaluate(q, points, pj, hc_, Gc_)) return InputError::BarrierNotFinite;
  const auto& kappa = configuration_->row_kappa();
  for (int i = 0; i < num_config_rows_; ++i)
    if (!(std::abs(hc_(i)) <= kMaxInputMagnitude) || !(std::abs(kappa(i) * hc_(i)) <= kMaxInputMagnitude))
      return InputError::BarrierMagnitude;
  if (!detail::within_input_magnitude(Gc_)) return InputError::BarrierMagnitude;  // every entry of ∂c/∂q
  return InputError::None;
}

Status SafetyFilter::assemble(const Eigen::Ref<const Eigen::MatrixXd>& J, const Eigen::Ref<const Eigen::VectorXd>& x,
                              const Eigen::Ref<const Eigen::VectorXd>& u_nom, const ConfigurationViews& c,
                              InputError& error, bool reuse_decomposition) noexcept {
  constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
  nvar_ = neq_ = nin_ = 0;
  decomposed_ = false;
  const bool reuse = reuse_decomposition && basis_current_;
  basis_current_ = false;
  detail::InputMaxima maxima;
  error = detail::check_inputs(settings_, J, x, u_nom, &maxima);
  if (error != InputError::None) {
    hval_.setConstant(kNaN);  // nothing was evaluated this step
    hc_.setConstant(kNaN);
    return Status::InvalidInput;
  }
  request_ = maxima.nominal;  // ‖u_nom‖∞
  if (!reuse && basis_.decompose(J, maxima.jacobian) != Status::Solved) {  // J was scanned by check_inputs
    hval_.setConstant(kNaN);
    hc_.setConstant(kNaN);
    error = InputError::JacobianNotFinite;
    return Status::InvalidInput;
  }
  decomposed_ = basis_current_ = true;
  error = detail::evaluate_barriers(barriers_, x, hval_, G_);
  const InputError config_error = evaluate_configuration(c);
  if (config_error != InputError::None) hc_.setConstant(kNaN);
  if (error == InputError::None) error = config_error;
  if (error != InputError::None) return Status::InvalidInput;

  const int m = settings_.task_dim, n = settings_.joint_dim, r = basis_.rank();
  const int nb = num_barrier_rows_;
  const int nl = static_cast<int>(settings_.joint_velocity_limit.size());
  const bool range_space = settings_.mode == FeasibilityMode::RangeSpace;
  nvar_ = range_space ? r : m;
  // Damped execution (singularity.damping = λ > 0, RangeSpace only; docs/singularity.md): the maps
  // U_r and V_r Σ_r⁻¹ below become U_r diag(a) and V_r diag(a) Σ_r⁻¹, a_i = σ_i/√(σ_i² + λ²), and the
  // Hessian gains diag(λ²/(σ_i² + λ²)), i.e. the QP minimizes ½‖u_exec − u_nom‖²_W + ½λ²‖q̇‖² (per
  // direction λ_i with a damping region).
  // After the QR path (σ_min ≥ damping_region certified) no direction is damped: the plain maps.
  damped_ = range_space && settings_.singularity.damping > 0.0 && !basis_.used_qr();
  if (damped_) detail::damped_range_maps(basis_, settings_.singularity.damping, settings_.singularity.damping_region, TU_,
                                          TJ_, effort_);
  // After the QR path (m ≥ n, well conditioned) U_r = J X with X = R⁻¹ = range_to_joint(), upper
  // triangular, and RangeBasis leaves U_r unformed (range_is_implicit()): with W = I every product
  // with U_r is taken through J and X here (g, the barrier rows, u = J q̇), and U_r is never formed.
  implicit_range_ = range_space && !damped_ && weight_is_identity_ && basis_.range_is_implicit();

  // Objective. Variable u: H = W, g = −W u_nom. Variable z (u = U_r z): H = U_rᵀ W U_r, g = −U_rᵀ W u_nom.
  // H is stored contiguously (nvar × nvar in H_'s first entries); the QP is told when it is I
  // (QpSolveOptions::hessian_is_identity, from identity_n_).
  Eigen::Map<Eigen::MatrixXd> H(H_.data(), nvar_, nvar_);
  auto g = g_.head(nvar_);
  if (implicit_range_) {
    set_identity_hessian();
    // g = −U_rᵀ u_nom = −Xᵀ (Jᵀ u_nom); column k of X has its entries 0..k.
    double* w = wn_.data();
    for (int j = 0; j < n; ++j)
      w[j] = detail::dot_task(J.data() + static_cast<std::ptrdiff_t>(j) * J.outerStride(), u_nom.data(), m);
    const auto X = basis_.range_to_joint();
    for (int k = 0; k < r; ++k)
      g[k] = -detail::dot_pairs<0>(X.data() + static_cast<std::ptrdiff_t>(k) * X.outerStride(), w, k + 1);
  } else if (range_space) {
    const auto Ur = task_map();
    if (weight_is_identity_) {
      set_identity_hessian();  // damped: diag(a_i² + λ²/(σ_i² + λ²)) = I
      const double* ur = Ur.data();
      for (int k = 0; k < r; ++k)  // g = −U_rᵀ u_nom
        g[k] = -detail::dot_pairs<0>(ur + static_cast<std::ptrdiff_t>(k) * Ur.outerStride(), u_nom.data(), m);
    } else {
      identity_n_ = -1;
      auto WU = WU_.leftCols(r);
      WU.noalias() = settings_.weight * Ur;
      H.noalias() = Ur.transpose() * WU;
      if (damped_) H.diagonal() += effort_.head(r);
      g.noalias() = WU.transpose() * u_nom;
      g *= -1.0;
    }
  } else if (weight_is_identity_) {
    set_identity_hessian();
    g = -u_nom;
  } else {
    identity_n_ = -1;
    H = settings_.weight;
    g.noalias() = settings_.weight * u_nom;
    g *= -1.0;
  }

  // Inequality rows: barriers, then joint-rate limits, then (nullspace_pair) ±Nᵀ.
  int row = 0;
  if (nb > 0) {
    if (implicit_range_) {
      // Row i of −G U_r = −(Xᵀ (Jᵀ G_iᵀ))ᵀ, as g above: t = Jᵀ G_iᵀ, then entry j = −X(0..j, j) · t(0..j).
      const Eigen::Index ldg = G_.outerStride(), ldc = C_.outerStride();
      const auto X = basis_.range_to_joint();
      double *t = wn_.data(), *grow = zs_.data();  // (zs_ is free until compute_velocities)
      for (int i = 0; i < nb; ++i) {
        const double* gi = G_.data() + i;
        if (ldg != 1) {
          for (int k = 0; k < m; ++k) grow[k] = gi[k * ldg];
          gi = grow;
        }
        for (int j = 0; j < n; ++j)
          t[j] = detail::dot_task(J.data() + static_cast<std::ptrdiff_t>(j) * J.outerStride(), gi, m);
        for (int j = 0; j < r; ++j)
          C_.data()[i + j * ldc] = -detail::dot_pairs<0>(X.data() + static_cast<std::ptrdiff_t>(j) * X.outerStride(), t, j + 1);
      }
    } else if (range_space) {
      // −(G T)_{ij} = −Σ_k G_ik T_kj, summed in the order k = 0, 1, … as Eigen's coefficient-based
      // product of these sizes does (the same bits), without its dynamic-size setup.
      const auto T = task_map();
      const double* t = T.data();
      const Eigen::Index ldt = T.outerStride();
      const Eigen::Index ldg = G_.outerStride(), ldc = C_.outerStride();
      const double* g = G_.data();
      double* c = C_.data();
      // With SSE2 two rows at a time, and an odd last row two columns at a time: the same products
      // and sums in each lane.
      int pairs_end = 0;
#if RANGEGUARD_SSE2
      const __m128d sign = _mm_set1_pd(-0.0);
      pairs_end = nb - nb % 2;
      for (int j = 0; j < nvar_; ++j) {
        const double* tj = t + j * ldt;
        for (int i = 0; i < pairs_end; i += 2) {
          __m128d s = _mm_mul_pd(_mm_loadu_pd(g + i), _mm_set1_pd(tj[0]));
          for (int k = 1; k < m; ++k) s = _mm_add_pd(s, _mm_mul_pd(_mm_loadu_pd(g + i + k * ldg), _mm_set1_pd(tj[k])));
          _mm_storeu_pd(c + i + j * ldc, _mm_xor_pd(s, sign));
        }
      }
#endif
      for (int i = pairs_end; i < nb; ++i) {
        int j = 0;
#if RANGEGUARD_SSE2
        for (; j + 1 < nvar_; j += 2) {
          const double *t0 = t + j * ldt, *t1 = t0 + ldt;
          __m128d s = _mm_mul_pd(_mm_set1_pd(g[i]), _mm_loadh_pd(_mm_load_sd(t0), t1));
          for (int k = 1; k < m; ++k)
            s = _mm_add_pd(s, _mm_mul_pd(_mm_set1_pd(g[i + k * ldg]), _mm_loadh_pd(_mm_load_sd(t0 + k), t1 + k)));
          s = _mm_xor_pd(s, sign);
          _mm_storel_pd(c + i + j * ldc, s);
          _mm_storeh_pd(c + i + (j + 1) * ldc, s);
        }
#endif
        for (; j < nvar_; ++j) {
          const double* tj = t + j * ldt;
          double s = g[i] * tj[0];
          for (int k = 1; k < m; ++k) s += g[i + k * ldg] * tj[k];
          c[i + j * ldc] = -s;  // −∂h/∂x u ≤ κ h
        }
      }
    } else {
      C_.block(0, 0, nb, nvar_) = -G_;  // −∂h/∂x u ≤ κ h
    }
    detail::set_barrier_bounds(barriers_, hval_, l_.head(nb), uvec_.head(nb));
    if (has_margin_) uvec_.head(nb) -= margin_;  // −∂h/∂x u ≤ κh − μ (docs/sampled_data.md)
    row = nb;
  }
  if (nl > 0) {
    // Plain loops: at these sizes the setup of Eigen's dynamic block assignments costs more than the copies.
    const Eigen::Ref<const Eigen::MatrixXd> T = range_space ? Eigen::Ref<const Eigen::MatrixXd>(joint_map())
                                                            : Eigen::Ref<const Eigen::MatrixXd>(basis_.pinv());
    const double* t = T.data();
    double* c = C_.data() + row;
    const Eigen::Index ldt = T.outerStride(), ldc = C_.outerStride();
    for (int j = 0; j < nvar_; ++j) {
      const double* tj = t + j * ldt;
      double* cj = c + j * ldc;
      int i = 0;
#if RANGEGUARD_SSE2
      for (; i + 1 < n; i += 2) _mm_storeu_pd(cj + i, _mm_loadu_pd(tj + i));
#endif
      for (; i < n; ++i) cj[i] = tj[i];
    }
    const double* lim = settings_.joint_velocity_limit.data();
    double *lo = l_.data() + row, *hi = uvec_.data() + row;
    for (int i = 0; i < n; ++i) {
      lo[i] = -lim[i];
      hi[i] = lim[i];
    }
    row += n;
  }
  if (num_config_rows_ > 0) {
    // −∂c/∂q · (joint map) w ≤ κ c, with q̇ = V_r Σ_r⁻¹ z (range_space) or J† u.
    const int nc = num_config_rows_;
    if (range_space)
      configuration_->constraint_rows(Gc_, hc_, joint_map(), C_.block(row, 0, nc, nvar_), uvec_.segment(row, nc),
                                      !damped_ && basis_.range_to_joint_upper_triangular());
    else
      configuration_->constraint_rows(Gc_, hc_, basis_.pinv(), C_.block(row, 0, nc, nvar_), uvec_.segment(row, nc));
    l_.segment(row, nc).setConstant(-kInf);
    if (has_margin_) uvec_.segment(row, nc) -= config_margin_;
    row += nc;
  }
  if (settings_.mode == FeasibilityMode::NullspacePair && r < m) {
    const int k = m - r;
    const auto N = basis_.nullspace();
    C_.block(row, 0, k, m) = N.transpose();
    C_.block(row + k, 0, k, m) = -N.transpose();
    l_.segment(row, 2 * k).setConstant(-kInf);
    uvec_.segment(row, 2 * k).setZero();
    row += 2 * k;
  }
  nin_ = row;
  if (settings_.mode == FeasibilityMode::Equality) {
    neq_ = m - r;
    Aeq_.topRows(neq_) = basis_.nullspace().transpose();  // b_eq stays the zero set in the constructor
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

Status SafetyFilter::run(const Eigen::Ref<const Eigen::MatrixXd>& J, const Eigen::Ref<const Eigen::VectorXd>& x,
                         const Eigen::Ref<const Eigen::VectorXd>& u_nom, const ConfigurationViews& c,
                         FilterOutput& out, bool reuse_decomposition) noexcept {
  const auto t0 = detail::Clock::now();
  const int m = settings_.task_dim, n = settings_.joint_dim, nb = num_barrier_rows_;
  const int nl = static_cast<int>(settings_.joint_velocity_limit.size());
  const int nc = num_config_rows_;
  const bool sized = detail::output_matches(out, m, n, nb, nl, nc);
  detail::BusyGuard guard(busy_);
  if (!sized || !guard.owned()) {
    // Mis-sized output: nothing can be written safely beyond the scalars. Busy: the running call owns
    // the work memory; this one writes only its own output.
    const Status status = sized ? Status::Busy : Status::InvalidInput;
    detail::set_scalar_failure(out, status, sized ? InputError::None : InputError::OutputSize);
    if (sized) {
      detail::set_fallback(out, status);
      out.h.setConstant(std::numeric_limits<double>::quiet_NaN());
      out.configuration_h.setConstant(std::numeric_limits<double>::quiet_NaN());
    }
    out.total_time_us = detail::elapsed_us(t0);
    return status;
  }
  out.iterations = 0;
  out.solve_time_us = 0.0;
  InputError error = InputError::None;
  Status status = assemble(J, x, u_nom, c, error, reuse_decomposition);
  // One clock read ends the assembly (and the scaling below) and starts the QP's solve time.
  const auto t1 = detail::Clock::now();
  out.decomposition_time_us = std::chrono::duration<double, std::micro>(t1 - t0).count();
  // rank = -1, sigma_min = 0 where J was not decomposed (basis_ then still holds an older J).
  out.rank = decomposed_ ? basis_.rank() : -1;
  // After the QR path the certified bounds (it is taken only where they show σ_r ≥ warning_sigma, so
  // the warning is decided as with the SVD), else the singular values.
  const bool bounds = decomposed_ && basis_.used_qr();  // certified σ_min ≥ warning_sigma then
  out.sigma_exact = !bounds;
  out.sigma_min = !decomposed_ ? 0.0 : bounds ? basis_.sigma_min_lower_bound() : basis_.sigma_min();
  out.sigma_max = !decomposed_ ? 0.0 : bounds ? basis_.sigma_max_upper_bound() : basis_.sigma_max();
  out.sigma_range_min = !decomposed_ ? 0.0 : bounds ? basis_.sigma_min_lower_bound() : detail::sigma_range_min(basis_);
  out.max_abs_qdot = 0.0;
  out.warnings = detail::singularity_warnings(settings_, decomposed_, out.sigma_range_min, nullptr);
  out.h = hval_;
  out.configuration_h = hc_;
  if (status != Status::Solved) {
    detail::set_fallback(out, status, error);
    out.total_time_us = detail::elapsed_us(t0);
    return status;
  }

  scale_problem();
  QpSolveOptions qp_options;  // H = I when H_ holds it (set_identity_hessian); QP timed from t1
  qp_options.hessian_is_identity = identity_n_ == nvar_;
  qp_options.start_time = t1;
  status = solver_.solve(hessian(), g_.head(nvar_), Aeq_.topLeftCorner(neq_, nvar_), beq_.head(neq_),
                         C_.topLeftCorner(nin_, nvar_), l_.head(nin_), uvec_.head(nin_), result_, qp_options);
  out.iterations = result_.iterations;
  out.solve_time_us = result_.solve_time_us;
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

  compute_velocities(J, out);
  // Joint-rate rows in rad/s. The QP holds a row to feasibility_tolerance · ‖row‖, and a row of J†
  // has norm ≈ 1/σ_r, so an inactive row may exceed its limit by up to 1e-10/σ_r rad/s. A row that
  // exceeds it by more than the verification tolerance is exceeded by the optimum of the problem
  // without that row, so the optimum of the full problem has the row active: it is re-solved with
  // those rows as equalities q̇_i = ±q̇_lim,i (at most a few passes; the QP's equalities hold exactly).
  if (nl > 0) {
    const int first = nb;  // joint-rate rows follow the barrier rows
    for (int pass = 0; pass < 3; ++pass) {
      bool changed = false;
      for (int i = 0; i < n; ++i) {
        const double lim = settings_.joint_velocity_limit(i);
        if (!std::isfinite(lim) || std::abs(out.qdot(i)) <= lim + 0.5 * settings_.verification_tolerance * std::max(1.0, lim))
          continue;
        const double side = (out.qdot(i) > 0.0 ? lim : -lim) / velocity_scale_;
        l_(first + i) = uvec_(first + i) = side;
        changed = true;
      }
      if (!changed) break;
      status = solver_.solve(hessian(), g_.head(nvar_), Aeq_.topLeftCorner(neq_, nvar_),
                             beq_.head(neq_), C_.topLeftCorner(nin_, nvar_), l_.head(nin_), uvec_.head(nin_),
                             result_);
      out.iterations += result_.iterations;
      out.solve_time_us += result_.solve_time_us;
      if (!is_success(status)) {
        detail::set_fallback(out, status);
        out.total_time_us = detail::elapsed_us(t0);
        return status;
      }
      compute_velocities(J, out);
    }
  }
  detail::small_matvec(G_, out.u_exec, out.hdot);
  if (nc > 0) ConfigurationBarrierSet::rate(Gc_, out.qdot, out.configuration_hdot);
  // Mode None executes J J† û, which may break the barriers by design: its barrier rows are checked
  // with the optimizer's û; every other mode with what the robot executes.
  const bool none = settings_.mode == FeasibilityMode::None;
  const double request = request_;  // ‖u_nom‖∞ (assemble)
  // Rows with a margin or a slack are checked against their own bound κh − μ + s.
  const bool shifted = relaxed || has_margin_;
  if (shifted) set_bound_offsets(relaxed);
  if (!detail::verify_step(settings_, barriers_, hval_, G_, C_.topLeftCorner(nb, nvar_), none ? out.u : out.u_exec,
                           request, velocity_scale_, out, shifted ? &offset_ : nullptr) ||
      (nc > 0 && !detail::verify_configuration(settings_, configuration_->row_kappa(), hc_, Gc_,
                                               C_.block(nb + nl, 0, nc, nvar_), out.qdot, request,
                                               velocity_scale_, shifted ? &config_offset_ : nullptr))) {
    detail::set_fallback(out, Status::NumericalError);
    out.total_time_us = detail::elapsed_us(t0);
    return Status::NumericalError;
  }
  detail::report_active(result_, nb, nl, out);
  if (nc > 0) detail::report_configuration_active(result_, nb + nl, out);
  out.qp_cost = detail::weighted_cost(settings_.weight, out.u, u_nom, wun_);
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
  if (identity_n_ == nvar_) return;  // H_ holds this identity from an earlier call
  Eigen::Map<Eigen::MatrixXd>(H_.data(), nvar_, nvar_).setIdentity();
  identity_n_ = nvar_;
}

void SafetyFilter::compute_velocities(const Eigen::Ref<const Eigen::MatrixXd>& J, FilterOutput& out) noexcept {
  if (settings_.mode == FeasibilityMode::RangeSpace) {
    // z s first (s a power of two: exact), then u = U_r (z s) and q̇ = V_r Σ_r⁻¹ (z s).
    const double* z = result_.x().data();
    for (int k = 0; k < nvar_; ++k) zs_[k] = z[k] * velocity_scale_;
    const auto zs = zs_.head(nvar_);
    // After the QR path (m ≥ n) the joint map is R⁻¹: at n = 7 (9 x 7, 7 x 7) its zeros below the
    // diagonal are skipped.
    const auto T = joint_map();
    if (!damped_ && basis_.range_to_joint_upper_triangular() && T.rows() == 7)
      detail::matvec_columns<7, true>(T.data(), T.outerStride(), 7, nvar_, zs_.data(), out.qdot.data());
    else
      detail::small_matvec(T, zs, out.qdot);
    if (settings_.joint_velocity_limit.size() > 0) hold_rates_at_limits(T, zs_.data(), settings_.joint_velocity_limit, out.qdot);
    if (implicit_range_) {  // u = U_r z = J X z = J q̇ = u_exec
      detail::small_matvec(J, out.qdot, out.u_exec);
      out.u = out.u_exec;
      return;
    }
    detail::small_matvec(task_map(), zs, out.u);
  } else {
    out.u = result_.x() * velocity_scale_;
    detail::small_matvec(basis_.pinv(), out.u, out.qdot);
    if (settings_.joint_velocity_limit.size() > 0)
      hold_rates_at_limits(basis_.pinv(), out.u.data(), settings_.joint_velocity_limit, out.qdot);
  }
  detail::small_matvec(J, out.qdot, out.u_exec);
}

// The QP's tolerances are absolute (1e-10 per unit-normalised row), so a step whose velocities are
// 1e-8 would be solved to 1 % and one whose velocities are 1e8 beyond double precision. The QP is
// therefore solved in v = u / s: ½ vᵀHv + (g/s)ᵀv, l/s ≤ C v ≤ u/s (the objective is scaled by 1/s²,
// the equalities Nᵀ v = 0 are homogeneous), with s the power of two nearest the larger of ‖u_nom‖∞
// and the task velocity the violated barrier rows demand (|κh| / ‖row‖ where κh < 0). A power of two
// makes the scaling exact in floating point; s = 1 when both are 0.
void SafetyFilter::scale_problem() noexcept {
  const double request = request_;  // ‖u_nom‖∞ (assemble)
  // Task-barrier rows (first) and configuration rows (after the joint-rate rows): their κh does not
  // depend on the task, so a violated configuration row demands |κc| / ‖row‖ like a task row.
  const int first_config = num_barrier_rows_ + static_cast<int>(settings_.joint_velocity_limit.size());
  const double demand = std::max(
      detail::demanded_velocity(C_.topLeftCorner(num_barrier_rows_, nvar_), uvec_.head(num_barrier_rows_),
                                num_barrier_rows_),
      detail::demanded_velocity(C_.block(first_config, 0, num_config_rows_, nvar_),
                                uvec_.segment(first_config, num_config_rows_), num_config_rows_));
  velocity_scale_ = detail::power_of_two_scale(std::max(request, demand));
  if (velocity_scale_ == 1.0) return;
  const double inv = 1.0 / velocity_scale_;  // exact (a power of two)
  double *g = g_.data(), *lo = l_.data(), *hi = uvec_.data();
  for (int i = 0; i < nvar_; ++i) g[i] *= inv;
  for (int i = 0; i < nin_; ++i) {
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
  settings_.joint_velocity_limit = limit;  // same size: no allocation
  return Status::Solved;
}

QpProblem SafetyFilter::build_problem(const Eigen::Ref<const Eigen::MatrixXd>& J,
                                      const Eigen::Ref<const Eigen::VectorXd>& x,
                                      const Eigen::Ref<const Eigen::VectorXd>& u_nom) {
  return build(J, x, u_nom, ConfigurationViews{});
}

QpProblem SafetyFilter::build_problem(const Eigen::Ref<const Eigen::MatrixXd>& J,
                                      const Eigen::Ref<const Eigen::VectorXd>& x,
                                      const Eigen::Ref<const Eigen::VectorXd>& u_nom,
                                      const Eigen::Ref<const Eigen::VectorXd>& q,
                                      const Eigen::Ref<const Eigen::Matrix3Xd>& points,
                                      const Eigen::Ref<const Eigen::MatrixXd>& point_jacobians) {
  return build(J, x, u_nom, ConfigurationViews{&q, &points, &point_jacobians});
}

QpProblem SafetyFilter::build(const Eigen::Ref<const Eigen::MatrixXd>& J, const Eigen::Ref<const Eigen::VectorXd>& x,
                              const Eigen::Ref<const Eigen::VectorXd>& u_nom, const ConfigurationViews& c) {
  detail::BusyGuard guard(busy_);
  if (!guard.owned()) throw std::runtime_error("build_problem: the filter is busy with another call");
  InputError error = InputError::None;
  if (assemble(J, x, u_nom, c, error) != Status::Solved)
    throw std::invalid_argument(std::string(detail::kBuildProblemInputError) + ": " + describe(error));
  return detail::copy_problem(hessian(), g_.head(nvar_), Aeq_.topLeftCorner(neq_, nvar_),
                              beq_.head(neq_), C_.topLeftCorner(nin_, nvar_), l_.head(nin_), uvec_.head(nin_));
}

}  // namespace rangeguard

#pragma once
// Internal helpers shared by SafetyFilter and JointSpaceFilter (not installed).
#include <Eigen/Core>
#include <algorithm>
#include <cmath>
#include <chrono>
#include <vector>

#include "rangeguard/barriers.hpp"
#include "rangeguard/filter_settings.hpp"
#include "rangeguard/qp.hpp"
#include "simd/fixed_shapes.hpp"
#include "simd/kernels.hpp"

namespace rangeguard::detail {

/// Validates the barriers against the settings (size, Δt bound); returns the total row count.
int validate_barriers(const FilterSettings& settings, const std::vector<BarrierPtr>& barriers);

/// Evaluates every barrier at x into h (rows) and G = ∂h/∂x (rows x m). Returns the first failure:
/// BarrierCallbackFailed, BarrierNotFinite, or BarrierMagnitude (|h|, |κh| or a gradient entry above
/// kMaxInputMagnitude); None if all rows are usable. Every barrier is evaluated; rows of a barrier
/// that failed hold NaN in h.
InputError evaluate_barriers(const std::vector<BarrierPtr>& barriers, const Eigen::Ref<const Eigen::VectorXd>& x,
                             Eigen::Ref<Eigen::VectorXd> h, Eigen::Ref<Eigen::MatrixXd> G) noexcept;

/// Sizes every field of an output for m, n and the given barrier rows.
FilterOutput make_output(int m, int n, int barrier_rows, bool has_joint_limits, int configuration_rows = 0);

/// Writes the safe fallback (u = qdot = u_exec = 0, hdot = 0, no active rows), the status and the
/// input error (None unless status is InvalidInput).
void set_fallback(FilterOutput& out, Status status, InputError error = InputError::None) noexcept;

/// Scalars of an output that could not be written beyond them (mis-sized, or Busy).
void set_scalar_failure(FilterOutput& out, Status status, InputError error) noexcept;

/// The failure of a step refused at entry: InvalidInput (OutputSize) for a mis-sized output, of which
/// only the scalars are written, else Busy with the fallback and NaN h, configuration_h (the running
/// call owns the work memory; this one writes only its own output). Writes out.total_time_us.
Status refuse_step(FilterOutput& out, bool sized, std::chrono::steady_clock::time_point t0) noexcept;

/// The entry checks of a filter step, shared by both filters: Solved when the output has its sizes
/// and guard owns the filter's busy flag, else refuse_step's status.
inline Status check_step_entry(FilterOutput& out, bool sized, const BusyGuard& guard,
                               std::chrono::steady_clock::time_point t0) noexcept {
  if (sized && guard.owned()) return Status::Solved;
  return refuse_step(out, sized, t0);
}

/// True if every field of out has the sizes make_output gives for (m, n, barrier rows, limits).
bool output_matches(const FilterOutput& out, int m, int n, int barrier_rows, int limit_rows,
                    int configuration_rows = 0) noexcept;

/// Bounds of the barrier rows −∂h/∂x · v ≤ κ h: l = −∞, u = κ_i h_i (h in barrier order).
void set_barrier_bounds(const std::vector<BarrierPtr>& barriers, const Eigen::Ref<const Eigen::VectorXd>& h,
                        Eigen::Ref<Eigen::VectorXd> l, Eigen::Ref<Eigen::VectorXd> u) noexcept;

/// Active barrier rows, joint-rate rows (which follow them in the QP) and their count, from a result.
void report_active(const QpResult& result, int barrier_rows, int limit_rows, FilterOutput& out) noexcept;
/// Active configuration rows (which start at QP row `first`).
void report_configuration_active(const QpResult& result, int first, FilterOutput& out) noexcept;

/// Post-solve check of the configuration rows with the executed joint velocity q̇:
///   −∂c_i/∂q q̇ ≤ κ_i c_i + τ (1 + |κ_i c_i| + Σ_j |∂c_i/∂q_j q̇_j|) + min(τ, 64 ε) ‖r_i‖₁ request
///                 + max(τ, 10 tol_qp) ‖r_i‖ s
/// with r_i the row in the QP's variable and s the unit the QP was solved in (variable_scale; its
/// tolerance per unit-normalised row is in that unit): the task-barrier rule, in c's units.
bool verify_configuration(const FilterSettings& s, const Eigen::Ref<const Eigen::VectorXd>& kappa,
                          const Eigen::Ref<const Eigen::VectorXd>& c, const Eigen::Ref<const Eigen::MatrixXd>& G,
                          const Eigen::Ref<const Eigen::MatrixXd>& rows, const Eigen::Ref<const Eigen::VectorXd>& qdot,
                          double request, double variable_scale, const Eigen::VectorXd* bound_offset = nullptr) noexcept;

/// Message of build_problem's std::invalid_argument.
inline constexpr const char* kBuildProblemInputError =
    "build_problem: invalid input (J must be task_dim x joint_dim, x and u_nom of size task_dim, all finite, "
    "and every barrier value finite)";

/// Every entry finite and |v| <= kMaxInputMagnitude (the test check_inputs applies to J, x and u_nom).
bool within_input_magnitude(const Eigen::Ref<const Eigen::MatrixXd>& m) noexcept;

/// The largest magnitudes check_inputs found: max |J_ij| (for RangeBasis, which then need not scan J
/// again) and ‖u_nom‖∞ (the request the QP is scaled by).
struct InputMaxima {
  double jacobian = 0.0, nominal = 0.0;
};

/// The first failed check of the inputs (sizes, then finiteness, then magnitude, in the order J, x,
/// u_nom), or None. maxima (optional): written when every check passed.
InputError check_inputs(const FilterSettings& s, const Eigen::Ref<const Eigen::MatrixXd>& J,
                        const Eigen::Ref<const Eigen::VectorXd>& x, const Eigen::Ref<const Eigen::VectorXd>& u_nom,
                        InputMaxima* maxima = nullptr) noexcept;

/// Checks a new joint-velocity limit against the settings (the filter's current limits).
InputError check_joint_limit(const FilterSettings& s, const Eigen::Ref<const Eigen::VectorXd>& limit) noexcept;

/// set_joint_velocity_limit of both filters: Busy unless the busy flag is free; else the limit is
/// checked (check_joint_limit, written to *error when error is not null) and, if valid, copied into
/// s.joint_velocity_limit (same size: no allocation).
Status set_joint_limit(BusyFlag& busy, FilterSettings& s, const Eigen::Ref<const Eigen::VectorXd>& limit,
                       InputError* error) noexcept;

/// Post-solve verification of FilterSettings::verification_tolerance. bound_offset (optional, one entry
/// per row): added to κ_i h_i, i.e. the row's bound is κh − μ + s (margin μ, slack s). barrier_rows: the QP rows of
/// the barriers in the QP's variable (for their norms); u_barrier: the task velocity the barrier rows
/// are checked with (u_exec, or u* in mode None); request: ‖u_nom‖∞, the size of the step's velocities
/// (rounding in the solution is relative to it, also where the solution itself is near zero);
/// variable_scale: the unit the QP was solved in (its tolerance per unit-normalised row is in it);
/// J: the step's Jacobian (u_exec = J q̇, whose rounding a row checked with u_exec is allowed).
/// rate_lower, rate_upper (both or neither): the joint-rate bounds, else ∓s.joint_velocity_limit.
bool verify_step(const FilterSettings& s, const std::vector<BarrierPtr>& barriers,
                 const Eigen::Ref<const Eigen::VectorXd>& h, const Eigen::Ref<const Eigen::MatrixXd>& G,
                 const Eigen::Ref<const Eigen::MatrixXd>& barrier_rows,
                 const Eigen::Ref<const Eigen::VectorXd>& u_barrier, double request, double variable_scale,
                 const Eigen::Ref<const Eigen::MatrixXd>& J, const FilterOutput& out,
                 const Eigen::VectorXd* bound_offset = nullptr, const Eigen::VectorXd* rate_lower = nullptr,
                 const Eigen::VectorXd* rate_upper = nullptr) noexcept;

/// Variables of the least-violation QP of SafetyFilter (task_dim + soft rows), or 0 when the
/// settings' infeasible response is Stop (no recovery memory). src/recovery.cpp.
int relaxation_variables(const SafetyFilterSettings& s, int soft_rows) noexcept;

/// The power of two nearest a positive finite magnitude (1 for 0, negative or non-finite ones): the
/// unit a filter solves its QP in, so that the solver's absolute tolerances become relative. A power
/// of two scales without rounding.
double power_of_two_scale(double magnitude) noexcept;

/// The largest |bound| / ‖row‖ over the rows with a negative upper bound among the first `rows`
/// (barrier rows whose κh < 0: the velocity they demand), 0 if none.
double demanded_velocity(const Eigen::Ref<const Eigen::MatrixXd>& C, const Eigen::Ref<const Eigen::VectorXd>& upper,
                         int rows) noexcept;



/// Σ a_i b_i over a task-space vector of m entries (simd::dot_pairs), at compile-time length for the
/// lengths of simd::VectorLengths.
inline double dot_task(const double* __restrict a, const double* __restrict b, int m) noexcept {
  return simd::dispatch(simd::VectorLengths{}, m, [&](auto len) { return simd::dot_pairs<decltype(len)::value>(a, b, m); });
}

/// y = A x by columns (simd::matvec_columns; y may not alias x), at compile-time row count for the
/// lengths of simd::VectorLengths.
inline void small_matvec(const Eigen::Ref<const Eigen::MatrixXd>& A, const Eigen::Ref<const Eigen::VectorXd>& x,
                         Eigen::Ref<Eigen::VectorXd> y) noexcept {
  const Eigen::Index rows = A.rows(), cols = A.cols(), ld = A.outerStride();
  const double *a = A.data(), *xv = x.data();
  double* out = y.data();
  simd::dispatch(simd::VectorLengths{}, static_cast<int>(rows),
                 [&](auto k) { simd::matvec_columns<decltype(k)::value>(a, ld, rows, cols, xv, out); });
}

/// ½ (u − u_nom)ᵀ W (u − u_nom), W = identity when weight is empty. work has size m.
double weighted_cost(const Eigen::MatrixXd& weight, const Eigen::Ref<const Eigen::VectorXd>& u,
                     const Eigen::Ref<const Eigen::VectorXd>& u_nom, Eigen::Ref<Eigen::VectorXd> work) noexcept;

/// Copies a QP held in (views of) work buffers into an owning QpProblem.
QpProblem copy_problem(const Eigen::Ref<const Eigen::MatrixXd>& H, const Eigen::Ref<const Eigen::VectorXd>& g,
                       const Eigen::Ref<const Eigen::MatrixXd>& A_eq, const Eigen::Ref<const Eigen::VectorXd>& b_eq,
                       const Eigen::Ref<const Eigen::MatrixXd>& C, const Eigen::Ref<const Eigen::VectorXd>& l,
                       const Eigen::Ref<const Eigen::VectorXd>& u);

using Clock = std::chrono::steady_clock;
inline double elapsed_us(Clock::time_point since) noexcept {
  return std::chrono::duration<double, std::micro>(Clock::now() - since).count();
}

}  // namespace rangeguard::detail

#pragma once
/// \file qp.hpp
/// Dense strictly convex QP and the built-in dual active-set solver.
///
/// The one QP form used throughout rangeguard:
///
///     minimize    ½ xᵀ H x + gᵀ x
///     subject to  A_eq x = b_eq
///                 l ≤ C x ≤ u          (entries of l, u may be ∓infinity)
///
/// with H symmetric positive definite. The solver is the dual active-set method of
/// Goldfarb and Idnani (1983): it starts from the unconstrained minimum, adds the most
/// violated constraint side, and keeps the dual iterate feasible, dropping constraints
/// when a full step would make a multiplier negative. Linear dependence among active
/// normals (duplicate rows, an equality written as two inequalities) is handled by the
/// method's partial steps. See docs/qp_solver.md.
///
/// Conventions of QpSolver::solve:
/// - Only the symmetric part (H + Hᵀ)/2 is used (it is what the objective sees).
/// - l_i may be -inf and u_i +inf (a row with both infinite is ignored); l_i = +inf,
///   u_i = -inf, l_i > u_i or NaN give InvalidInput. l_i = u_i makes row i an equality.
/// - An all-zero row of C (or A_eq) is feasible iff l_i ≤ 0 ≤ u_i (b_i = 0), within
///   feasibility_tolerance; otherwise the problem is Infeasible.
/// - Rows of any finite magnitude are scaled to unit norm without overflow or underflow (norms
///   from ~1e-308 to ~1e308); a nonzero row whose norm is below the smallest normal double
///   (~2.2e-308) gives InvalidInput.
/// - An iterate or multiplier that leaves the double range (e.g. H = 1e-300, g = 1e10, where
///   x = −H⁻¹g ≈ −1e310) gives NumericalError, never a non-finite x with Solved.
/// - At Solved every inequality side holds to feasibility_tolerance and every equality row to
///   100 · feasibility_tolerance (both per unit-normalised row) plus rounding, except sides skipped
///   as dependent on nearly parallel active rows, which hold to QpResult::dependent_slack(); an equality that a
///   step lost to cancellation (a far unconstrained minimum, e.g. H = 4e-16, g = −4, row x = 1)
///   gives NumericalError instead.
/// - On every status other than Solved, x, y_eq, z and active are zero and objective is 0.

#include <Eigen/Core>
#include <chrono>
#include <optional>

#include "rangeguard/status.hpp"

namespace rangeguard {

/// Settings of QpSolver. Plain values; validate() throws std::invalid_argument.
struct QpSettings {
  /// Iteration limit (one iteration = one constraint added or dropped). 0 selects
  /// 3 * (n + n_eq + 2 * n_in) + 10 for each problem.
  int max_iterations = 0;
  /// A constraint side counts as violated when it is violated by more than this
  /// (absolute, in the units of the row after scaling the row to unit norm).
  double feasibility_tolerance = 1e-10;
  /// Cholesky pivots below pd_tolerance * max diagonal of H mean "not positive definite".
  double pd_tolerance = 1e-13;
  /// Try the previous solve's active set first (same sizes required, else ignored).
  bool warm_start = false;

  void validate() const;
};

/// A dense QP held by value: what build_problem() functions return.
/// Empty A_eq / C (zero rows) mean no such constraints.
struct QpProblem {
  Eigen::MatrixXd H;     ///< n x n, symmetric positive definite
  Eigen::VectorXd g;     ///< n
  Eigen::MatrixXd A_eq;  ///< n_eq x n
  Eigen::VectorXd b_eq;  ///< n_eq
  Eigen::MatrixXd C;     ///< n_in x n
  Eigen::VectorXd l;     ///< n_in, may hold -infinity
  Eigen::VectorXd u;     ///< n_in, may hold +infinity

  int num_variables() const { return static_cast<int>(g.size()); }
  int num_equalities() const { return static_cast<int>(b_eq.size()); }
  int num_inequalities() const { return static_cast<int>(l.size()); }
};

/// Per-call options of QpSolver::solve. Plain values; the defaults give the plain solve.
struct QpSolveOptions {
  /// The caller states that H is exactly the n × n identity. H's entries are then not read (H must
  /// still be n × n) and the solver takes its factorization-free path: P = L = J = I, x0 = −g, and
  /// active-set updates that keep only J1 (docs/qp_solver.md). Unset, the solver tests H itself:
  /// n compares of the diagonal, and when every diagonal entry is 1 one sum of |off-diagonal entries|
  /// (exact: −0 entries count as 0, a subnormal does not); an H that passes takes the same path, bit
  /// for bit the same result as with the flag.
  bool hessian_is_identity = false;
  /// A steady_clock reading the caller already made, from which QpResult::solve_time_us is measured
  /// (e.g. one read before assembling the QP, so that assembly and solve are timed with one clock
  /// read between them). Empty: solve() reads the clock on entry.
  std::optional<std::chrono::steady_clock::time_point> start_time;
  /// Per inequality row j of C, a factor t_j in (0, 1] on feasibility_tolerance: row j is held to
  /// t_j · tol per unit-normalised row instead of tol (n_in entries, read during the call; nullptr:
  /// t_j = 1 for every row). A caller whose rows are in units of their own (a joint rate through a
  /// near-singular map: a unit-normalised row of norm 1e11 held to 1e-10 is a rate held to 10 rad/s
  /// per unit of the variables) states here how much tighter a row must hold. A factor outside
  /// (0, 1], or NaN, is InvalidInput. t_j · tol is meaningful down to the rounding of the row's
  /// evaluation (about n ε Σ|c_jk x_k| / ‖c_j‖); a factor far below it can end in Infeasible or
  /// NumericalError (tests/cpp/test_qp.cpp draws factors in [1e-4, 1] for rows of norm about 1).
  const double* row_tolerance_factor = nullptr;
};

/// Output of QpSolver::solve. Storage is sized once (by QpSolver::make_result or the
/// sized constructor); accessors return views of the current problem's size.
class QpResult {
 public:
  QpResult() = default;
  QpResult(int max_variables, int max_equalities, int max_inequalities);

  /// Primal solution (n). Zero on failure.
  Eigen::VectorBlock<const Eigen::VectorXd> x() const { return storage.x.head(num_variables); }
  /// Multipliers of A_eq x = b_eq (n_eq), sign convention: H x + g + A_eqᵀ y + Cᵀ z = 0.
  Eigen::VectorBlock<const Eigen::VectorXd> y_eq() const { return storage.y_eq.head(num_equalities); }
  /// Multipliers of l ≤ Cx ≤ u (n_in): z_i > 0 at the upper side, z_i < 0 at the lower side.
  Eigen::VectorBlock<const Eigen::VectorXd> z() const { return storage.z.head(num_inequalities); }
  /// Active side per inequality row (n_in): +1 upper, -1 lower, 0 inactive. A row with
  /// l_i = u_i is always active: +1 if z_i >= 0, else -1.
  Eigen::VectorBlock<const Eigen::VectorXi> active() const { return storage.active.head(num_inequalities); }
  /// Per inequality row (n_in): 0, or, for a side the solver skipped as dependent on the active rows
  /// within rounding (nearly parallel rows; docs/qp_solver.md), the distance (unit-normalised row) it
  /// is held to instead of feasibility_tolerance: at most max(tol + rounding, min(2 · the skip-time
  /// rounding bound, 1e-6 (1 + Σ|c_j x_j|/‖c‖))). Zero on failure.
  Eigen::VectorBlock<const Eigen::VectorXd> dependent_slack() const {
    return storage.dependent_slack.head(num_inequalities);
  }

  Status status = Status::InvalidInput;
  int iterations = 0;          ///< constraints added plus dropped
  int num_active = 0;          ///< active inequality rows at the solution
  double objective = 0.0;      ///< ½ xᵀHx + gᵀx at x
  double solve_time_us = 0.0;  ///< wall time of solve(), microseconds
  int num_variables = 0;
  int num_equalities = 0;
  int num_inequalities = 0;

  /// The storage behind the views above, sized to the solver's maxima (max_variables,
  /// max_equalities, max_inequalities entries). QpSolver::solve writes the first num_* entries of
  /// each and never resizes them (a smaller storage gives InvalidInput). Read the solution through
  /// the views; resizing these vectors is the caller's own business.
  struct Storage {
    Eigen::VectorXd x, y_eq, z, dependent_slack;
    Eigen::VectorXi active;
  } storage;
};

/// Built-in dense QP solver. All work memory is allocated in the constructor;
/// solve() performs no heap allocation, never throws and never prints.
class QpSolver {
 public:
  QpSolver(int max_variables, int max_equalities, int max_inequalities, QpSettings settings = {});

  /// Solves the QP. Sizes: H n x n, g n, A_eq n_eq x n, b_eq n_eq, C n_in x n, l and u n_in,
  /// with n, n_eq, n_in at most the constructor's maxima (else InvalidInput; the result's
  /// sizes are then 0). A_eq / C with zero rows may have any number of columns.
  /// Non-finite H, g, A_eq, b_eq, C, NaN in l/u, or l_i > u_i give InvalidInput.
  /// A result whose storage is smaller than this solver's maxima (e.g. default-constructed)
  /// gives InvalidInput: solve() never allocates; use make_result(). With warm_start, the active set of the last Solved call is
  /// remembered (failures leave it unchanged). `options`: H = I stated by the caller, and the start
  /// of the solve_time_us measurement (QpSolveOptions).
  Status solve(const Eigen::Ref<const Eigen::MatrixXd>& H, const Eigen::Ref<const Eigen::VectorXd>& g,
               const Eigen::Ref<const Eigen::MatrixXd>& A_eq, const Eigen::Ref<const Eigen::VectorXd>& b_eq,
               const Eigen::Ref<const Eigen::MatrixXd>& C, const Eigen::Ref<const Eigen::VectorXd>& l,
               const Eigen::Ref<const Eigen::VectorXd>& u, QpResult& result,
               const QpSolveOptions& options = {}) noexcept;

  /// Same as above for a QpProblem.
  Status solve(const QpProblem& problem, QpResult& result, const QpSolveOptions& options = {}) noexcept;

  /// A result sized for this solver's maxima.
  QpResult make_result() const;

  /// Tells the solver that H ⪰ 2·floor·I (e.g. a Hessian regularized by λ = 2·floor): Cholesky pivots
  /// above floor are then accepted even when they are below pd_tolerance · max diag(H). 0 (default)
  /// = only the relative pd_tolerance test. Negative or non-finite values are treated as 0.
  void set_pivot_floor(double floor) noexcept;
  double pivot_floor() const noexcept { return pivot_floor_; }

  /// Forget the stored active set used by warm start.
  void reset_warm_start() noexcept;

  const QpSettings& settings() const { return settings_; }
  int max_variables() const { return max_n_; }
  int max_equalities() const { return max_eq_; }
  int max_inequalities() const { return max_in_; }

 private:
  // The steps of one solve, in the order solve_impl runs them (each documented in qp.cpp). Each
  // returning a Status returns Solved to go on, or the status the solve ends with. `inline`: they are
  // defined in qp.cpp, the only place that calls them, and the compiler may inline them into
  // solve_impl (in a shared library a non-inline member could be interposed, and is never inlined).
  struct Call;  // one call's arguments, sizes and shared counters (qp.cpp)
  inline Status solve_impl(Call& c, bool hessian_is_identity) noexcept;
  inline Status check_sizes(Call& c) noexcept;
  inline Status check_values(Call& c, bool hessian_is_identity) noexcept;
  inline Status scale_rows(Call& c) noexcept;
  inline Status solve_without_variables(Call& c) noexcept;
  inline Status factorize(Call& c) noexcept;
  inline Status pivoted_cholesky(const Call& c) noexcept;
  inline void invert_factor(int n) noexcept;
  inline void unconstrained_minimum(const Call& c) noexcept;
  inline Status add_equalities(Call& c) noexcept;
  inline Status add_violated_sides(Call& c) noexcept;
  inline Status evaluate_rows(const Call& c, bool cx_current, bool& first_scan) noexcept;
  inline int pick_violated_side(const Call& c, bool use_warm, bool first_scan, int& side) const noexcept;
  inline Status add_side(Call& c, int p, int side) noexcept;
  inline void set_normal(const Call& c, int p, int side) noexcept;
  inline double blocking_step(const Call& c, int& k_drop) const noexcept;
  inline int check_equalities(const Call& c) const noexcept;
  inline bool active_rows_off(const Call& c) const noexcept;
  inline void refine_active(Call& c) noexcept;
  inline void unskip_sides(Call& c) noexcept;
  inline Status certify(Call& c) noexcept;
  inline bool side_holds(Call& c, int j) const noexcept;
  inline Status write_solution(Call& c) noexcept;
  // Adds the constraint whose normal is normal_ and whose d = J^T normal_ is in d_ (QR update; H = I:
  // appends step_/|step_| to J1, with d2 = |step_|^2 as compute_steps returned it).
  void add_to_active(int n, int id, int side, double bound, double multiplier, double d2) noexcept;
  // Removes active entry k (0-based position), restoring R to triangular form.
  void drop_from_active(int n, int k) noexcept;
  // d_ = J^T normal_ (H = I: d1 only), step_ = J2 d2, r_ = R^-1 d1; returns ||d2||^2 and sets dependent.
  double compute_steps(int n, bool& dependent) noexcept;
  // Largest residual of a dependent side (with bound `bound`, dual step in r_) explained by tolerance and rounding.
  double dependent_residual_bound(const Call& c, int p, double bound) const noexcept;

  QpSettings settings_;
  int max_n_ = 0, max_eq_ = 0, max_in_ = 0;
  // Work memory, all sized in the constructor (roles documented in qp.cpp).
  Eigen::MatrixXd L_;            // max_n x max_n: pivoted Cholesky factor, P^T sym(H) P = L L^T (lower)
  Eigen::MatrixXd J_;            // max_n x max_n: J = P L^-T, then J Q after every QR update (H = I: J1 only)
  Eigen::MatrixXd R_;            // max_n x max_n: upper-triangular R with J^T N_active = [R; 0]
  Eigen::VectorXd x_;            // max_n: primal iterate
  Eigen::VectorXd d_;            // max_n: J^T n+ for the constraint being added
  Eigen::VectorXd step_;         // max_n: primal step direction J2 J2^T n+
  Eigen::VectorXd r_;            // max_n: dual step direction R^-1 J1^T n+
  Eigen::VectorXd normal_;       // max_n: unit normal n+ (">=" form) of the constraint being added
  Eigen::VectorXd mult_;         // max_n: multipliers of the active entries (">=" form, >= 0 for inequalities)
  Eigen::VectorXd active_bound_; // max_n: scaled bound b_k of each active entry
  Eigen::VectorXd row_norm_;     // max_eq + max_in: Euclidean norms of the rows of A_eq, then the squared norms of C's rows (scratch)
  Eigen::VectorXd inv_norm_;     // max_eq + max_in: 1 / row_norm_ (0 for all-zero rows)
  Eigen::VectorXd lo_scaled_;    // max_in: l / |c| for inequality rows, -inf for rows never scanned
  Eigen::VectorXd hi_scaled_;    // max_in: u / |c| for inequality rows, +inf for rows never scanned
  Eigen::VectorXd skip_slack_;   // max_in: the rounding bound a side was skipped as dependent with
  Eigen::VectorXd cx_;           // max_in: C x per unit-normalised row (scan)
  Eigen::VectorXi perm_;         // max_n: Cholesky pivot order P (perm_[k] = original index)
  Eigen::VectorXi active_id_;    // max_n: constraint id per active entry (A_eq row i -> i, C row j -> n_eq + j)
  Eigen::VectorXi active_side_;  // max_n: +1 normal = +row (lower side, equalities), -1 normal = -row (upper side)
  Eigen::VectorXi row_kind_;     // max_in: 0 ignored, 1 equality (l = u), 2 inequality
  Eigen::VectorXi row_active_;   // max_in: side of C row j in the active set, 0 inactive, 2 skipped (qp.cpp)
  Eigen::VectorXi warm_row_, warm_side_;  // max_n: active inequality rows and sides of the last Solved solve
  int active_count_ = 0;         // q: number of active entries (equalities first)
  int warm_count_ = 0, warm_n_ = -1, warm_eq_ = -1, warm_in_ = -1;
  double pivot_floor_ = 0.0;
  bool identity_hessian_ = false;  // this solve's H is I (stated or detected): J holds only J1 (qp.cpp)
};

}  // namespace rangeguard

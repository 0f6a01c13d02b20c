// nanobind module rangeguard._core: the C++ API under its C++ names, numpy in and out.
#include <nanobind/eigen/dense.h>
#include <nanobind/nanobind.h>
#include <nanobind/stl/optional.h>
#include <nanobind/stl/shared_ptr.h>
#include <nanobind/stl/string.h>
#include <nanobind/stl/vector.h>

#include <limits>
#include <memory>
#include <optional>
#include <sstream>
#include <stdexcept>
#include <string>
#include <vector>

#include "rangeguard/barriers.hpp"
#include "rangeguard/joint_space_filter.hpp"
#include "rangeguard/qp.hpp"
#include "rangeguard/range_basis.hpp"
#include "rangeguard/safety_filter.hpp"
#include "rangeguard/se3.hpp"
#include "rangeguard/status.hpp"
#include "rangeguard/version.hpp"

namespace nb = nanobind;
using namespace nb::literals;
using Eigen::MatrixXd;
using Eigen::VectorXd;
namespace rg = rangeguard;

namespace {

using OptMat = std::optional<MatrixXd>;
using OptVec = std::optional<VectorXd>;

rg::QpResult solve_qp(const MatrixXd& H, const VectorXd& g, const OptMat& A_eq, const OptVec& b_eq, const OptMat& C,
                      const OptVec& l, const OptVec& u, const std::optional<rg::QpSettings>& settings) {
  const Eigen::Index n = g.size();
  auto shape_error = [](const std::string& msg) { throw nb::value_error(msg.c_str()); };
  if (H.rows() != n || H.cols() != n) shape_error("solve_qp: H must be n x n with n = len(g)");
  if (A_eq.has_value() != b_eq.has_value()) shape_error("solve_qp: give A_eq and b_eq together");
  const MatrixXd Aeq = A_eq.value_or(MatrixXd(0, n));
  const VectorXd beq = b_eq.value_or(VectorXd(0));
  if (Aeq.cols() != n || Aeq.rows() != beq.size()) shape_error("solve_qp: A_eq must be n_eq x n and b_eq of size n_eq");
  if (!C && (l || u)) shape_error("solve_qp: l or u given without C");
  const MatrixXd Cm = C.value_or(MatrixXd(0, n));
  const Eigen::Index k = Cm.rows();
  const VectorXd lo = l.value_or(VectorXd::Constant(k, -std::numeric_limits<double>::infinity()));
  const VectorXd hi = u.value_or(VectorXd::Constant(k, std::numeric_limits<double>::infinity()));
  if (Cm.cols() != n || lo.size() != k || hi.size() != k)
    shape_error("solve_qp: C must be n_in x n and l, u of size n_in");
  rg::QpSolver solver(static_cast<int>(n), static_cast<int>(Aeq.rows()), static_cast<int>(k),
                      settings.value_or(rg::QpSettings{}));
  rg::QpResult result = solver.make_result();
  solver.solve(H, g, Aeq, beq, Cm, lo, hi, result);
  return result;
}

std::vector<rg::BarrierPtr> to_const(const std::vector<std::shared_ptr<rg::Barrier>>& barriers) {
  return {barriers.begin(), barriers.end()};
}

// Wraps a Python callable c(x) -> (value, gradient) as a ConstraintFunction.
rg::ConstraintFunction wrap_constraint(nb::object fn, int task_dim) {
  if (!PyCallable_Check(fn.ptr())) throw nb::type_error("the constraint function must be callable: c(x) -> (value, gradient)");
  return [fn, task_dim](const Eigen::Ref<const VectorXd>& x, rg::GradientRef grad) -> double {
    nb::gil_scoped_acquire gil;
    nb::object res = fn(VectorXd(x));
    nb::tuple tup = nb::cast<nb::tuple>(res);
    if (tup.size() != 2) throw std::runtime_error("constraint function must return (value, gradient)");
    const double value = nb::cast<double>(tup[0]);
    const VectorXd gvec = nb::cast<VectorXd>(tup[1]);
    if (gvec.size() != task_dim) throw std::runtime_error("constraint gradient has the wrong size");
    grad = gvec;
    return value;
  };
}

template <class S>
void set_common(S& s, int task_dim, int joint_dim, const OptMat& weight, const OptVec& joint_velocity_limit,
                double dt, bool allow, const std::optional<rg::RankSettings>& rank,
                const std::optional<rg::QpSettings>& qp) {
  s.task_dim = task_dim;
  s.joint_dim = joint_dim;
  s.weight = weight.value_or(MatrixXd());
  s.joint_velocity_limit = joint_velocity_limit.value_or(VectorXd());
  s.dt = dt;
  s.allow_kappa_above_sample_bound = allow;
  if (rank) s.rank = *rank;
  if (qp) s.qp = *qp;
}

std::string describe_common(const rg::FilterSettings& s) {
  std::ostringstream o;
  o << "task_dim=" << s.task_dim << ", joint_dim=" << s.joint_dim
    << ", weight=" << (s.weight.size() ? "W" : "identity") << ", joint_velocity_limit="
    << (s.joint_velocity_limit.size() ? "set" : "none") << ", dt=" << s.dt
    << ", allow_kappa_above_sample_bound=" << (s.allow_kappa_above_sample_bound ? "True" : "False");
  return o.str();
}

template <class C>
void bind_common_settings(C& cls) {
  using S = typename C::Type;
  cls.def_rw("task_dim", &S::task_dim, "m, rows of J")
      .def_rw("joint_dim", &S::joint_dim, "n, columns of J")
      .def_rw("weight", &S::weight, "task weight W (m x m); empty = identity")
      .def_rw("joint_velocity_limit", &S::joint_velocity_limit, "qdot_lim (n), empty = none")
      .def_rw("dt", &S::dt, "sample time [s]; 0 = unknown. When > 0, kappa <= 1/dt is enforced")
      .def_rw("allow_kappa_above_sample_bound", &S::allow_kappa_above_sample_bound)
      .def_rw("rank", &S::rank)
      .def_rw("qp", &S::qp)
      .def("validate", &S::validate);
}

template <class F>
auto filter_call() {
  return [](F& f, const Eigen::Ref<const MatrixXd>& J, const Eigen::Ref<const VectorXd>& x,
            const Eigen::Ref<const VectorXd>& u_nom) {
    rg::FilterOutput out = f.make_output();
    f.filter(J, x, u_nom, out);
    return out;
  };
}

}  // namespace

void bind_timing(nb::module_& m);  // bindings/timing.cpp

NB_MODULE(_core, m) {
  m.doc() = "rangeguard C++ core: QP solver, range basis, barriers, safety filters, SE(3)";
  m.attr("__version__") = rg::kVersion;
  bind_timing(m);

  nb::enum_<rg::Status>(m, "Status", "Outcome of a solve or filter call (Solved = 0, positive = usable, negative = failure)",
                        nb::is_arithmetic())
      .value("Solved", rg::Status::Solved)
      .value("SolvedRegularized", rg::Status::SolvedRegularized)
      .value("InvalidInput", rg::Status::InvalidInput)
      .value("Infeasible", rg::Status::Infeasible)
      .value("NotPositiveDefinite", rg::Status::NotPositiveDefinite)
      .value("MaxIterations", rg::Status::MaxIterations);
  m.def("status_to_string", [](rg::Status s) { return std::string(rg::to_string(s)); }, "status"_a);
  m.def("is_success", [](rg::Status s) { return rg::is_success(s); }, "status"_a);
  m.def("all_statuses", [] { return std::vector<rg::Status>(rg::kAllStatuses.begin(), rg::kAllStatuses.end()); },
        "Every Status value in C++ declaration order (for consistency checks).");

  nb::enum_<rg::FeasibilityMode>(m, "FeasibilityMode", "How u in range(J) enters the QP", nb::is_arithmetic())
      .value("None_", rg::FeasibilityMode::None, "baseline without feasibility (Python name None_)")
      .value("NullspacePair", rg::FeasibilityMode::NullspacePair)
      .value("Equality", rg::FeasibilityMode::Equality)
      .value("RangeSpace", rg::FeasibilityMode::RangeSpace);
  m.def("feasibility_mode", &rg::feasibility_mode_from_string, "name"_a,
        "FeasibilityMode from 'none', 'nullspace_pair', 'equality' or 'range_space'.");
  m.def("feasibility_mode_name", [](rg::FeasibilityMode mode) { return std::string(rg::to_string(mode)); }, "mode"_a);

  // ---- QP ----
  nb::class_<rg::QpSettings>(m, "QpSettings")
      .def(
          "__init__",
          [](rg::QpSettings* s, int max_iterations, double feasibility_tolerance, double pd_tolerance,
             bool warm_start) {
            new (s) rg::QpSettings{max_iterations, feasibility_tolerance, pd_tolerance, warm_start};
            s->validate();
          },
          "max_iterations"_a = 0, "feasibility_tolerance"_a = 1e-10, "pd_tolerance"_a = 1e-13, "warm_start"_a = false)
      .def_rw("max_iterations", &rg::QpSettings::max_iterations)
      .def_rw("feasibility_tolerance", &rg::QpSettings::feasibility_tolerance)
      .def_rw("pd_tolerance", &rg::QpSettings::pd_tolerance)
      .def_rw("warm_start", &rg::QpSettings::warm_start)
      .def("validate", &rg::QpSettings::validate);

  nb::class_<rg::QpProblem>(m, "QpProblem", "min 1/2 x'Hx + g'x  s.t.  A_eq x = b_eq,  l <= C x <= u")
      .def_rw("H", &rg::QpProblem::H)
      .def_rw("g", &rg::QpProblem::g)
      .def_rw("A_eq", &rg::QpProblem::A_eq)
      .def_rw("b_eq", &rg::QpProblem::b_eq)
      .def_rw("C", &rg::QpProblem::C)
      .def_rw("l", &rg::QpProblem::l)
      .def_rw("u", &rg::QpProblem::u)
      .def_prop_ro("num_variables", &rg::QpProblem::num_variables)
      .def_prop_ro("num_equalities", &rg::QpProblem::num_equalities)
      .def_prop_ro("num_inequalities", &rg::QpProblem::num_inequalities)
      .def("__repr__", [](const rg::QpProblem& p) {
        std::ostringstream s;
        s << "QpProblem(n=" << p.num_variables() << ", n_eq=" << p.num_equalities()
          << ", n_in=" << p.num_inequalities() << ")";
        return s.str();
      });

  nb::class_<rg::QpResult>(m, "QpResult")
      .def_prop_ro("x", [](const rg::QpResult& r) { return VectorXd(r.x()); }, "primal solution (n)")
      .def_prop_ro("y_eq", [](const rg::QpResult& r) { return VectorXd(r.y_eq()); }, "equality multipliers (n_eq)")
      .def_prop_ro("z", [](const rg::QpResult& r) { return VectorXd(r.z()); },
                   "inequality multipliers (n_in): > 0 at upper side, < 0 at lower side")
      .def_prop_ro("active", [](const rg::QpResult& r) { return Eigen::VectorXi(r.active()); },
                   "+1 upper active, -1 lower active, 0 inactive (n_in)")
      .def_ro("status", &rg::QpResult::status)
      .def_ro("iterations", &rg::QpResult::iterations)
      .def_ro("num_active", &rg::QpResult::num_active)
      .def_ro("objective", &rg::QpResult::objective)
      .def_ro("solve_time_us", &rg::QpResult::solve_time_us)
      .def("__repr__", [](const rg::QpResult& r) {
        std::ostringstream s;
        s << "QpResult(status=" << rg::to_string(r.status) << ", iterations=" << r.iterations
          << ", objective=" << r.objective << ", solve_time_us=" << r.solve_time_us << ")";
        return s.str();
      });

  nb::class_<rg::QpSolver>(m, "QpSolver", "Built-in dual active-set solver with preallocated work memory")
      .def(nb::init<int, int, int, rg::QpSettings>(), "max_variables"_a, "max_equalities"_a, "max_inequalities"_a,
           "settings"_a = rg::QpSettings{})
      .def(
          "solve",
          [](rg::QpSolver& s, const rg::QpProblem& p) {
            rg::QpResult r = s.make_result();
            s.solve(p, r);
            return r;
          },
          "problem"_a)
      .def("reset_warm_start", &rg::QpSolver::reset_warm_start)
      .def_prop_ro("settings", &rg::QpSolver::settings);

  m.def("solve_qp", &solve_qp, "H"_a, "g"_a, "A_eq"_a = nb::none(), "b_eq"_a = nb::none(), "C"_a = nb::none(),
        "l"_a = nb::none(), "u"_a = nb::none(), "settings"_a = nb::none(),
        "Solve min 1/2 x'Hx + g'x s.t. A_eq x = b_eq, l <= C x <= u with the built-in solver.\n"
        "Missing l/u rows are -inf/+inf. Shape errors raise ValueError; numerical problems are\n"
        "reported in the returned QpResult.status.");

  // ---- range basis ----
  nb::class_<rg::RankSettings>(m, "RankSettings")
      .def(
          "__init__",
          [](rg::RankSettings* s, double rel, double abs) {
            new (s) rg::RankSettings{rel, abs};
            s->validate();
          },
          "relative_tolerance"_a = 1e-8, "absolute_tolerance"_a = 1e-12)
      .def_rw("relative_tolerance", &rg::RankSettings::relative_tolerance)
      .def_rw("absolute_tolerance", &rg::RankSettings::absolute_tolerance);

  nb::class_<rg::RangeBasis>(m, "RangeBasis", "SVD-based rank, range basis U_r, left nullspace N, pseudoinverse")
      .def(nb::init<int, int, rg::RankSettings>(), "task_dim"_a, "joint_dim"_a, "settings"_a = rg::RankSettings{})
      .def("compute", &rg::RangeBasis::compute, "J"_a)
      .def_prop_ro("rank", &rg::RangeBasis::rank)
      .def_prop_ro("range", [](const rg::RangeBasis& b) { return MatrixXd(b.range()); }, "U_r (m x r)")
      .def_prop_ro("nullspace", [](const rg::RangeBasis& b) { return MatrixXd(b.nullspace()); }, "N = U_0 (m x (m-r))")
      .def_prop_ro("pinv", [](const rg::RangeBasis& b) { return MatrixXd(b.pinv()); }, "J^+ (n x m)")
      .def_prop_ro("singular_values", [](const rg::RangeBasis& b) { return VectorXd(b.singular_values()); })
      .def_prop_ro("sigma_min", &rg::RangeBasis::sigma_min)
      .def_prop_ro("sigma_max", &rg::RangeBasis::sigma_max)
      .def_prop_ro("cond", &rg::RangeBasis::cond)
      .def_prop_ro("sweeps", &rg::RangeBasis::sweeps, "Jacobi sweeps of the last compute()")
      .def("__repr__", [](const rg::RangeBasis& b) {
        std::ostringstream s;
        s << "RangeBasis(task_dim=" << b.task_dim() << ", joint_dim=" << b.joint_dim() << ", rank=" << b.rank()
          << ", sigma_min=" << b.sigma_min() << ")";
        return s.str();
      });

  // ---- barriers ----
  nb::class_<rg::Barrier>(m, "Barrier", "Base of all barriers: rows -dh/dx u <= kappa h")
      .def_prop_ro("kappa", &rg::Barrier::kappa)
      .def_prop_ro("name", &rg::Barrier::name)
      .def_prop_ro("kind", [](const rg::Barrier& b) { return std::string(b.kind()); })
      .def_prop_ro("num_rows", &rg::Barrier::num_rows)
      .def(
          "evaluate",
          [](const rg::Barrier& b, const VectorXd& x) {
            if (x.size() < b.min_task_dim()) throw nb::value_error("x is shorter than the barrier's task block");
            VectorXd h(b.num_rows());
            MatrixXd G = MatrixXd::Zero(b.num_rows(), x.size());
            if (!b.evaluate(x, h, G)) throw nb::value_error("barrier evaluation gave non-finite values");
            return nb::make_tuple(h, G);
          },
          "x"_a, "Returns (h, dh_dx) at x: h has num_rows entries, dh_dx is num_rows x len(x).")
      .def("__repr__", [](const rg::Barrier& b) {
        std::ostringstream s;
        s << b.kind() << "(name='" << b.name() << "', kappa=" << b.kappa() << ")";
        return s.str();
      });

  nb::class_<rg::SphereObstacle, rg::Barrier>(m, "SphereObstacle", "h = |p - c|^2 - radius^2 on p = x[offset:offset+dim]")
      .def(nb::init<VectorXd, double, double, int, std::string>(), "center"_a, "radius"_a, "kappa"_a, "offset"_a = 0,
           "name"_a = "sphere")
      .def_prop_ro("center", &rg::SphereObstacle::center)
      .def_prop_ro("radius", &rg::SphereObstacle::radius)
      .def_prop_ro("offset", &rg::SphereObstacle::offset);
  nb::class_<rg::HalfSpace, rg::Barrier>(m, "HalfSpace", "Virtual wall n'p >= d on p = x[offset:offset+dim] (n normalized)")
      .def(nb::init<VectorXd, double, double, int, std::string>(), "normal"_a, "d"_a, "kappa"_a, "offset"_a = 0,
           "name"_a = "half_space")
      .def_prop_ro("normal", &rg::HalfSpace::normal)
      .def_prop_ro("d", &rg::HalfSpace::d)
      .def_prop_ro("offset", &rg::HalfSpace::offset);
  nb::class_<rg::GeneralInequality, rg::Barrier>(m, "GeneralInequality",
                                                 "c(x) >= 0 from a callable c(x) -> (value, gradient (m,))")
      .def(
          "__init__",
          [](rg::GeneralInequality* self, nb::object fn, int task_dim, double kappa, std::string name) {
            new (self) rg::GeneralInequality(wrap_constraint(fn, task_dim), task_dim, kappa, std::move(name));
          },
          "function"_a, "task_dim"_a, "kappa"_a, "name"_a = "inequality");
  nb::class_<rg::RelaxedEquality, rg::Barrier>(m, "RelaxedEquality",
                                               "|c(x)| <= epsilon from a callable c(x) -> (value, gradient (m,)); 2 rows")
      .def(
          "__init__",
          [](rg::RelaxedEquality* self, nb::object fn, int task_dim, double epsilon, double kappa, std::string name) {
            new (self) rg::RelaxedEquality(wrap_constraint(fn, task_dim), task_dim, epsilon, kappa, std::move(name));
          },
          "function"_a, "task_dim"_a, "epsilon"_a, "kappa"_a, "name"_a = "equality")
      .def_prop_ro("epsilon", &rg::RelaxedEquality::epsilon);

  // ---- filters ----
  nb::class_<rg::FilterSettings> common(m, "FilterSettings");
  bind_common_settings(common);

  nb::class_<rg::SafetyFilterSettings, rg::FilterSettings> sfs(m, "SafetyFilterSettings");
  sfs.def(
         "__init__",
         [](rg::SafetyFilterSettings* s, int task_dim, int joint_dim, rg::FeasibilityMode mode, const OptMat& weight,
            const OptVec& qlim, double dt, bool allow, const std::optional<rg::RankSettings>& rank,
            const std::optional<rg::QpSettings>& qp) {
           new (s) rg::SafetyFilterSettings();
           set_common(*s, task_dim, joint_dim, weight, qlim, dt, allow, rank, qp);
           s->mode = mode;
         },
         "task_dim"_a, "joint_dim"_a, "mode"_a = rg::FeasibilityMode::RangeSpace, "weight"_a = nb::none(),
         "joint_velocity_limit"_a = nb::none(), "dt"_a = 0.0, "allow_kappa_above_sample_bound"_a = false,
         "rank"_a = nb::none(), "qp"_a = nb::none())
      .def_rw("mode", &rg::SafetyFilterSettings::mode)
      .def("__repr__", [](const rg::SafetyFilterSettings& s) {
        return "SafetyFilterSettings(" + describe_common(s) + ", mode=" + rg::to_string(s.mode) + ")";
      });

  nb::class_<rg::JointSpaceFilterSettings, rg::FilterSettings> jfs(m, "JointSpaceFilterSettings");
  jfs.def(
         "__init__",
         [](rg::JointSpaceFilterSettings* s, int task_dim, int joint_dim, double regularization, const OptMat& weight,
            const OptVec& qlim, double dt, bool allow, const std::optional<rg::RankSettings>& rank,
            const std::optional<rg::QpSettings>& qp) {
           new (s) rg::JointSpaceFilterSettings();
           set_common(*s, task_dim, joint_dim, weight, qlim, dt, allow, rank, qp);
           s->regularization = regularization;
         },
         "task_dim"_a, "joint_dim"_a, "regularization"_a = 0.0, "weight"_a = nb::none(),
         "joint_velocity_limit"_a = nb::none(), "dt"_a = 0.0, "allow_kappa_above_sample_bound"_a = false,
         "rank"_a = nb::none(), "qp"_a = nb::none())
      .def_rw("regularization", &rg::JointSpaceFilterSettings::regularization)
      .def("__repr__", [](const rg::JointSpaceFilterSettings& s) {
        return "JointSpaceFilterSettings(" + describe_common(s) + ", regularization=" +
               std::to_string(s.regularization) + ")";
      });

  nb::class_<rg::FilterOutput>(m, "FilterOutput")
      .def_ro("u", &rg::FilterOutput::u, "u* (m); the optimizer's u_hat in mode None_")
      .def_ro("qdot", &rg::FilterOutput::qdot, "J^+ u* (n); zero on failure")
      .def_ro("u_exec", &rg::FilterOutput::u_exec, "J qdot (m): executed task velocity")
      .def_ro("h", &rg::FilterOutput::h, "barrier values per barrier row")
      .def_ro("hdot", &rg::FilterOutput::hdot, "dh/dx u_exec per barrier row")
      .def_ro("barrier_active", &rg::FilterOutput::barrier_active)
      .def_ro("joint_limit_active", &rg::FilterOutput::joint_limit_active)
      .def_ro("status", &rg::FilterOutput::status)
      .def_ro("rank", &rg::FilterOutput::rank)
      .def_ro("iterations", &rg::FilterOutput::iterations)
      .def_ro("num_active", &rg::FilterOutput::num_active)
      .def_ro("qp_cost", &rg::FilterOutput::qp_cost, "1/2 |u* - u_nom|_W^2")
      .def_ro("sigma_min", &rg::FilterOutput::sigma_min)
      .def_ro("decomposition_time_us", &rg::FilterOutput::decomposition_time_us)
      .def_ro("solve_time_us", &rg::FilterOutput::solve_time_us)
      .def_ro("total_time_us", &rg::FilterOutput::total_time_us)
      .def("__repr__", [](const rg::FilterOutput& o) {
        std::ostringstream s;
        s << "FilterOutput(status=" << rg::to_string(o.status) << ", rank=" << o.rank << ", iterations=" << o.iterations
          << ", qp_cost=" << o.qp_cost << ", total_time_us=" << o.total_time_us << ")";
        return s.str();
      });

  nb::class_<rg::SafetyFilter>(m, "SafetyFilter", "Task-space CBF-QP safety filter with motion feasibility")
      .def(
          "__init__",
          [](rg::SafetyFilter* f, const rg::SafetyFilterSettings& s,
             const std::vector<std::shared_ptr<rg::Barrier>>& barriers) {
            new (f) rg::SafetyFilter(s, to_const(barriers));
          },
          "settings"_a, "barriers"_a = std::vector<std::shared_ptr<rg::Barrier>>{}, nb::keep_alive<1, 3>())
      .def("filter", filter_call<rg::SafetyFilter>(), "J"_a, "x"_a, "u_nom"_a,
           "One filter step: J (m x n), x (m), u_nom (m) -> FilterOutput")
      .def("build_problem", &rg::SafetyFilter::build_problem, "J"_a, "x"_a, "u_nom"_a,
           "The QP of this step (variable u, or z for RangeSpace) without solving it")
      .def_prop_ro("settings", &rg::SafetyFilter::settings)
      .def_prop_ro("num_barrier_rows", &rg::SafetyFilter::num_barrier_rows)
      .def_prop_ro("range_basis", &rg::SafetyFilter::range_basis, nb::rv_policy::reference_internal)
      .def("__repr__", [](const rg::SafetyFilter& f) {
        return "SafetyFilter(mode=" + std::string(rg::to_string(f.settings().mode)) + ", task_dim=" +
               std::to_string(f.settings().task_dim) + ", joint_dim=" + std::to_string(f.settings().joint_dim) +
               ", barriers=" + std::to_string(f.barriers().size()) + ")";
      });

  nb::class_<rg::JointSpaceFilter>(m, "JointSpaceFilter", "Joint-space reformulation (paper eq. 37)")
      .def(
          "__init__",
          [](rg::JointSpaceFilter* f, const rg::JointSpaceFilterSettings& s,
             const std::vector<std::shared_ptr<rg::Barrier>>& barriers) {
            new (f) rg::JointSpaceFilter(s, to_const(barriers));
          },
          "settings"_a, "barriers"_a = std::vector<std::shared_ptr<rg::Barrier>>{}, nb::keep_alive<1, 3>())
      .def("filter", filter_call<rg::JointSpaceFilter>(), "J"_a, "x"_a, "u_nom"_a)
      .def("build_problem", &rg::JointSpaceFilter::build_problem, "J"_a, "x"_a, "u_nom"_a)
      .def_prop_ro("settings", &rg::JointSpaceFilter::settings)
      .def_prop_ro("num_barrier_rows", &rg::JointSpaceFilter::num_barrier_rows)
      .def("__repr__", [](const rg::JointSpaceFilter& f) {
        return "JointSpaceFilter(task_dim=" + std::to_string(f.settings().task_dim) + ", joint_dim=" +
               std::to_string(f.settings().joint_dim) + ", barriers=" + std::to_string(f.barriers().size()) + ")";
      });

  // ---- SE(3) ----
  nb::module_ se3 = m.def_submodule("se3", "SO(3)/SE(3) exp, log, Jacobians; twists ordered (v, omega)");
  namespace s3 = rg::se3;
  se3.def("hat", &s3::hat, "w"_a);
  se3.def("vee", &s3::vee, "W"_a);
  se3.def("exp_so3", &s3::exp_so3, "phi"_a);
  se3.def("log_so3", &s3::log_so3, "R"_a);
  se3.def("left_jacobian_so3", &s3::left_jacobian_so3, "phi"_a);
  se3.def("left_jacobian_inverse_so3", &s3::left_jacobian_inverse_so3, "phi"_a);
  se3.def("right_jacobian_so3", &s3::right_jacobian_so3, "phi"_a);
  se3.def("right_jacobian_inverse_so3", &s3::right_jacobian_inverse_so3, "phi"_a);
  se3.def("exp_se3", &s3::exp_se3, "xi"_a);
  se3.def("log_se3", &s3::log_se3, "T"_a);
  se3.def("left_jacobian_se3", &s3::left_jacobian_se3, "xi"_a);
  se3.def("left_jacobian_inverse_se3", &s3::left_jacobian_inverse_se3, "xi"_a);
  se3.def("right_jacobian_se3", &s3::right_jacobian_se3, "xi"_a);
  se3.def("right_jacobian_inverse_se3", &s3::right_jacobian_inverse_se3, "xi"_a);
  se3.def("dexp_inv", &s3::dexp_inv, "xi"_a);
  se3.def("log_rate_from_body_twist", &s3::log_rate_from_body_twist, "x"_a,
          "Matrix M(x) with d/dt log(T) = M(x) V_body for x = log(T) (paper eq. 42: dexp^-1_{-x})");
  se3.def("adjoint", &s3::adjoint, "T"_a);
}

// nanobind module rangeguard._core: the C++ API under its C++ names, numpy in and out.
// Properties whose getter returns an Eigen value (a copy) pass nb::rv_policy::move: with
// def_prop_ro's default, reference_internal, nanobind 2.4's Eigen caster returned a view of the
// destroyed temporary (tests/python/test_robot_bindings.py, test_array_properties_own_their_values).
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
#include <type_traits>
#include <utility>
#include <vector>

#include "rangeguard/barriers.hpp"
#include "rangeguard/joint_space_filter.hpp"
#include "rangeguard/qp.hpp"
#include "rangeguard/range_basis.hpp"
#include "rangeguard/safety_filter.hpp"
#include "rangeguard/se3.hpp"
#include "rangeguard/status.hpp"
#include "rangeguard/version.hpp"

#include "callback_errors.hpp"
#include "properties.hpp"

namespace nb = nanobind;
using namespace nb::literals;
using Eigen::MatrixXd;
using Eigen::VectorXd;
namespace rg = rangeguard;
using rangeguard_bindings::copy_of;
using rangeguard_bindings::run_with_callbacks;
using rangeguard_bindings::keep_error;
using rangeguard_bindings::t_slot;
using rangeguard_bindings::CallbackFailed;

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

// The functor held by the std::function of a callback barrier. fn is visited by the barrier's
// tp_traverse and dropped by its tp_clear, so reference cycles through the callable (a module-level
// function refers to the module's globals, which refer to the barrier) are collected.
struct PyConstraint {
  mutable nb::object fn;
  int task_dim;

  double operator()(const Eigen::Ref<const VectorXd>& x, rg::GradientRef grad) const {
    nb::gil_scoped_acquire gil;
    if (!fn.is_valid()) {
      keep_error(PyExc_RuntimeError, "the constraint function was released by the garbage collector");
      throw CallbackFailed();
    }
    const std::string shape = "the constraint function must return (value: float, gradient: array of shape (" +
                              std::to_string(task_dim) + ",))";
    try {
      nb::object res = fn(VectorXd(x));
      if (!nb::isinstance<nb::tuple>(res) || nb::len(res) != 2) {
        keep_error(PyExc_TypeError, shape + ", got " + nb::cast<std::string>(nb::repr(res)));
        throw CallbackFailed();
      }
      nb::tuple tup = nb::borrow<nb::tuple>(res);
      double value = 0.0;
      VectorXd gvec;
      bool grad_ok = nb::try_cast(tup[1], gvec);
      if (!grad_ok && PySequence_Check(tup[1].ptr())) {  // a list or tuple gradient: through numpy
        nb::object arr = nb::module_::import_("numpy").attr("asarray")(tup[1], "dtype"_a = "float64");
        grad_ok = nb::try_cast(arr, gvec);
      }
      if (!nb::try_cast(tup[0], value) || !grad_ok) {
        keep_error(PyExc_TypeError, shape + "; the value or the gradient could not be converted");
        throw CallbackFailed();
      }
      if (gvec.size() != task_dim || grad.size() != task_dim) {
        keep_error(PyExc_ValueError, shape + ", got a gradient of " + std::to_string(gvec.size()) + " entries");
        throw CallbackFailed();
      }
      grad = gvec;
      return value;
    } catch (nb::python_error& e) {  // any BaseException raised by the callable
      if (t_slot && !t_slot->error) t_slot->error.emplace(std::move(e));
      throw CallbackFailed();
    } catch (nb::builtin_exception& e) {
      keep_error(PyExc_TypeError, std::string("constraint function: ") + e.what());
      throw CallbackFailed();
    } catch (nb::cast_error&) {
      keep_error(PyExc_TypeError, shape);
      throw CallbackFailed();
    }
  }
};

rg::ConstraintFunction wrap_constraint(nb::object fn, int task_dim) {
  if (!PyCallable_Check(fn.ptr())) throw nb::type_error("the constraint function must be callable: c(x) -> (value, gradient)");
  return PyConstraint{std::move(fn), task_dim};
}

template <class B>
const PyConstraint* py_constraint(PyObject* self) {
  if (!nb::inst_ready(self)) return nullptr;
  return nb::inst_ptr<B>(self)->function().template target<PyConstraint>();
}

template <class B>
int callback_traverse(PyObject* self, visitproc visit, void* arg) {
  Py_VISIT(Py_TYPE(self));
  if (const PyConstraint* c = py_constraint<B>(self)) Py_VISIT(c->fn.ptr());
  return 0;
}

template <class B>
int callback_clear(PyObject* self) {
  if (const PyConstraint* c = py_constraint<B>(self)) c->fn.reset();
  return 0;
}

template <class B>
PyType_Slot* callback_slots() {
  static PyType_Slot slots[] = {{Py_tp_traverse, (void*)callback_traverse<B>},
                                {Py_tp_clear, (void*)callback_clear<B>},
                                {0, nullptr}};
  return slots;
}

// Filters own one Python reference per barrier (the shared_ptr deleter); traversing them lets the
// garbage collector see cycles that run through a filter.
template <class F>
int filter_traverse(PyObject* self, visitproc visit, void* arg) {
  Py_VISIT(Py_TYPE(self));
  if (!nb::inst_ready(self)) return 0;
  for (const rg::BarrierPtr& b : nb::inst_ptr<F>(self)->barriers()) {
    nb::handle h = nb::find(b.get());
    if (h.is_valid()) Py_VISIT(h.ptr());
  }
  return 0;
}

template <class F>
PyType_Slot* filter_slots() {
  static PyType_Slot slots[] = {{Py_tp_traverse, (void*)filter_traverse<F>}, {0, nullptr}};
  return slots;
}

template <class S>
void set_common(S& s, int task_dim, int joint_dim, const OptMat& weight, const OptVec& joint_velocity_limit,
                double dt, bool allow, const std::optional<rg::RankSettings>& rank,
                const std::optional<rg::QpSettings>& qp, double verification_tolerance) {
  s.verification_tolerance = verification_tolerance;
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
    << ", allow_kappa_above_sample_bound=" << (s.allow_kappa_above_sample_bound ? "True" : "False")
    << ", verification_tolerance=" << s.verification_tolerance;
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
      .def_rw("verification_tolerance", &S::verification_tolerance,
              "post-solve check tolerance of a positive status (rows' own units; see safety_filter.hpp)")
      .def_rw("rank", &S::rank)
      .def_rw("qp", &S::qp)
      .def("validate", &S::validate);
}

template <class F>
auto filter_call() {
  return [](F& f, const Eigen::Ref<const MatrixXd>& J, const Eigen::Ref<const VectorXd>& x,
            const Eigen::Ref<const VectorXd>& u_nom) {
    rg::FilterOutput out = f.make_output();
    run_with_callbacks(true, [&] { f.filter(J, x, u_nom, out); });
    return out;
  };
}

template <class F>
auto build_problem_call() {
  return [](F& f, const Eigen::Ref<const MatrixXd>& J, const Eigen::Ref<const VectorXd>& x,
            const Eigen::Ref<const VectorXd>& u_nom) {
    return run_with_callbacks(false, [&] { return f.build_problem(J, x, u_nom); });
  };
}

template <class F>
auto set_limit_call() {
  return [](F& f, const Eigen::Ref<const VectorXd>& limit) {
    rg::InputError error = rg::InputError::None;
    const rg::Status status = f.set_joint_velocity_limit(limit, &error);
    if (status == rg::Status::Busy)
      throw std::runtime_error("set_joint_velocity_limit: the filter is busy with a filter() call in another thread");
    if (status != rg::Status::Solved) {
      std::string msg = std::string("set_joint_velocity_limit: ") + rg::describe(error) + " (" + rg::to_string(error) + ")";
      if (error == rg::InputError::JointLimitSize)
        msg += ": got " + std::to_string(limit.size()) + ", need " + std::to_string(f.settings().joint_dim);
      throw nb::value_error(msg.c_str());
    }
  };
}

template <class S>
S settings_copy(const S& s) {
  return s;
}

const char* kSettingsDoc =
    "A copy of the settings the filter was built with (current joint_velocity_limit included). "
    "Changing the copy does not change the filter: use set_joint_velocity_limit() online, or build a new filter.";

// log(X) (se3.log_so3, se3.log_se3) for an X that valid(X, kRotationTolerance) accepts (a rotation, a
// rigid transform: what the C++ function assumes), else ValueError(message).
template <class Matrix, class Valid, class Log>
auto checked_log(Valid valid, Log log, const char* message) {
  return [valid, log, message](const Matrix& X) {
    if (!valid(X, rg::se3::kRotationTolerance)) throw nb::value_error(message);
    return log(X);
  };
}

}  // namespace

void bind_robot(nb::module_& m);          // bindings/robot_bindings.cpp
void bind_command_check(nb::module_& m);  // bindings/command_check_bindings.cpp

NB_MODULE(_core, m) {
  m.doc() = "rangeguard C++ core: QP solver, range basis, barriers, safety filters, SE(3)";
  m.attr("__version__") = rg::kVersion;
  bind_robot(m);
  bind_command_check(m);

  auto status_enum =
      nb::enum_<rg::Status>(m, "Status",
                            "Outcome of a solve or filter call (Solved = 0, positive = usable, negative = failure).\n"
                            "Test success with is_success(status) or out.ok; bool(status) raises TypeError.",
                            nb::is_arithmetic())
          .value("Solved", rg::Status::Solved)
          .value("SolvedRegularized", rg::Status::SolvedRegularized)
          .value("Relaxed", rg::Status::Relaxed)
          .value("InvalidInput", rg::Status::InvalidInput)
          .value("Infeasible", rg::Status::Infeasible)
          .value("NotPositiveDefinite", rg::Status::NotPositiveDefinite)
          .value("MaxIterations", rg::Status::MaxIterations)
          .value("Busy", rg::Status::Busy)
          .value("NumericalError", rg::Status::NumericalError);
  // Solved is 0, so `if out.status:` would read backwards. Make the idiom impossible.
  status_enum.attr("__bool__") = nb::cpp_function(
      [](nb::handle) -> bool {
        throw nb::type_error(
            "the truth value of a Status is ambiguous (Solved is 0); use rangeguard.is_success(status) or out.ok");
      },
      nb::is_method());
  m.def("status_to_string", [](rg::Status s) { return std::string(rg::to_string(s)); }, "status"_a);
  m.def("is_success", [](rg::Status s) { return rg::is_success(s); }, "status"_a);
  m.def("all_statuses", [] { return std::vector<rg::Status>(rg::kAllStatuses.begin(), rg::kAllStatuses.end()); },
        "Every Status value in C++ declaration order (for consistency checks).");

  nb::enum_<rg::InputError>(m, "InputError", "Why a step was InvalidInput: which input and which check (``None_`` = no error)",
                            nb::is_arithmetic())
      .value("None_", rg::InputError::None, "no input error (Python name ``None_``)")
      .value("OutputSize", rg::InputError::OutputSize)
      .value("JacobianShape", rg::InputError::JacobianShape)
      .value("JacobianNotFinite", rg::InputError::JacobianNotFinite)
      .value("JacobianMagnitude", rg::InputError::JacobianMagnitude)
      .value("StateSize", rg::InputError::StateSize)
      .value("StateNotFinite", rg::InputError::StateNotFinite)
      .value("StateMagnitude", rg::InputError::StateMagnitude)
      .value("NominalSize", rg::InputError::NominalSize)
      .value("NominalNotFinite", rg::InputError::NominalNotFinite)
      .value("NominalMagnitude", rg::InputError::NominalMagnitude)
      .value("BarrierNotFinite", rg::InputError::BarrierNotFinite)
      .value("BarrierMagnitude", rg::InputError::BarrierMagnitude)
      .value("BarrierCallbackFailed", rg::InputError::BarrierCallbackFailed)
      .value("JointLimitSize", rg::InputError::JointLimitSize)
      .value("JointLimitInvalid", rg::InputError::JointLimitInvalid)
      .value("JointLimitsNotConfigured", rg::InputError::JointLimitsNotConfigured)
      .value("ConfigurationSize", rg::InputError::ConfigurationSize)
      .value("ConfigurationMissing", rg::InputError::ConfigurationMissing)
      .value("BarrierMarginSize", rg::InputError::BarrierMarginSize)
      .value("BarrierMarginInvalid", rg::InputError::BarrierMarginInvalid);
  m.def("input_error_to_string", [](rg::InputError e) { return std::string(rg::to_string(e)); }, "error"_a);
  m.def("describe_input_error", [](rg::InputError e) { return std::string(rg::describe(e)); }, "error"_a,
        "One-sentence description of an input error (what was wrong, what is allowed).");
  m.def("all_input_errors",
        [] { return std::vector<rg::InputError>(rg::kAllInputErrors.begin(), rg::kAllInputErrors.end()); },
        "Every InputError value in C++ declaration order (for consistency checks).");
  m.attr("MAX_INPUT_MAGNITUDE") = rg::kMaxInputMagnitude;

  nb::enum_<rg::FeasibilityMode>(m, "FeasibilityMode", "How u in range(J) enters the QP", nb::is_arithmetic())
      .value("None_", rg::FeasibilityMode::None, "baseline without feasibility (Python name None_)")
      .value("NullspacePair", rg::FeasibilityMode::NullspacePair)
      .value("Equality", rg::FeasibilityMode::Equality)
      .value("RangeSpace", rg::FeasibilityMode::RangeSpace);
  m.def("feasibility_mode", &rg::feasibility_mode_from_string, "name"_a,
        "FeasibilityMode from 'none', 'nullspace_pair', 'equality' or 'range_space'.");
  m.def("feasibility_mode_name", [](rg::FeasibilityMode mode) { return std::string(rg::to_string(mode)); }, "mode"_a);
  nb::enum_<rg::InfeasibleResponse>(m, "InfeasibleResponse",
                                    "What SafetyFilter does when its QP admits no point (docs/recovery.md)",
                                    nb::is_arithmetic())
      .value("Stop", rg::InfeasibleResponse::Stop, "Status.Infeasible with the zero fallback (default)")
      .value("LeastViolation", rg::InfeasibleResponse::LeastViolation,
             "barrier rows relaxed by the least weighted slack (Status.Relaxed), joint-rate rows hard");
  m.def("infeasible_response", &rg::infeasible_response_from_string, "name"_a,
        "InfeasibleResponse from 'stop' or 'least_violation'.");
  m.def("infeasible_response_name",
        [](rg::InfeasibleResponse r) { return std::string(rg::to_string(r)); }, "response"_a);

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
      .def_prop_ro("x", [](const rg::QpResult& r) { return VectorXd(r.x()); }, nb::rv_policy::move, "primal solution (n)")
      .def_prop_ro("y_eq", [](const rg::QpResult& r) { return VectorXd(r.y_eq()); }, nb::rv_policy::move, "equality multipliers (n_eq)")
      .def_prop_ro("z", [](const rg::QpResult& r) { return VectorXd(r.z()); }, nb::rv_policy::move,
                   "inequality multipliers (n_in): > 0 at upper side, < 0 at lower side")
      .def_prop_ro("active", [](const rg::QpResult& r) { return Eigen::VectorXi(r.active()); }, nb::rv_policy::move,
                   "+1 upper active, -1 lower active, 0 inactive (n_in)")
      .def_prop_ro("dependent_slack", [](const rg::QpResult& r) { return VectorXd(r.dependent_slack()); }, nb::rv_policy::move,
                   "per inequality row (n_in): 0, or the distance a side skipped as dependent on nearly parallel "
                   "active rows is held to instead of feasibility_tolerance")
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
      .def_prop_ro("settings", &rg::QpSolver::settings, nb::rv_policy::copy,
                   "a copy of the QpSettings the solver was built with (changing it does not change the solver)");

  m.def("solve_qp", &solve_qp, "H"_a, "g"_a, "A_eq"_a = nb::none(), "b_eq"_a = nb::none(), "C"_a = nb::none(),
        "l"_a = nb::none(), "u"_a = nb::none(), "settings"_a = nb::none(),
        "Solve min 1/2 x'Hx + g'x s.t. A_eq x = b_eq, l <= C x <= u with the built-in solver.\n"
        "Missing l/u rows are -inf/+inf. Shape errors raise ValueError; numerical problems are\n"
        "reported in the returned QpResult.status.");

  // ---- range basis ----
  nb::enum_<rg::Decomposition>(m, "Decomposition", "How RangeBasis decomposes J (docs/range_basis.md)")
      .value("Svd", rg::Decomposition::Svd, "one-sided Jacobi SVD at every call")
      .value("Qr", rg::Decomposition::Qr, "Householder QR when it certifies full rank, the SVD otherwise (default)");
  m.def("decomposition", &rg::decomposition_from_string, "name"_a, "Decomposition from 'svd' or 'qr'.");

  nb::class_<rg::RankSettings>(m, "RankSettings")
      .def(
          "__init__",
          [](rg::RankSettings* s, double rel, double abs, bool warm_start, rg::Decomposition decomposition,
             double qr_sigma_floor) {
            new (s) rg::RankSettings{rel, abs, warm_start, decomposition, qr_sigma_floor};
            s->validate();
          },
          "relative_tolerance"_a = 1e-8, "absolute_tolerance"_a = 1e-12, "warm_start"_a = true,
          "decomposition"_a = rg::Decomposition::Qr, "qr_sigma_floor"_a = 0.0)
      .def_rw("relative_tolerance", &rg::RankSettings::relative_tolerance)
      .def_rw("absolute_tolerance", &rg::RankSettings::absolute_tolerance)
      .def_rw("warm_start", &rg::RankSettings::warm_start)
      .def_rw("decomposition", &rg::RankSettings::decomposition)
      .def_rw("qr_sigma_floor", &rg::RankSettings::qr_sigma_floor,
              "Qr only: the QR path also needs sigma_min >= this certified (SafetyFilter raises it to its "
              "warning_sigma and damping_region)");

  nb::class_<rg::RangeBasis>(m, "RangeBasis", "Rank, range basis U_r, left nullspace N, pseudoinverse (SVD, or QR where certified)")
      .def(nb::init<int, int, rg::RankSettings>(), "task_dim"_a, "joint_dim"_a, "settings"_a = rg::RankSettings{})
      .def("compute", &rg::RangeBasis::compute, "J"_a)
      .def_prop_ro("rank", &rg::RangeBasis::rank)
      .def_prop_ro("range", [](const rg::RangeBasis& b) { return MatrixXd(b.range()); }, nb::rv_policy::move, "U_r (m x r)")
      .def_prop_ro("nullspace", [](const rg::RangeBasis& b) { return MatrixXd(b.nullspace()); }, nb::rv_policy::move, "N = U_0 (m x (m-r))")
      .def_prop_ro("pinv", [](const rg::RangeBasis& b) { return MatrixXd(b.pinv()); }, nb::rv_policy::move, "J^+ (n x m)")
      .def_prop_ro("singular_values", [](const rg::RangeBasis& b) { return VectorXd(b.singular_values()); }, nb::rv_policy::move)
      .def_prop_ro("sigma_min", &rg::RangeBasis::sigma_min)
      .def_prop_ro("sigma_max", &rg::RangeBasis::sigma_max)
      .def_prop_ro("cond", &rg::RangeBasis::cond)
      .def_prop_ro("sweeps", &rg::RangeBasis::sweeps, "Jacobi sweeps of the last compute()")
      .def_prop_ro("used_qr", &rg::RangeBasis::used_qr, "whether the last compute() took the QR path")
      .def_prop_ro("range_to_joint_upper_triangular", &rg::RangeBasis::range_to_joint_upper_triangular,
                   "whether range_to_joint is upper triangular (R^-1, after the QR path with m >= n)")
      .def_prop_ro("sigma_min_lower_bound", &rg::RangeBasis::sigma_min_lower_bound)
      .def_prop_ro("sigma_max_upper_bound", &rg::RangeBasis::sigma_max_upper_bound)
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
            if (b.required_task_dim() > 0 && x.size() != b.required_task_dim())
              throw nb::value_error(("x must have exactly task_dim = " + std::to_string(b.required_task_dim()) +
                                     " entries for this barrier, got " + std::to_string(x.size()))
                                        .c_str());
            VectorXd h(b.num_rows());
            MatrixXd G = MatrixXd::Zero(b.num_rows(), x.size());
            const rg::InputError e = run_with_callbacks(false, [&] { return b.evaluate_checked(x, h, G); });
            if (e != rg::InputError::None)
              throw nb::value_error((std::string("barrier evaluation failed: ") + rg::describe(e)).c_str());
            return nb::make_tuple(h, G);
          },
          "x"_a, "Returns (h, dh_dx) at x: h has num_rows entries, dh_dx is num_rows x len(x).")
      .def("__repr__", [](const rg::Barrier& b) {
        std::ostringstream s;
        s << b.kind() << "(name='" << b.name() << "', kappa=" << b.kappa() << ")";
        return s.str();
      });

  nb::class_<rg::SphereObstacle, rg::Barrier>(m, "SphereObstacle", "``h = |p - c|^2 - radius^2`` on ``p = x[offset:offset+dim]``")
      .def(nb::init<VectorXd, double, double, int, std::string>(), "center"_a, "radius"_a, "kappa"_a, "offset"_a = 0,
           "name"_a = "sphere")
      .def_prop_ro("center", [](const rg::SphereObstacle& b) { return VectorXd(b.center()); }, nb::rv_policy::move)
      .def_prop_ro("radius", &rg::SphereObstacle::radius)
      .def_prop_ro("offset", [](const rg::SphereObstacle& b) { return b.offset(); });
  nb::class_<rg::HalfSpace, rg::Barrier>(m, "HalfSpace", "Virtual wall n'p >= d on p = x[offset:offset+dim] (n normalized)")
      .def(nb::init<VectorXd, double, double, int, std::string>(), "normal"_a, "d"_a, "kappa"_a, "offset"_a = 0,
           "name"_a = "half_space")
      .def_prop_ro("normal", [](const rg::HalfSpace& b) { return VectorXd(b.normal()); }, nb::rv_policy::move,
                   "unit normal (a copy)")
      .def_prop_ro("d", &rg::HalfSpace::d)
      .def_prop_ro("offset", [](const rg::HalfSpace& b) { return b.offset(); });
  nb::class_<rg::GeneralInequality, rg::Barrier>(m, "GeneralInequality",
                                                 "c(x) >= 0 from a callable c(x) -> (value, gradient (m,)).\n"
                                                 "task_dim must equal the filter's task_dim. An exception raised by the\n"
                                                 "callable fails the step (BarrierCallbackFailed) and is re-raised when\n"
                                                 "filter() returns.",
                                                 nb::type_slots(callback_slots<rg::GeneralInequality>()))
      .def(
          "__init__",
          [](rg::GeneralInequality* self, nb::object fn, int task_dim, double kappa, std::string name) {
            new (self) rg::GeneralInequality(wrap_constraint(fn, task_dim), task_dim, kappa, std::move(name));
          },
          "function"_a, "task_dim"_a, "kappa"_a, "name"_a = "inequality")
      .def_prop_ro("task_dim", &rg::GeneralInequality::task_dim);
  nb::class_<rg::RelaxedEquality, rg::Barrier>(m, "RelaxedEquality",
                                               "``|c(x)| <= epsilon`` from a callable c(x) -> (value, gradient (m,)); 2 rows.\n"
                                               "Same task_dim and exception rules as GeneralInequality.",
                                               nb::type_slots(callback_slots<rg::RelaxedEquality>()))
      .def(
          "__init__",
          [](rg::RelaxedEquality* self, nb::object fn, int task_dim, double epsilon, double kappa, std::string name) {
            new (self) rg::RelaxedEquality(wrap_constraint(fn, task_dim), task_dim, epsilon, kappa, std::move(name));
          },
          "function"_a, "task_dim"_a, "epsilon"_a, "kappa"_a, "name"_a = "equality")
      .def_prop_ro("epsilon", &rg::RelaxedEquality::epsilon)
      .def_prop_ro("task_dim", &rg::RelaxedEquality::task_dim);

  // ---- filters ----
  nb::class_<rg::FilterSettings> common(m, "FilterSettings");
  bind_common_settings(common);

  nb::class_<rg::SingularitySettings>(m, "SingularitySettings",
                                      "Singularity robustness and per-step warnings (docs/singularity.md)")
      .def(
          "__init__",
          [](rg::SingularitySettings* g, double damping, double damping_region, double warning_sigma,
             const OptVec& warning_joint_rate) {
            new (g) rg::SingularitySettings();
            g->damping = damping;
            g->damping_region = damping_region;
            g->warning_sigma = warning_sigma;
            g->warning_joint_rate = warning_joint_rate.value_or(VectorXd());
          },
          "damping"_a = 0.0, "damping_region"_a = 0.0, "warning_sigma"_a = rg::SingularitySettings{}.warning_sigma,
          "warning_joint_rate"_a = nb::none())
      .def_rw("damping", &rg::SingularitySettings::damping,
              "lambda >= 0 (J's units): damped execution, min ``1/2 |u_exec - u_nom|_W^2 + 1/2 lambda^2 |qdot|^2`` with "
              "u_exec certified; 0 = off (the paper's QP); > 0 needs mode range_space")
      .def_rw("damping_region", &rg::SingularitySettings::damping_region,
              "epsilon >= 0: 0 = damping in every direction; > 0 = lambda_i^2 = lambda^2 (1 - (sigma_i/epsilon)^2) "
              "where sigma_i < epsilon, undamped elsewhere")
      .def_rw("warning_sigma", &rg::SingularitySettings::warning_sigma,
              "FilterWarning.NearSingular when sigma_range_min < this (0 = never)")
      .def_rw("warning_joint_rate", &rg::SingularitySettings::warning_joint_rate,
              "FilterWarning.JointRateExtreme when some ``|qdot_i|`` exceeds this (n, > 0, inf = none); empty = the "
              "joint velocity limits")
      .def("__repr__", [](const rg::SingularitySettings& g) {
        std::ostringstream o;
        o << "SingularitySettings(damping=" << g.damping << ", damping_region=" << g.damping_region
          << ", warning_sigma=" << g.warning_sigma
          << ", warning_joint_rate=" << (g.warning_joint_rate.size() ? "set" : "limits") << ")";
        return o.str();
      });

  nb::enum_<rg::FilterWarning>(m, "FilterWarning",
                               "Bits of FilterOutput.warnings (beside the status; the step is still certified)",
                               nb::is_arithmetic())
      .value("NearSingular", rg::FilterWarning::NearSingular, "sigma_range_min < singularity.warning_sigma")
      .value("JointRateExtreme", rg::FilterWarning::JointRateExtreme,
             "some ``|qdot_i| > singularity.warning_joint_rate_i``");

  nb::class_<rg::SafetyFilterSettings, rg::FilterSettings> sfs(m, "SafetyFilterSettings");
  sfs.def(
         "__init__",
         [](rg::SafetyFilterSettings* s, int task_dim, int joint_dim, rg::FeasibilityMode mode, const OptMat& weight,
            const OptVec& qlim, double dt, bool allow, const std::optional<rg::RankSettings>& rank,
            const std::optional<rg::QpSettings>& qp, double verification_tolerance, rg::InfeasibleResponse infeasible,
            const OptVec& relaxation_weight, const std::optional<rg::SingularitySettings>& singularity) {
           new (s) rg::SafetyFilterSettings();
           set_common(*s, task_dim, joint_dim, weight, qlim, dt, allow, rank, qp, verification_tolerance);
           s->mode = mode;
           s->infeasible = infeasible;
           s->relaxation_weight = relaxation_weight.value_or(VectorXd());
           if (singularity) s->singularity = *singularity;
         },
         "task_dim"_a, "joint_dim"_a, "mode"_a = rg::FeasibilityMode::RangeSpace, "weight"_a = nb::none(),
         "joint_velocity_limit"_a = nb::none(), "dt"_a = 0.0, "allow_kappa_above_sample_bound"_a = false,
         "rank"_a = nb::none(), "qp"_a = nb::none(), "verification_tolerance"_a = 1e-9,
         "infeasible"_a = rg::InfeasibleResponse::Stop, "relaxation_weight"_a = nb::none(),
         "singularity"_a = nb::none())
      .def_rw("mode", &rg::SafetyFilterSettings::mode)
      .def_rw("infeasible", &rg::SafetyFilterSettings::infeasible,
              "response to an infeasible QP: InfeasibleResponse.Stop (default) or LeastViolation")
      .def_rw("relaxation_weight", &rg::SafetyFilterSettings::relaxation_weight,
              "LeastViolation: slack weight per barrier row (task rows, then configuration rows); empty = 1")
      .def_rw("singularity", &rg::SafetyFilterSettings::singularity,
              "SingularitySettings: damping (default 0 = off) and the warning levels")
      .def("validate", &rg::SafetyFilterSettings::validate)
      .def("__repr__", [](const rg::SafetyFilterSettings& s) {
        std::ostringstream o;
        o << "SafetyFilterSettings(" << describe_common(s) << ", mode=" << rg::to_string(s.mode)
          << ", infeasible=" << rg::to_string(s.infeasible) << ", singularity.damping=" << s.singularity.damping
          << ")";
        return o.str();
      });

  nb::class_<rg::JointSpaceFilterSettings, rg::FilterSettings> jfs(m, "JointSpaceFilterSettings");
  jfs.def(
         "__init__",
         [](rg::JointSpaceFilterSettings* s, int task_dim, int joint_dim, double regularization, const OptMat& weight,
            const OptVec& qlim, double dt, bool allow, const std::optional<rg::RankSettings>& rank,
            const std::optional<rg::QpSettings>& qp, double verification_tolerance) {
           new (s) rg::JointSpaceFilterSettings();
           set_common(*s, task_dim, joint_dim, weight, qlim, dt, allow, rank, qp, verification_tolerance);
           s->regularization = regularization;
         },
         "task_dim"_a, "joint_dim"_a, "regularization"_a = 0.0, "weight"_a = nb::none(),
         "joint_velocity_limit"_a = nb::none(), "dt"_a = 0.0, "allow_kappa_above_sample_bound"_a = false,
         "rank"_a = nb::none(), "qp"_a = nb::none(), "verification_tolerance"_a = 1e-9)
      .def_rw("regularization", &rg::JointSpaceFilterSettings::regularization)
      .def("__repr__", [](const rg::JointSpaceFilterSettings& s) {
        return "JointSpaceFilterSettings(" + describe_common(s) + ", regularization=" +
               std::to_string(s.regularization) + ")";
      });

  nb::class_<rg::FilterOutput>(m, "FilterOutput")
      .def_prop_ro("u", copy_of(&rg::FilterOutput::u), nb::rv_policy::move, "u* (m); the optimizer's u_hat in mode ``None_``")
      .def_prop_ro("qdot", copy_of(&rg::FilterOutput::qdot), nb::rv_policy::move, "J^+ u* (n); zero on failure")
      .def_prop_ro("u_exec", copy_of(&rg::FilterOutput::u_exec), nb::rv_policy::move, "J qdot (m): executed task velocity")
      .def_prop_ro("h", copy_of(&rg::FilterOutput::h), nb::rv_policy::move, "barrier values per barrier row")
      .def_prop_ro("hdot", copy_of(&rg::FilterOutput::hdot), nb::rv_policy::move, "dh/dx u_exec per barrier row")
      .def_prop_ro("barrier_active", copy_of(&rg::FilterOutput::barrier_active), nb::rv_policy::move)
      .def_prop_ro("joint_limit_active", copy_of(&rg::FilterOutput::joint_limit_active), nb::rv_policy::move)
      .def_prop_ro("configuration_h", copy_of(&rg::FilterOutput::configuration_h), nb::rv_policy::move,
              "configuration-barrier values c(q) per row (0 rows without configuration barriers)")
      .def_prop_ro("configuration_hdot", copy_of(&rg::FilterOutput::configuration_hdot), nb::rv_policy::move, "dc/dq qdot per configuration row")
      .def_prop_ro("configuration_active", copy_of(&rg::FilterOutput::configuration_active), nb::rv_policy::move)
      .def_prop_ro("slack", copy_of(&rg::FilterOutput::slack), nb::rv_policy::move,
              "slack s >= 0 per task-barrier row (nonzero only on Status.Relaxed; the row is relaxed where s > 0)")
      .def_prop_ro("configuration_slack", copy_of(&rg::FilterOutput::configuration_slack), nb::rv_policy::move, "slack per configuration row")
      .def_prop_ro("hdot_certified", copy_of(&rg::FilterOutput::hdot_certified), nb::rv_policy::move,
              "the rate certified per task-barrier row: hdot >= -(kappa h - margin + slack)")
      .def_prop_ro("configuration_hdot_certified", copy_of(&rg::FilterOutput::configuration_hdot_certified), nb::rv_policy::move,
              "the rate certified per configuration row")
      .def_ro("status", &rg::FilterOutput::status)
      .def_ro("input_error", &rg::FilterOutput::input_error,
              "why the step was InvalidInput (which input, which check); ``InputError.None_`` otherwise")
      .def_prop_ro("ok", [](const rg::FilterOutput& o) { return rg::is_success(o.status); },
                   "True for Solved and every usable (positive) status: is_success(status)")
      .def_prop_ro(
          "reason",
          [](const rg::FilterOutput& o) {
            std::string r = rg::to_string(o.status);
            if (o.status == rg::Status::InvalidInput)
              r += std::string(": ") + rg::to_string(o.input_error) + " (" + rg::describe(o.input_error) + ")";
            return r;
          },
          "readable status, with the input error of an InvalidInput step, e.g. "
          "'invalid_input: jacobian_shape (J must be task_dim x joint_dim (is it transposed?))'")
      .def_ro("rank", &rg::FilterOutput::rank)
      .def_ro("sigma_exact", &rg::FilterOutput::sigma_exact)
      .def_ro("iterations", &rg::FilterOutput::iterations)
      .def_ro("num_active", &rg::FilterOutput::num_active)
      .def_ro("qp_cost", &rg::FilterOutput::qp_cost, "``1/2 |u* - u_nom|_W^2``")
      .def_ro("sigma_min", &rg::FilterOutput::sigma_min,
              "smallest singular value of J; where sigma_exact is false (a QR step of the default Decomposition.Qr) "
              "the certified lower bound ``1/|R^-1|_F``, within ``sqrt(min(m, n))`` of it")
      .def_ro("sigma_max", &rg::FilterOutput::sigma_max,
              "largest singular value of J (SafetyFilter); where sigma_exact is false the upper bound ``|J|_F``")
      .def_ro("sigma_range_min", &rg::FilterOutput::sigma_range_min,
              "smallest singular value counted in the rank: ``|J^+| = 1/sigma_range_min`` (SafetyFilter); where "
              "sigma_exact is false, = sigma_min")
      .def_ro("max_abs_qdot", &rg::FilterOutput::max_abs_qdot, "``max_i |qdot_i|`` of the command (SafetyFilter)")
      .def_ro("warnings", &rg::FilterOutput::warnings,
              "FilterWarning bits, e.g. out.warnings & FilterWarning.NearSingular (SafetyFilter)")
      .def_prop_ro(
          "warning_names",
          [](const rg::FilterOutput& o) {
            std::vector<std::string> names;
            for (auto w : {rg::FilterWarning::NearSingular, rg::FilterWarning::JointRateExtreme})
              if (rg::has_warning(o.warnings, w)) names.emplace_back(rg::to_string(w));
            return names;
          },
          "the set FilterWarning bits by name ('near_singular', 'joint_rate_extreme')")
      .def_ro("decomposition_time_us", &rg::FilterOutput::decomposition_time_us)
      .def_ro("solve_time_us", &rg::FilterOutput::solve_time_us)
      .def_ro("total_time_us", &rg::FilterOutput::total_time_us)
      .def("__repr__", [](const rg::FilterOutput& o) {
        std::ostringstream s;
        s << "FilterOutput(status=" << rg::to_string(o.status);
        if (o.status == rg::Status::InvalidInput) s << ", input_error=" << rg::to_string(o.input_error);
        s << ", rank=" << o.rank << ", iterations=" << o.iterations
          << ", qp_cost=" << o.qp_cost << ", total_time_us=" << o.total_time_us << ")";
        return s.str();
      });

  nb::class_<rg::SafetyFilter>(m, "SafetyFilter",
                                "Task-space CBF-QP safety filter with motion feasibility.\n"
                                "One call at a time per filter: a concurrent or re-entrant call returns Status.Busy.",
                                nb::type_slots(filter_slots<rg::SafetyFilter>()))
      .def(
          "__init__",
          [](rg::SafetyFilter* f, const rg::SafetyFilterSettings& s,
             const std::vector<std::shared_ptr<rg::Barrier>>& barriers,
             const std::shared_ptr<rg::ConfigurationBarrierSet>& configuration) {
            new (f) rg::SafetyFilter(s, to_const(barriers), configuration);
          },
          "settings"_a, "barriers"_a = std::vector<std::shared_ptr<rg::Barrier>>{}, "configuration"_a = nb::none(),
          "barriers act on the task vector x; configuration (a ConfigurationBarrierSet with n_active = joint_dim,\n"
          "or None) on the joint positions: such a filter is called with filter(J, x, u_nom, q, points,\n"
          "point_jacobians).")
      .def("filter", filter_call<rg::SafetyFilter>(), "J"_a, "x"_a, "u_nom"_a,
           "One filter step: J (m x n), x (m), u_nom (m) -> FilterOutput. Releases the GIL; an exception\n"
           "raised by a barrier callback fails the step and is re-raised here.")
      .def(
          "filter",
          [](rg::SafetyFilter& f, const Eigen::Ref<const MatrixXd>& J, const Eigen::Ref<const VectorXd>& x,
             const Eigen::Ref<const VectorXd>& u_nom, const Eigen::Ref<const VectorXd>& q,
             const Eigen::Ref<const Eigen::Matrix3Xd>& points, const Eigen::Ref<const MatrixXd>& point_jacobians) {
            rg::FilterOutput out = f.make_output();
            run_with_callbacks(true, [&] { f.filter(J, x, u_nom, q, points, point_jacobians, out); });
            return out;
          },
          "J"_a, "x"_a, "u_nom"_a, "q"_a, "points"_a, "point_jacobians"_a,
          "The step with the configuration barriers: q (n) active joint positions, points (3, P) world link\n"
          "points (m), point_jacobians (3P, n) their linear Jacobians over the active joints (LinkPoints.evaluate\n"
          "gives both). out.configuration_h / configuration_hdot / configuration_active report every row.")
      .def("build_problem", build_problem_call<rg::SafetyFilter>(), "J"_a, "x"_a, "u_nom"_a,
           "The QP of this step (variable u, or z for RangeSpace) without solving it")
      .def(
          "build_problem",
          [](rg::SafetyFilter& f, const Eigen::Ref<const MatrixXd>& J, const Eigen::Ref<const VectorXd>& x,
             const Eigen::Ref<const VectorXd>& u_nom, const Eigen::Ref<const VectorXd>& q,
             const Eigen::Ref<const Eigen::Matrix3Xd>& points, const Eigen::Ref<const MatrixXd>& point_jacobians) {
            return run_with_callbacks(false, [&] { return f.build_problem(J, x, u_nom, q, points, point_jacobians); });
          },
          "J"_a, "x"_a, "u_nom"_a, "q"_a, "points"_a, "point_jacobians"_a,
          "The QP of this step with the configuration barriers' rows, without solving it")
      .def_prop_ro("num_configuration_rows", &rg::SafetyFilter::num_configuration_rows)
      .def_prop_ro("configuration",
                   [](const rg::SafetyFilter& f) {
                     return std::const_pointer_cast<rg::ConfigurationBarrierSet>(f.configuration());
                   },
                   "the ConfigurationBarrierSet (None without configuration barriers)")
      .def("set_joint_velocity_limit", set_limit_call<rg::SafetyFilter>(), "limit"_a,
           "Online change of the joint velocity limits (n entries > 0, inf = unlimited), effective from the next\n"
           "filter() call; no allocation. ValueError for a wrong size, an entry <= 0 or NaN, or a filter built\n"
           "without limits (build it with limits, e.g. inf, to change them online).")
      .def(
          "set_joint_velocity_bounds",
          [](rg::SafetyFilter& f, const Eigen::Ref<const VectorXd>& lower, const Eigen::Ref<const VectorXd>& upper) {
            rg::InputError error = rg::InputError::None;
            const rg::Status status = f.set_joint_velocity_bounds(lower, upper, &error);
            if (status == rg::Status::Busy)
              throw std::runtime_error("set_joint_velocity_bounds: the filter is busy with a filter() call in another thread");
            if (status != rg::Status::Solved) {
              const std::string what = error == rg::InputError::JointLimitInvalid
                                           ? "every joint needs -limit <= lower <= upper <= limit, without NaN"
                                           : rg::describe(error);
              std::string msg = "set_joint_velocity_bounds: " + what + " (" + rg::to_string(error) + ")";
              if (error == rg::InputError::JointLimitSize)
                msg += ": got " + std::to_string(lower.size()) + " and " + std::to_string(upper.size()) + ", need " +
                       std::to_string(f.settings().joint_dim);
              throw nb::value_error(msg.c_str());
            }
          },
          "lower"_a, "upper"_a,
          "Online joint-velocity bounds lower <= qdot <= upper (n entries each) within the limits\n"
          "(-limit <= lower <= upper <= limit; the box need not contain 0), effective from the next filter() call\n"
          "until the next set_joint_velocity_bounds() or set_joint_velocity_limit() (which resets them to\n"
          "-limit, +limit). A box that no qdot = J^+ u reaches is Infeasible. ValueError for a wrong size, NaN,\n"
          "lower > upper, a bound outside the limits, or a filter built without limits.")
      .def_prop_ro("joint_velocity_lower", [](const rg::SafetyFilter& f) { return VectorXd(f.joint_velocity_lower()); },
                   "The joint-velocity lower bounds in use (a copy; -limit unless set_joint_velocity_bounds).")
      .def_prop_ro("joint_velocity_upper", [](const rg::SafetyFilter& f) { return VectorXd(f.joint_velocity_upper()); },
                   "The joint-velocity upper bounds in use (a copy; +limit unless set_joint_velocity_bounds).")
      .def(
          "build_relaxation_problem",
          [](rg::SafetyFilter& f, const Eigen::Ref<const MatrixXd>& J, const Eigen::Ref<const VectorXd>& x,
             const Eigen::Ref<const VectorXd>& u_nom) {
            return run_with_callbacks(false, [&] { return f.build_relaxation_problem(J, x, u_nom); });
          },
          "J"_a, "x"_a, "u_nom"_a,
          "LeastViolation filters: the least-violation stage of this step, in (v, slack) (docs/recovery.md)")
      .def(
          "set_barrier_margin",
          [](rg::SafetyFilter& f, const Eigen::Ref<const VectorXd>& task_margin, const OptVec& configuration_margin) {
            rg::InputError error = rg::InputError::None;
            const VectorXd cm = configuration_margin.value_or(VectorXd::Zero(f.num_configuration_rows()));
            const rg::Status status = f.set_barrier_margin(task_margin, cm, &error);
            if (status == rg::Status::Busy)
              throw std::runtime_error("set_barrier_margin: the filter is busy with a filter() call in another thread");
            if (status != rg::Status::Solved)
              throw nb::value_error((std::string("set_barrier_margin: ") + rg::describe(error) + " (" +
                                     rg::to_string(error) + ")")
                                        .c_str());
          },
          "task_margin"_a, "configuration_margin"_a = nb::none(),
          "Per-row margins mu >= 0 (h/s): rows become -dh/dx u <= kappa h - mu (docs/sampled_data.md)")
      .def_prop_ro("barrier_margin", [](const rg::SafetyFilter& f) { return VectorXd(f.barrier_margin()); },
                   nb::rv_policy::move, "the task-row margins in use (a copy; change them with set_barrier_margin)")
      .def_prop_ro("settings", [](const rg::SafetyFilter& f) { return settings_copy(f.settings()); }, kSettingsDoc)
      .def_prop_ro("num_barrier_rows", &rg::SafetyFilter::num_barrier_rows)
      .def_prop_ro("range_basis", &rg::SafetyFilter::range_basis, nb::rv_policy::copy,
                   "a copy of the RangeBasis of the last step (computing with it does not change the filter)")
      .def("__repr__", [](const rg::SafetyFilter& f) {
        return "SafetyFilter(mode=" + std::string(rg::to_string(f.settings().mode)) + ", task_dim=" +
               std::to_string(f.settings().task_dim) + ", joint_dim=" + std::to_string(f.settings().joint_dim) +
               ", barriers=" + std::to_string(f.barriers().size()) + ")";
      });

  nb::class_<rg::JointSpaceFilter>(m, "JointSpaceFilter", "Joint-space reformulation (paper eq. 37)",
                                    nb::type_slots(filter_slots<rg::JointSpaceFilter>()))
      .def(
          "__init__",
          [](rg::JointSpaceFilter* f, const rg::JointSpaceFilterSettings& s,
             const std::vector<std::shared_ptr<rg::Barrier>>& barriers) {
            new (f) rg::JointSpaceFilter(s, to_const(barriers));
          },
          "settings"_a, "barriers"_a = std::vector<std::shared_ptr<rg::Barrier>>{})
      .def("filter", filter_call<rg::JointSpaceFilter>(), "J"_a, "x"_a, "u_nom"_a)
      .def("build_problem", build_problem_call<rg::JointSpaceFilter>(), "J"_a, "x"_a, "u_nom"_a)
      .def("set_joint_velocity_limit", set_limit_call<rg::JointSpaceFilter>(), "limit"_a,
           "Online change of the joint velocity limits; same rules as SafetyFilter.set_joint_velocity_limit.")
      .def_prop_ro("settings", [](const rg::JointSpaceFilter& f) { return settings_copy(f.settings()); },
                   kSettingsDoc)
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
  se3.def("is_rotation", &s3::is_rotation, "R"_a, "tolerance"_a = s3::kRotationTolerance,
          "True if R is finite, ``|R'R - I| <= tolerance`` entrywise and ``|det R - 1| <= tolerance``.");
  se3.def("is_rigid_transform", &s3::is_rigid_transform, "T"_a, "tolerance"_a = s3::kRotationTolerance);
  se3.def("log_so3",
          checked_log<Eigen::Matrix3d>(&s3::is_rotation, &s3::log_so3,
                                       "log_so3: R is not a rotation matrix (need R'R = I and det R = 1 within 1e-6, "
                                       "finite entries)"),
          "R"_a, "Rotation vector phi with exp_so3(phi) = R, ``|phi|`` in [0, pi]. ValueError if R is not a rotation.");
  se3.def("left_jacobian_so3", &s3::left_jacobian_so3, "phi"_a);
  se3.def("left_jacobian_inverse_so3", &s3::left_jacobian_inverse_so3, "phi"_a);
  se3.def("right_jacobian_so3", &s3::right_jacobian_so3, "phi"_a);
  se3.def("right_jacobian_inverse_so3", &s3::right_jacobian_inverse_so3, "phi"_a);
  se3.def("exp_se3", &s3::exp_se3, "xi"_a);
  se3.def("log_se3",
          checked_log<Eigen::Matrix4d>(&s3::is_rigid_transform, &s3::log_se3,
                                       "log_se3: T is not a rigid transform (need a rotation block, finite "
                                       "translation, bottom row [0, 0, 0, 1])"),
          "T"_a, "xi = (rho, phi) with exp_se3(xi) = T. ValueError if T is not a rigid transform.");
  se3.def("left_jacobian_se3", &s3::left_jacobian_se3, "xi"_a);
  se3.def("left_jacobian_inverse_se3", &s3::left_jacobian_inverse_se3, "xi"_a);
  se3.def("right_jacobian_se3", &s3::right_jacobian_se3, "xi"_a);
  se3.def("right_jacobian_inverse_se3", &s3::right_jacobian_inverse_se3, "xi"_a);
  se3.def("dexp_inv", &s3::dexp_inv, "xi"_a);
  se3.def("log_rate_from_body_twist", &s3::log_rate_from_body_twist, "x"_a,
          "Matrix M(x) with d/dt log(T) = M(x) V_body for x = log(T) (paper eq. 42: dexp^-1_{-x})");
  se3.def("adjoint", &s3::adjoint, "T"_a);

}

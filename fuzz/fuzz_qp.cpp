// libFuzzer harness: QpSolver::solve (the built-in dense dual active-set solver) on arbitrary
// bytes: H (often symmetric positive definite, sometimes arbitrary), g, A_eq, b_eq, C, l, u with
// special values, repeated and zero rows. Contract: Solved means a finite x satisfying every
// row to the solver's tolerance; every other status means x = 0. See fuzz/README.md.
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <iostream>

#include "fuzz_input.hpp"
#include "rangeguard/qp.hpp"

using namespace rangeguard;
using rangeguard_fuzz::FuzzInput;


extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  FuzzInput in(data, size);
  const int n = in.integer(0, 9), neq = in.integer(0, 3), nin = in.integer(0, 12);
  QpSettings settings;
  settings.warm_start = in.flag();
  if (in.flag()) settings.max_iterations = in.integer(0, 20);
  QpSolver solver(9, 3, 12, settings);
  QpResult result = solver.make_result();
  const int problems = in.integer(1, 3);
  for (int p = 0; p < problems; ++p) {
    Eigen::MatrixXd H;
    if (in.flag()) {
      H = in.matrix(n, n);
    } else {
      const Eigen::MatrixXd A = in.matrix(n, n, in.flag());
      H = A * A.transpose() + in.integer(0, 3) * Eigen::MatrixXd::Identity(n, n);
    }
    const Eigen::VectorXd g = in.vector(n, in.flag());
    const Eigen::MatrixXd Aeq = in.matrix(neq, n, in.flag());
    const Eigen::VectorXd beq = in.vector(neq, in.flag());
    const Eigen::MatrixXd C = in.matrix(nin, n, in.flag());
    Eigen::VectorXd l = in.vector(nin, in.flag()), u = in.vector(nin, in.flag());
    for (int i = 0; i < nin; ++i) {
      switch (in.integer(0, 3)) {
        case 0: l(i) = -std::numeric_limits<double>::infinity(); break;
        case 1: u(i) = std::numeric_limits<double>::infinity(); break;
        case 2: if (l(i) > u(i)) std::swap(l(i), u(i)); break;
        default: break;
      }
    }
    const Status st = solver.solve(H, g, Aeq, beq, C, l, u, result);
    RG_FUZZ_CHECK(st == result.status, "returned status differs from result.status");
    if (st != Status::Solved) {
      RG_FUZZ_CHECK(result.x().isZero(0.0), "failure without x = 0");
      continue;
    }
    const Eigen::VectorXd x = result.x();
    auto dump = [&] {
      Eigen::IOFormat f(Eigen::FullPrecision, 0, ", ", ";\n", "[", "]");
      std::cerr << "H =\n" << H.format(f) << "\ng = " << g.transpose().format(f) << "\nA_eq =\n" << Aeq.format(f)
                << "\nb_eq = " << beq.transpose().format(f) << "\nC =\n" << C.format(f) << "\nl = " << l.transpose().format(f)
                << "\nu = " << u.transpose().format(f) << "\nx = " << x.transpose().format(f) << "\n";
    };
    if (!x.allFinite()) dump();
    RG_FUZZ_CHECK(x.allFinite(), "Solved with a non-finite x");
    RG_FUZZ_CHECK(std::isfinite(result.objective), "Solved with a non-finite objective");
    const double tol = settings.feasibility_tolerance;
    // Each row checked in the solver's documented units (qp.hpp): scaled to unit norm (first by its
    // largest entry, so that neither the check nor the norm overflows), an inequality side to tol
    // and an equality (a row of A_eq, or of C with l_i = u_i) to 100 tol, plus rounding
    // 1e3 n ε (Σ|a_j x_j| + |b|); an all-zero row needs |b| ≤ tol.
    auto holds = [&](const Eigen::Ref<const Eigen::RowVectorXd>& row, double lo, double hi, double row_tol) {
      const double amax = row.size() ? row.cwiseAbs().maxCoeff() : 0.0;
      if (amax == 0.0) return lo <= tol && hi >= -tol;
      const Eigen::RowVectorXd a = row / amax;
      const double norm = a.norm();
      double value = 0.0, magnitude = 0.0;
      for (Eigen::Index j = 0; j < a.size(); ++j) {
        value += a(j) / norm * x(j);
        magnitude += std::abs(a(j) / norm * x(j));
      }
      const double sl = lo / amax / norm, sh = hi / amax / norm;
      const double slack = row_tol + 1e3 * n * 2.3e-16 * (magnitude + (std::isfinite(sl) ? std::abs(sl) : 0.0) +
                                                           (std::isfinite(sh) ? std::abs(sh) : 0.0));
      return value >= sl - slack && value <= sh + slack;
    };
    // dependent_slack ≤ max(tol + rounding, 1e-6 (1 + Σ|a_j x_j|) ) for the unit-normalised row a
    auto holds_bound = [&](const Eigen::Ref<const Eigen::RowVectorXd>& row, double dep) {
      const double amax = row.size() ? row.cwiseAbs().maxCoeff() : 0.0;
      if (dep == 0.0) return true;
      if (amax == 0.0) return false;
      const Eigen::RowVectorXd a = row / amax;
      const double norm = a.norm();
      double magnitude = 0.0;
      for (Eigen::Index j = 0; j < a.size(); ++j) magnitude += std::abs(a(j) / norm * x(j));
      return dep <= std::max(tol + 1e3 * n * 2.3e-16 * magnitude, 1e-6 * (1.0 + magnitude)) * (1 + 1e-12);
    };
    for (int i = 0; i < neq; ++i) {
      if (!holds(Aeq.row(i), beq(i), beq(i), 100 * tol)) dump();
      RG_FUZZ_CHECK(holds(Aeq.row(i), beq(i), beq(i), 100 * tol), "Solved with an equality row violated");
    }
    for (int i = 0; i < nin; ++i) {
      // l_i = u_i makes row i an equality (qp.hpp), held to 100 tol like A_eq's rows; a side skipped
      // as dependent on nearly parallel active rows is held to its reported dependent_slack, which
      // qp.hpp bounds by 1e-6 (1 + Σ|c_j x_j|/‖c‖) beyond tol and rounding.
      const double dep = result.dependent_slack()(i);
      RG_FUZZ_CHECK(dep >= 0.0 && holds_bound(C.row(i), dep), "dependent_slack beyond its documented bound");
      const double row_tol = std::max(l(i) == u(i) ? 100 * tol : tol, dep);
      if (!holds(C.row(i), l(i), u(i), row_tol)) dump();
      RG_FUZZ_CHECK(holds(C.row(i), l(i), u(i), row_tol), "Solved with an inequality row violated");
    }
  }
  return 0;
}

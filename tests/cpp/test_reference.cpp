#include "test_reference.hpp"

#include <Eigen/Dense>
#include <cmath>
#include <functional>
#include <limits>
#include <vector>

using Eigen::MatrixXd;
using Eigen::VectorXd;
using rangeguard::QpProblem;

namespace rangeguard_test {

// Reference QP solver: minimize ½xᵀHx + gᵀx s.t. A_eq x = b_eq, l ≤ Cx ≤ u, by enumerating
// every set S of one-sided inequality constraints with [A_eq; C_S] linearly independent and
// |S| ≤ n − n_eq, solving the KKT system with S active and keeping the KKT point (multipliers
// of S ≥ 0, all constraints satisfied) of least objective. For strictly convex H this is the
// unique minimizer (a linearly independent optimal active set always exists, Carathéodory).
std::optional<VectorXd> reference_qp(const QpProblem& p, double tol) {
  const int n = p.num_variables(), ne = p.num_equalities();
  // One-sided rows a x ≤ b.
  std::vector<VectorXd> a;
  std::vector<double> b;
  for (int i = 0; i < p.num_inequalities(); ++i) {
    if (std::isfinite(p.u(i))) {
      a.push_back(p.C.row(i).transpose());
      b.push_back(p.u(i));
    }
    if (std::isfinite(p.l(i))) {
      a.push_back(-p.C.row(i).transpose());
      b.push_back(-p.l(i));
    }
  }
  const int k = static_cast<int>(a.size());
  auto feasible = [&](const VectorXd& x) {
    if (ne > 0 && (p.A_eq * x - p.b_eq).cwiseAbs().maxCoeff() > tol * (1.0 + p.b_eq.cwiseAbs().maxCoeff()))
      return false;
    for (int i = 0; i < k; ++i)
      if (a[i].dot(x) > b[i] + tol * (1.0 + std::abs(b[i]) + a[i].norm() * x.norm())) return false;
    return true;
  };
  if (n == 0) {
    VectorXd x(0);
    if (feasible(x)) return x;
    return std::nullopt;
  }
  std::optional<VectorXd> best;
  double best_obj = std::numeric_limits<double>::infinity();
  std::vector<int> S;
  const int max_active = n - ne;
  // Depth-first enumeration of increasing index sets.
  std::function<void(int)> visit = [&](int start) {
    const int q = static_cast<int>(S.size());
    MatrixXd A(ne + q, n);
    VectorXd rhs(ne + q);
    if (ne > 0) {
      A.topRows(ne) = p.A_eq;
      rhs.head(ne) = p.b_eq;
    }
    for (int j = 0; j < q; ++j) {
      A.row(ne + j) = a[S[j]].transpose();
      rhs(ne + j) = b[S[j]];
    }
    bool independent = true;
    if (ne + q > 0) {
      Eigen::FullPivLU<MatrixXd> lu(A);
      lu.setThreshold(1e-10);
      independent = lu.rank() == ne + q;
    }
    if (!independent) return;  // supersets are dependent too
    MatrixXd K = MatrixXd::Zero(n + ne + q, n + ne + q);
    K.topLeftCorner(n, n) = p.H;
    K.topRightCorner(n, ne + q) = A.transpose();
    K.bottomLeftCorner(ne + q, n) = A;
    VectorXd r(n + ne + q);
    r.head(n) = -p.g;
    r.tail(ne + q) = rhs;
    const VectorXd sol = K.fullPivLu().solve(r);
    const VectorXd x = sol.head(n);
    // With K [x; λ] = [−g; b]: Hx + g + Aᵀλ = 0, so λ_S ≥ 0 for active one-sided rows a x ≤ b.
    bool dual_ok = true;
    for (int j = 0; j < q; ++j)
      if (sol(n + ne + j) < -tol * (1.0 + sol.cwiseAbs().maxCoeff())) dual_ok = false;
    if (dual_ok && feasible(x)) {
      const double obj = 0.5 * x.dot(p.H * x) + p.g.dot(x);
      if (obj < best_obj) {
        best_obj = obj;
        best = x;
      }
    }
    if (q >= max_active) return;
    for (int i = start; i < k; ++i) {
      S.push_back(i);
      visit(i + 1);
      S.pop_back();
    }
  };
  visit(0);
  return best;
}


MatrixXd random_matrix(std::mt19937_64& rng, int rows, int cols, double scale) {
  std::normal_distribution<double> nd(0.0, scale);
  MatrixXd A(rows, cols);
  for (int j = 0; j < cols; ++j)
    for (int i = 0; i < rows; ++i) A(i, j) = nd(rng);
  return A;
}

VectorXd random_vector(std::mt19937_64& rng, int n, double scale) { return random_matrix(rng, n, 1, scale); }

}  // namespace rangeguard_test

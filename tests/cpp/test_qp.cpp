// Tests of rangeguard/qp.hpp: the built-in dual active-set QP solver.
//
// Random tests take --count=N (cases per randomized test, replacing each default) and --seed=S.
// References: brute-force KKT enumeration over active sets (small problems), problems built with a
// known optimum (x* and multipliers chosen first, g chosen so that KKT holds), and KKT residual
// checks of the returned primal-dual pair.
#include <gtest/gtest.h>

#include <Eigen/Dense>
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <limits>
#include <random>
#include <sstream>
#include <stdexcept>
#include <string>
#include <vector>

#include "rangeguard/qp.hpp"
#include "test_support.hpp"

namespace {

using Eigen::MatrixXd;
using Eigen::VectorXd;
using rangeguard::QpProblem;
using rangeguard::QpResult;
using rangeguard::QpSettings;
using rangeguard::QpSolver;
using rangeguard::Status;

constexpr double kInf = std::numeric_limits<double>::infinity();
constexpr double kTol = 1e-8;  // agreement required with the references

// ------------------------------------------------------------------------------------------------
// Random problem generators

struct Rng {
  std::mt19937_64 gen;
  explicit Rng(std::uint64_t s) : gen(s) {}
  double uniform(double a, double b) { return std::uniform_real_distribution<double>(a, b)(gen); }
  double normal() { return std::normal_distribution<double>(0.0, 1.0)(gen); }
  int integer(int a, int b) { return std::uniform_int_distribution<int>(a, b)(gen); }  // inclusive
  bool chance(double p) { return uniform(0.0, 1.0) < p; }
  VectorXd vec(int n) {
    VectorXd v(n);
    for (int i = 0; i < n; ++i) v[i] = normal();
    return v;
  }
  MatrixXd mat(int r, int c) {
    MatrixXd m(r, c);
    for (int j = 0; j < c; ++j)
      for (int i = 0; i < r; ++i) m(i, j) = normal();
    return m;
  }
};

std::uint64_t case_seed(std::uint64_t test_id, int i) {
  return rangeguard_test::seed() * 1000003ull + test_id * 7919ull + static_cast<std::uint64_t>(i);
}

/// When set (IdentityHessian below), every generator's H is exactly I: the solver's H = I fast path,
/// checked against the same references as the general path.
bool g_identity_hessian = false;
struct IdentityHessian {
  IdentityHessian() { g_identity_hessian = true; }
  ~IdentityHessian() { g_identity_hessian = false; }
};

MatrixXd random_pd(Rng& rng, int n) {
  if (g_identity_hessian) return MatrixXd::Identity(n, n);
  const MatrixXd M = rng.mat(n, n);
  MatrixXd H = M * M.transpose() / n;
  H.diagonal().array() += rng.uniform(0.05, 1.0);
  if (rng.chance(0.2)) H *= std::pow(10.0, rng.uniform(-2.0, 2.0));
  return H;
}

/// Rows appended one by one; finalize() copies them into the QpProblem.
struct RowList {
  std::vector<VectorXd> c;
  std::vector<double> l, u, z;  // z = multiplier of the row in the known optimum (0 if unknown)
  void add(const VectorXd& row, double lo, double hi, double mult) {
    c.push_back(row);
    l.push_back(lo);
    u.push_back(hi);
    z.push_back(mult);
  }
  int size() const { return static_cast<int>(c.size()); }
  void shuffle(Rng& rng) {
    for (int i = size() - 1; i > 0; --i) {
      const int j = rng.integer(0, i);
      std::swap(c[i], c[j]);
      std::swap(l[i], l[j]);
      std::swap(u[i], u[j]);
      std::swap(z[i], z[j]);
    }
  }
  void finalize(int n, QpProblem& p, VectorXd* z_out = nullptr) const {
    const int m = size();
    p.C.resize(m, n);
    p.l.resize(m);
    p.u.resize(m);
    if (z_out) z_out->resize(m);
    for (int i = 0; i < m; ++i) {
      p.C.row(i) = c[i].transpose();
      p.l[i] = l[i];
      p.u[i] = u[i];
      if (z_out) (*z_out)[i] = z[i];
    }
  }
};

struct Constructed {
  QpProblem p;
  VectorXd x_star;
};

/// A problem whose optimum x* is known: pick x*, the rows, which rows are active and their
/// multipliers (some zero: degenerate), then set g so that H x* + g + A_eq^T y + C^T z = 0.
/// Deliberate degeneracies: duplicate (scaled) rows, an equality written as two opposite
/// inequalities, l = u rows, active rows with zero multiplier, zero rows, free rows, duplicate
/// equalities, and more active rows than variables.
Constructed make_known_optimum(Rng& rng, int n, int neq, int nrows) {
  Constructed out;
  QpProblem& p = out.p;
  p.H = random_pd(rng, n);
  const VectorXd xs = VectorXd::NullaryExpr(n, [&](Eigen::Index) { return rng.uniform(-1.0, 1.0); });
  out.x_star = xs;
  p.A_eq.resize(neq, n);
  p.b_eq.resize(neq);
  VectorXd y(neq);
  for (int i = 0; i < neq; ++i) {
    if (i > 0 && rng.chance(0.15)) {
      p.A_eq.row(i) = rng.uniform(0.5, 2.0) * (rng.chance(0.5) ? 1.0 : -1.0) * p.A_eq.row(rng.integer(0, i - 1));
    } else {
      p.A_eq.row(i) = rng.vec(n).transpose();
    }
    p.b_eq[i] = p.A_eq.row(i).dot(xs);
    y[i] = rng.chance(0.2) ? 0.0 : rng.normal();
  }
  RowList rows;
  auto mult = [&](bool allow_zero) { return allow_zero && rng.chance(0.3) ? 0.0 : rng.uniform(0.1, 2.0); };
  while (rows.size() < nrows) {
    const int type = rng.integer(0, 9);
    VectorXd c = rng.vec(n);
    const double cx = c.dot(xs);
    switch (type) {
      case 0:
      case 1: {  // inactive
        const double lo = rng.chance(0.3) ? -kInf : cx - rng.uniform(0.05, 1.0);
        const double hi = rng.chance(0.3) ? kInf : cx + rng.uniform(0.05, 1.0);
        rows.add(c, lo, hi, 0.0);
        break;
      }
      case 2: {  // active at the lower bound (z <= 0)
        rows.add(c, cx, rng.chance(0.5) ? kInf : cx + rng.uniform(0.05, 1.0), -mult(true));
        break;
      }
      case 3: {  // active at the upper bound (z >= 0)
        rows.add(c, rng.chance(0.5) ? -kInf : cx - rng.uniform(0.05, 1.0), cx, mult(true));
        break;
      }
      case 4: {  // l = u (equality row in C), multiplier of any sign
        rows.add(c, cx, cx, rng.chance(0.2) ? 0.0 : rng.normal());
        break;
      }
      case 5: {  // duplicate of an earlier row, scaled by alpha (possibly negative)
        if (rows.size() == 0) break;
        const int k = rng.integer(0, rows.size() - 1);
        const double alpha = rng.uniform(0.5, 2.0) * (rng.chance(0.5) ? 1.0 : -1.0);
        const double lo = alpha > 0 ? alpha * rows.l[k] : alpha * rows.u[k];
        const double hi = alpha > 0 ? alpha * rows.u[k] : alpha * rows.l[k];
        // Share the multiplier between the copies sometimes (same force alpha*z' c + z c).
        double zk = rows.z[k], zd = 0.0;
        if (rng.chance(0.5) && zk != 0.0) {
          const double w = rng.uniform(0.0, 1.0);
          zd = w * zk / alpha;
          zk = (1.0 - w) * zk;
          rows.z[k] = zk;
        }
        rows.add(alpha * rows.c[k], lo, hi, zd);
        break;
      }
      case 6: {  // equality written as two opposite inequalities: c x >= cx*, -c x >= -cx*
        const double zc = rng.chance(0.3) ? 0.0 : rng.normal();
        // force on c: zc * c = z1 c + z2 (-c) with z1 <= 0, z2 <= 0 (both lower sides)
        const double z1 = zc < 0 ? zc : 0.0, z2 = zc > 0 ? -zc : 0.0;
        rows.add(c, cx, kInf, z1);
        rows.add(-c, -cx, kInf, z2);
        break;
      }
      case 7: {  // all-zero row, feasible bounds
        const double lo = rng.chance(0.5) ? -kInf : -rng.uniform(0.0, 1.0);
        const double hi = rng.chance(0.5) ? kInf : rng.uniform(0.0, 1.0);
        rows.add(VectorXd::Zero(n), lo, hi, 0.0);
        break;
      }
      case 8: {  // free row (both bounds infinite)
        rows.add(c, -kInf, kInf, 0.0);
        break;
      }
      default: {  // active with zero multiplier at a random side (degenerate)
        if (rng.chance(0.5)) rows.add(c, cx, cx + rng.uniform(0.05, 1.0), 0.0);
        else rows.add(c, -kInf, cx, 0.0);
        break;
      }
    }
  }
  while (rows.size() > nrows) {  // case 6 can overshoot by one
    rows.c.pop_back();
    rows.l.pop_back();
    rows.u.pop_back();
    rows.z.pop_back();
  }
  if (rng.chance(0.3)) {  // rows of very different magnitudes: c, l, u times sigma, z / sigma
    for (int i = 0; i < rows.size(); ++i) {
      const double sigma = std::pow(10.0, rng.uniform(-3.0, 3.0));
      rows.c[i] *= sigma;
      rows.l[i] *= sigma;
      rows.u[i] *= sigma;
      rows.z[i] /= sigma;
    }
  }
  rows.shuffle(rng);
  VectorXd z;
  rows.finalize(n, p, &z);
  p.g = -(p.H * xs);
  if (neq > 0) p.g -= p.A_eq.transpose() * y;
  if (nrows > 0) p.g -= p.C.transpose() * z;
  return out;
}

/// A feasible problem with unknown optimum: x0 is feasible, g is random.
QpProblem make_random_feasible(Rng& rng, int n, int neq, int nrows) {
  QpProblem p;
  p.H = random_pd(rng, n);
  p.g = 2.0 * rng.vec(n);
  const VectorXd x0 = rng.vec(n);
  p.A_eq = rng.mat(neq, n);
  p.b_eq = p.A_eq * x0;
  RowList rows;
  for (int i = 0; i < nrows; ++i) {
    const VectorXd c = rng.vec(n);
    const double cx = c.dot(x0);
    const int t = rng.integer(0, 5);
    if (t == 0) rows.add(c, cx, cx, 0.0);
    else if (t == 1 && i > 0) {
      const int k = rng.integer(0, i - 1);
      rows.add(2.0 * rows.c[k], 2.0 * rows.l[k], 2.0 * rows.u[k], 0.0);
    } else {
      rows.add(c, rng.chance(0.3) ? -kInf : cx - rng.uniform(0.0, 0.5), rng.chance(0.3) ? kInf : cx + rng.uniform(0.0, 0.5),
               0.0);
    }
  }
  rows.finalize(n, p);
  return p;
}

/// Takes a problem and injects a contradiction, making it infeasible whatever the other rows are.
QpProblem make_infeasible(Rng& rng, int n, int neq, int nrows) {
  QpProblem p = make_random_feasible(rng, n, neq, nrows);
  RowList rows;
  for (int i = 0; i < p.C.rows(); ++i) rows.add(p.C.row(i).transpose(), p.l[i], p.u[i], 0.0);
  const double delta = rng.uniform(0.05, 1.0);
  const VectorXd c = rng.vec(n);
  const double a = rng.normal();
  const int type = rng.integer(0, 6);
  switch (type) {
    case 0: {  // c x >= a and (alpha c) x <= alpha (a - delta)
      const double alpha = rng.uniform(0.5, 2.0);
      rows.add(c, a, kInf, 0.0);
      rows.add(alpha * c, -kInf, alpha * (a - delta), 0.0);
      break;
    }
    case 1: {  // c1 x >= a1, c2 x >= a2, (b1 c1 + b2 c2) x <= b1 a1 + b2 a2 - delta
      const VectorXd c2 = rng.vec(n);
      const double a2 = rng.normal(), b1 = rng.uniform(0.2, 2.0), b2 = rng.uniform(0.2, 2.0);
      rows.add(c, a, rng.chance(0.5) ? kInf : a + 5.0, 0.0);
      rows.add(c2, a2, kInf, 0.0);
      rows.add(b1 * c + b2 * c2, -kInf, b1 * a + b2 * a2 - delta, 0.0);
      break;
    }
    case 2: {  // opposite pair with a gap: c x >= a, -c x >= -(a - delta)
      rows.add(c, a, kInf, 0.0);
      rows.add(-c, -(a - delta), kInf, 0.0);
      break;
    }
    case 3: {  // all-zero row with 0 outside [l, u]
      rows.add(VectorXd::Zero(n), delta, rng.chance(0.5) ? kInf : delta + 1.0, 0.0);
      break;
    }
    case 4: {  // two l = u rows on the same normal with different values
      rows.add(c, a, a, 0.0);
      rows.add(-2.0 * c, -2.0 * (a + delta), -2.0 * (a + delta), 0.0);
      break;
    }
    case 5: {  // an equality in A_eq contradicted by an l = u row
      MatrixXd A(p.A_eq.rows() + 1, n);
      A << p.A_eq, c.transpose();
      VectorXd b(p.b_eq.size() + 1);
      b << p.b_eq, a;
      p.A_eq = A;
      p.b_eq = b;
      rows.add(c, a + delta, a + delta, 0.0);
      break;
    }
    default: {  // duplicate equalities with different right-hand sides
      MatrixXd A(p.A_eq.rows() + 2, n);
      A << p.A_eq, c.transpose(), 3.0 * c.transpose();
      VectorXd b(p.b_eq.size() + 2);
      b << p.b_eq, a, 3.0 * (a + delta);
      p.A_eq = A;
      p.b_eq = b;
      break;
    }
  }
  rows.shuffle(rng);
  rows.finalize(n, p);
  return p;
}

/// Known optimum (5 in 10), random feasible (3 in 10) or infeasible (2 in 10), drawn from rng.
QpProblem make_mixed(Rng& rng, int n, int neq, int nrows) {
  const int kind = rng.integer(0, 9);
  if (kind < 5) return make_known_optimum(rng, n, neq, nrows).p;
  if (kind < 8) return make_random_feasible(rng, n, neq, nrows);
  return make_infeasible(rng, n, neq, std::min(nrows, 3));
}

// ------------------------------------------------------------------------------------------------
// References

struct Reference {
  bool feasible = false;
  VectorXd x;
  double objective = 0.0;
};

double objective(const QpProblem& p, const VectorXd& x) { return 0.5 * x.dot(p.H * x) + p.g.dot(x); }

/// Violations scaled by the row norm (all-zero rows use absolute values).
bool primal_feasible(const QpProblem& p, const VectorXd& x, double tol) {
  for (int i = 0; i < p.A_eq.rows(); ++i) {
    const double nrm = p.A_eq.row(i).norm();
    if (std::abs(p.A_eq.row(i).dot(x) - p.b_eq[i]) > tol * (nrm > 0 ? nrm : 1.0)) return false;
  }
  for (int i = 0; i < p.C.rows(); ++i) {
    const double nrm = p.C.row(i).norm(), cx = p.C.row(i).dot(x);
    const double s = nrm > 0 ? nrm : 1.0;
    if (cx < p.l[i] - tol * s || cx > p.u[i] + tol * s) return false;
  }
  return true;
}

/// Brute-force KKT enumeration. For every subset S of inequality sides (no row twice, |S| <= n),
/// solve the equality-constrained KKT system with the equalities (A_eq and l = u rows) and S, by
/// a minimum-norm complete orthogonal decomposition (dependent rows allowed). Accept the first
/// subset whose solution is primal feasible with multipliers of the right sign. A minimal-support
/// optimal multiplier has |S| <= n, so an exhaustive miss proves infeasibility.
/// Two passes: a strict tolerance first (so that, with nearly parallel rows, a subset that
/// violates a row by rounding-level amounts is not taken for the optimum), then a looser one.
Reference brute_force(const QpProblem& p, double tol);
Reference brute_force(const QpProblem& p) {
  Reference ref = brute_force(p, 1e-12);
  return ref.feasible ? ref : brute_force(p, 1e-9);
}
Reference brute_force(const QpProblem& p, double tol) {
  const int n = p.num_variables(), neq = p.num_equalities(), nin = p.num_inequalities();
  Reference ref;
  std::vector<int> eq_rows;
  std::vector<std::pair<int, int>> sides;  // (row, -1 lower / +1 upper)
  for (int i = 0; i < neq; ++i)
    if (p.A_eq.row(i).norm() == 0.0 && std::abs(p.b_eq[i]) > 1e-12) return ref;
  for (int j = 0; j < nin; ++j) {
    if (p.C.row(j).norm() == 0.0) {
      if (p.l[j] > 1e-12 || p.u[j] < -1e-12) return ref;
      continue;
    }
    if (p.l[j] == p.u[j]) {
      eq_rows.push_back(j);
      continue;
    }
    if (p.l[j] > -kInf) sides.emplace_back(j, -1);
    if (p.u[j] < kInf) sides.emplace_back(j, +1);
  }
  const int S = static_cast<int>(sides.size());
  std::vector<int> pick;
  const int base = neq + static_cast<int>(eq_rows.size());
  auto try_subset = [&]() -> bool {
    for (size_t a = 1; a < pick.size(); ++a)
      if (sides[pick[a]].first == sides[pick[a - 1]].first) return false;  // both sides of one row
    const int m = base + static_cast<int>(pick.size());
    MatrixXd K = MatrixXd::Zero(n + m, n + m);
    VectorXd rhs = VectorXd::Zero(n + m);
    K.topLeftCorner(n, n) = p.H;
    rhs.head(n) = -p.g;
    int row = n;
    auto put = [&](const VectorXd& a, double b) {
      K.block(row, 0, 1, n) = a.transpose();
      K.block(0, row, n, 1) = a;
      rhs[row] = b;
      ++row;
    };
    for (int i = 0; i < neq; ++i) put(p.A_eq.row(i).transpose(), p.b_eq[i]);
    for (int j : eq_rows) put(p.C.row(j).transpose(), p.l[j]);
    for (int k : pick) {
      const auto [j, side] = sides[k];
      put(p.C.row(j).transpose(), side > 0 ? p.u[j] : p.l[j]);
    }
    const Eigen::CompleteOrthogonalDecomposition<MatrixXd> cod(K);
    const VectorXd sol = cod.solve(rhs);
    if ((K * sol - rhs).lpNorm<Eigen::Infinity>() > tol * (1.0 + rhs.lpNorm<Eigen::Infinity>())) return false;
    for (size_t a = 0; a < pick.size(); ++a) {
      const double zj = sol[n + base + static_cast<int>(a)];
      if (sides[pick[a]].second * zj < -tol) return false;  // upper needs z >= 0, lower z <= 0
    }
    const VectorXd x = sol.head(n);
    if (!primal_feasible(p, x, tol)) return false;
    ref.feasible = true;
    ref.x = x;
    ref.objective = objective(p, x);
    return true;
  };
  // Enumerate subsets by increasing size (sides sorted by row, so "both sides" shows as neighbours).
  for (int k = 0; k <= std::min(n, S); ++k) {
    pick.assign(k, 0);
    for (int i = 0; i < k; ++i) pick[i] = i;
    for (;;) {
      if (try_subset()) return ref;
      int i = k - 1;
      while (i >= 0 && pick[i] == S - k + i) --i;
      if (i < 0) break;
      ++pick[i];
      for (int t = i + 1; t < k; ++t) pick[t] = pick[t - 1] + 1;
    }
  }
  return ref;
}

/// Largest scaled violation of the KKT conditions by the solver's (x, y_eq, z, active).
struct Kkt {
  double stationarity = 0, primal = 0, dual = 0, complementarity = 0, active_flags = 0;
  double worst() const { return std::max({stationarity, primal, dual, complementarity, active_flags}); }
  std::string str() const {
    std::ostringstream os;
    os << "stationarity " << stationarity << " primal " << primal << " dual " << dual << " complementarity "
       << complementarity << " active_flags " << active_flags;
    return os.str();
  }
};

Kkt kkt(const QpProblem& p, const QpResult& r) {
  const int n = p.num_variables(), neq = p.num_equalities(), nin = p.num_inequalities();
  Kkt k;
  const VectorXd x = r.x(), y = r.y_eq(), z = r.z();
  VectorXd grad = p.H * x + p.g;
  if (neq > 0) grad += p.A_eq.transpose() * y;
  if (nin > 0) grad += p.C.transpose() * z;
  const double scale = 1.0 + (p.H * x).lpNorm<Eigen::Infinity>() + p.g.lpNorm<Eigen::Infinity>();
  k.stationarity = n > 0 ? grad.lpNorm<Eigen::Infinity>() / scale : 0.0;
  for (int i = 0; i < neq; ++i) {
    const double nrm = std::max(p.A_eq.row(i).norm(), 1e-300);
    k.primal = std::max(k.primal, std::abs(p.A_eq.row(i).dot(x) - p.b_eq[i]) / nrm);
  }
  for (int j = 0; j < nin; ++j) {
    const double nrm = p.C.row(j).norm();
    const double cx = p.C.row(j).dot(x);
    const double s = nrm > 0 ? nrm : 1.0;
    k.primal = std::max({k.primal, (p.l[j] - cx) / s, (cx - p.u[j]) / s});
    if (z[j] > 0) {
      k.dual = std::max(k.dual, p.u[j] == kInf ? z[j] : 0.0);
      if (p.u[j] < kInf) k.complementarity = std::max(k.complementarity, z[j] * (p.u[j] - cx));
    } else if (z[j] < 0) {
      k.dual = std::max(k.dual, p.l[j] == -kInf ? -z[j] : 0.0);
      if (p.l[j] > -kInf) k.complementarity = std::max(k.complementarity, -z[j] * (cx - p.l[j]));
    }
    const int a = r.active()[j];
    if (a > 0 && !(p.u[j] < kInf && std::abs(cx - p.u[j]) <= kTol * std::max(1.0, s))) k.active_flags = 1;
    if (a < 0 && !(p.l[j] > -kInf && std::abs(cx - p.l[j]) <= kTol * std::max(1.0, s))) k.active_flags = 1;
    if (a == 0 && z[j] != 0.0) k.active_flags = 1;
    if (p.l[j] != p.u[j] && a * z[j] < 0) k.active_flags = 1;
  }
  return k;
}

/// Records failures but reports only the first few in detail.
struct FailureLog {
  int failures = 0;
  void fail(const std::string& what) {
    if (++failures <= 5) ADD_FAILURE() << what;
  }
};

std::string describe(const char* name, int i, std::uint64_t seed, const QpProblem& p) {
  std::ostringstream os;
  os << name << " case " << i << " (seed " << seed << ", n " << p.num_variables() << ", n_eq " << p.num_equalities()
     << ", n_in " << p.num_inequalities() << ")";
  return os.str();
}

void check_against_reference(const QpProblem& p, const Reference& ref, const QpResult& r, const std::string& tag,
                             FailureLog& log) {
  if (!ref.feasible) {
    if (r.status != Status::Infeasible || r.x().size() != p.num_variables() || !r.x().isZero(0.0))
      log.fail(tag + ": expected infeasible, got " + rangeguard::to_string(r.status));
    return;
  }
  if (r.status != Status::Solved) {
    log.fail(tag + ": expected solved, got " + rangeguard::to_string(r.status));
    return;
  }
  const double dx = (r.x() - ref.x).lpNorm<Eigen::Infinity>() / (1.0 + ref.x.lpNorm<Eigen::Infinity>());
  const double dobj = std::abs(r.objective - ref.objective) / (1.0 + std::abs(ref.objective));
  if (!(dx <= kTol && dobj <= kTol)) {
    std::ostringstream os;
    os << tag << ": |x - x_ref| " << dx << ", objective error " << dobj;
    log.fail(os.str());
  }
  const Kkt k = kkt(p, r);
  if (!(k.worst() <= kTol)) log.fail(tag + ": KKT " + k.str());
}

QpSolver big_solver(QpSettings s = {}) { return QpSolver(14, 14, 48, s); }

// ------------------------------------------------------------------------------------------------
// Settings, construction, sign convention, edge cases

TEST(QpSettings, ValidateNamesTheField) {
  EXPECT_NO_THROW(QpSettings{}.validate());
  auto message = [](QpSettings s) {
    try {
      s.validate();
    } catch (const std::invalid_argument& e) {
      return std::string(e.what());
    }
    return std::string("no throw");
  };
  QpSettings s;
  s.max_iterations = -1;
  EXPECT_NE(message(s).find("max_iterations"), std::string::npos);
  s = {};
  s.feasibility_tolerance = 0.0;
  EXPECT_NE(message(s).find("feasibility_tolerance"), std::string::npos);
  s.feasibility_tolerance = std::nan("");
  EXPECT_NE(message(s).find("feasibility_tolerance"), std::string::npos);
  s = {};
  s.pd_tolerance = 1.0;
  EXPECT_NE(message(s).find("pd_tolerance"), std::string::npos);
  s.pd_tolerance = -1e-3;
  EXPECT_NE(message(s).find("pd_tolerance"), std::string::npos);
  EXPECT_THROW(QpSolver(-1, 0, 0), std::invalid_argument);
  EXPECT_THROW(QpSolver(2, -1, 0), std::invalid_argument);
  EXPECT_THROW(QpSolver(2, 0, -3), std::invalid_argument);
  s = {};
  s.pd_tolerance = 0.0;
  EXPECT_THROW(QpSolver(2, 0, 0, s), std::invalid_argument);
  EXPECT_THROW(QpResult(-1, 0, 0), std::invalid_argument);
  QpSolver solver(3, 1, 2);
  EXPECT_EQ(solver.max_variables(), 3);
  EXPECT_EQ(solver.max_equalities(), 1);
  EXPECT_EQ(solver.max_inequalities(), 2);
}

TEST(QpSolver, SignConventionOneVariable) {
  QpSolver solver(1, 1, 1);
  QpResult r = solver.make_result();
  MatrixXd H(1, 1), C(1, 1), A(0, 1);
  H << 1.0;
  C << 1.0;
  VectorXd g(1), l(1), u(1), b(0);
  g << -1.0;  // unconstrained minimum x = 1
  l << -kInf;
  u << 0.5;
  ASSERT_EQ(solver.solve(H, g, A, b, C, l, u, r), Status::Solved);
  EXPECT_NEAR(r.x()[0], 0.5, 1e-14);
  EXPECT_NEAR(r.z()[0], 0.5, 1e-14);  // x + g + z = 0, upper side: z > 0
  EXPECT_EQ(r.active()[0], 1);
  EXPECT_EQ(r.num_active, 1);
  EXPECT_NEAR(r.objective, 0.125 - 0.5, 1e-14);
  l << 2.0;
  u << kInf;
  ASSERT_EQ(solver.solve(H, g, A, b, C, l, u, r), Status::Solved);
  EXPECT_NEAR(r.x()[0], 2.0, 1e-14);
  EXPECT_NEAR(r.z()[0], -1.0, 1e-14);  // lower side: z < 0
  EXPECT_EQ(r.active()[0], -1);
  MatrixXd Ae(1, 1);
  Ae << 2.0;
  VectorXd be(1);
  be << 6.0;  // x = 3
  l << -kInf;
  ASSERT_EQ(solver.solve(H, g, Ae, be, C, l, u, r), Status::Solved);
  EXPECT_NEAR(r.x()[0], 3.0, 1e-14);
  EXPECT_NEAR(r.y_eq()[0], -1.0, 1e-14);  // 3 - 1 + 2 y = 0
  EXPECT_EQ(r.active()[0], 0);
  EXPECT_EQ(r.num_variables, 1);
  EXPECT_EQ(r.num_equalities, 1);
  EXPECT_EQ(r.num_inequalities, 1);
  EXPECT_GE(r.solve_time_us, 0.0);
  EXPECT_EQ(r.iterations, 1);
}

TEST(QpSolver, NoConstraintsGivesNewtonPoint) {
  Rng rng(case_seed(1, 0));
  QpSolver solver = big_solver();
  QpResult r = solver.make_result();
  for (int n = 1; n <= 12; ++n) {
    QpProblem p;
    p.H = random_pd(rng, n);
    p.g = rng.vec(n);
    ASSERT_EQ(solver.solve(p, r), Status::Solved);
    const VectorXd x = -p.H.llt().solve(p.g);
    EXPECT_LE((r.x() - x).lpNorm<Eigen::Infinity>(), 1e-10 * (1 + x.lpNorm<Eigen::Infinity>()));
    EXPECT_EQ(r.iterations, 0);
    EXPECT_EQ(r.num_active, 0);
    EXPECT_NEAR(r.objective, objective(p, x), 1e-10 * (1 + std::abs(r.objective)));
  }
}

TEST(QpSolver, ZeroVariables) {
  QpSolver solver(0, 2, 3);
  QpResult r = solver.make_result();
  const MatrixXd H(0, 0), A(2, 0), C(3, 0);
  const VectorXd g(0);
  VectorXd b = VectorXd::Zero(2), l(3), u(3);
  l << -1.0, 0.0, -kInf;
  u << 1.0, 0.0, kInf;
  EXPECT_EQ(solver.solve(H, g, A, b, C, l, u, r), Status::Solved);
  EXPECT_EQ(r.x().size(), 0);
  EXPECT_EQ(r.objective, 0.0);
  EXPECT_EQ(r.active()[1], 1);  // l = u row: both sides hold with equality
  b[1] = 0.5;
  EXPECT_EQ(solver.solve(H, g, A, b, C, l, u, r), Status::Infeasible);
  b[1] = 0.0;
  l[0] = 0.25;
  EXPECT_EQ(solver.solve(H, g, A, b, C, l, u, r), Status::Infeasible);
  l[0] = -1.0;
  u[2] = -0.25;
  EXPECT_EQ(solver.solve(H, g, A, b, C, l, u, r), Status::Infeasible);
  // Empty everything.
  EXPECT_EQ(solver.solve(H, g, MatrixXd(0, 0), VectorXd(0), MatrixXd(0, 0), VectorXd(0), VectorXd(0), r),
            Status::Solved);
}

TEST(QpSolver, ZeroRowsAndFreeRows) {
  QpSolver solver(3, 2, 4);
  QpResult r = solver.make_result();
  MatrixXd H = MatrixXd::Identity(3, 3);
  VectorXd g(3);
  g << 1.0, -2.0, 3.0;
  MatrixXd C = MatrixXd::Zero(4, 3);
  C.row(1) << 1.0, 1.0, 1.0;  // free row
  C.row(3) << 0.0, 1.0, 0.0;  // x1 <= 1
  VectorXd l(4), u(4);
  l << -1.0, -kInf, 0.0, -kInf;
  u << 2.0, kInf, kInf, 1.0;
  const MatrixXd A0(0, 3);
  const VectorXd b0(0);
  ASSERT_EQ(solver.solve(H, g, A0, b0, C, l, u, r), Status::Solved);
  EXPECT_NEAR(r.x()[0], -1.0, 1e-14);
  EXPECT_NEAR(r.x()[1], 1.0, 1e-14);
  EXPECT_NEAR(r.x()[2], -3.0, 1e-14);
  EXPECT_EQ(r.active()[0], 0);
  EXPECT_EQ(r.active()[1], 0);
  EXPECT_EQ(r.active()[3], 1);
  EXPECT_NEAR(r.z()[3], 1.0, 1e-14);
  l[2] = 1e-3;  // 0 >= 1e-3: infeasible
  EXPECT_EQ(solver.solve(H, g, A0, b0, C, l, u, r), Status::Infeasible);
  EXPECT_TRUE(r.x().isZero(0.0));
  l[2] = 0.0;
  MatrixXd A = MatrixXd::Zero(1, 3);
  VectorXd b(1);
  b << 0.0;
  EXPECT_EQ(solver.solve(H, g, A, b, C, l, u, r), Status::Solved);
  b << 1.0;  // 0 x = 1
  EXPECT_EQ(solver.solve(H, g, A, b, C, l, u, r), Status::Infeasible);
}

TEST(QpSolver, HandmadeDegenerateRows) {
  // min ½|x - (2, 2)|² with x0 <= 1 three times (one scaled), and x0 + x1 = 1 as two opposite
  // inequalities plus once more as an l = u row. Optimum x = (1, 0)... check by brute force.
  QpSolver solver(2, 1, 6);
  QpResult r = solver.make_result();
  QpProblem p;
  p.H = MatrixXd::Identity(2, 2);
  p.g = VectorXd::Constant(2, -2.0);
  p.A_eq.resize(1, 2);
  p.A_eq << 1.0, 1.0;
  p.b_eq.resize(1);
  p.b_eq << 1.5;
  p.C.resize(6, 2);
  p.C << 1, 0, 1, 0, 3, 0, 1, 1, -1, -1, 2, 2;
  p.l.resize(6);
  p.u.resize(6);
  p.l << -kInf, -kInf, -kInf, 1.5, -1.5, 3.0;
  p.u << 1.0, 1.0, 3.0, kInf, kInf, 3.0;
  ASSERT_EQ(solver.solve(p, r), Status::Solved);
  EXPECT_NEAR(r.x()[0], 0.75, 1e-14);  // by symmetry the equality alone gives (0.75, 0.75)
  EXPECT_NEAR(r.x()[1], 0.75, 1e-14);
  EXPECT_LE(kkt(p, r).worst(), 1e-12) << kkt(p, r).str();
  // Now pull x0 to the right so that x0 <= 1 becomes active (three copies of it).
  p.g << -5.0, 0.0;
  ASSERT_EQ(solver.solve(p, r), Status::Solved);
  const Reference ref = brute_force(p);
  ASSERT_TRUE(ref.feasible);
  EXPECT_NEAR(r.x()[0], 1.0, 1e-14);
  EXPECT_NEAR(r.x()[1], 0.5, 1e-14);
  EXPECT_LE((r.x() - ref.x).norm(), 1e-12);
  EXPECT_LE(kkt(p, r).worst(), 1e-12) << kkt(p, r).str();
}

TEST(QpSolver, EqualityLostToCancellationIsRefined) {
  // H = 4e-16, g = -4: the unconstrained minimum is 1e16, and the step onto the equality x = 1 cancels
  // to x = 0 (1e16 - 4 * 2.5e15). The refinement on the active set restores x = 1 with its multiplier
  // (x H + g + y = 0: y = 4 - 4e-16); before it, this was refused as NumericalError. The same with
  // the equality as an l = u row, and with a second variable and an inequality.
  QpSolver solver(2, 1, 2);
  QpResult r = solver.make_result();
  QpProblem p;
  p.H = MatrixXd::Constant(1, 1, 4e-16);
  p.g = VectorXd::Constant(1, -4.0);
  p.A_eq = MatrixXd::Ones(1, 1);
  p.b_eq = VectorXd::Ones(1);
  p.C.resize(0, 1);
  ASSERT_EQ(solver.solve(p, r), Status::Solved);
  EXPECT_NEAR(r.x()[0], 1.0, 1e-15);
  EXPECT_NEAR(r.y_eq()[0], 4.0, 1e-14);
  EXPECT_LE(kkt(p, r).worst(), 1e-14) << kkt(p, r).str();

  QpProblem q;
  q.H = MatrixXd::Constant(1, 1, 4e-16);
  q.g = VectorXd::Constant(1, -4.0);
  q.A_eq.resize(0, 1);
  q.C = MatrixXd::Ones(1, 1);
  q.l = q.u = VectorXd::Ones(1);
  ASSERT_EQ(solver.solve(q, r), Status::Solved);
  EXPECT_NEAR(r.x()[0], 1.0, 1e-15);
  EXPECT_NEAR(r.z()[0], 4.0, 1e-14);
  EXPECT_LE(kkt(q, r).worst(), 1e-14) << kkt(q, r).str();

  QpProblem t;  // x0 = 1 (equality) and x0 + x1 <= 3 (active), both met from an unconstrained minimum at 1e16
  t.H = MatrixXd::Identity(2, 2) * 4e-16;
  t.g = Eigen::Vector2d(-4.0, -4.0);
  t.A_eq = Eigen::RowVector2d(1.0, 0.0);
  t.b_eq = VectorXd::Ones(1);
  t.C = Eigen::RowVector2d(1.0, 1.0);
  t.l = VectorXd::Constant(1, -kInf);
  t.u = VectorXd::Constant(1, 3.0);
  ASSERT_EQ(solver.solve(t, r), Status::Solved);
  EXPECT_NEAR(r.x()[0], 1.0, 1e-15);
  EXPECT_NEAR(r.x()[1], 2.0, 1e-15);
  EXPECT_LE(kkt(t, r).worst(), 1e-14) << kkt(t, r).str();
}

TEST(QpSolver, NotPositiveDefinite) {
  Rng rng(case_seed(2, 0));
  QpSolver solver(7, 0, 7);
  QpResult r = solver.make_result();
  for (int trial = 0; trial < 50; ++trial) {
    const MatrixXd Jac = rng.mat(6, 7);  // a 6-D task on a 7-joint arm: J^T J has rank 6
    const MatrixXd H = Jac.transpose() * Jac;
    const VectorXd g = rng.vec(7);
    const VectorXd l = VectorXd::Constant(7, -1.0), u = VectorXd::Constant(7, 1.0);
    EXPECT_EQ(solver.solve(H, g, MatrixXd(0, 7), VectorXd(0), MatrixXd::Identity(7, 7), l, u, r),
              Status::NotPositiveDefinite);
    EXPECT_TRUE(r.x().isZero(0.0));
    EXPECT_EQ(r.x().size(), 7);
  }
  const VectorXd g = VectorXd::Ones(3);
  MatrixXd H = MatrixXd::Zero(3, 3);
  EXPECT_EQ(solver.solve(H, g, MatrixXd(0, 3), VectorXd(0), MatrixXd(0, 3), VectorXd(0), VectorXd(0), r),
            Status::NotPositiveDefinite);
  H = -MatrixXd::Identity(3, 3);
  EXPECT_EQ(solver.solve(H, g, MatrixXd(0, 3), VectorXd(0), MatrixXd(0, 3), VectorXd(0), VectorXd(0), r),
            Status::NotPositiveDefinite);
  H = MatrixXd::Identity(3, 3);
  H(2, 2) = -1.0;  // indefinite
  EXPECT_EQ(solver.solve(H, g, MatrixXd(0, 3), VectorXd(0), MatrixXd(0, 3), VectorXd(0), VectorXd(0), r),
            Status::NotPositiveDefinite);
  H = MatrixXd::Identity(3, 3);
  H(2, 2) = 1e-15;  // below the relative pivot test
  EXPECT_EQ(solver.solve(H, g, MatrixXd(0, 3), VectorXd(0), MatrixXd(0, 3), VectorXd(0), VectorXd(0), r),
            Status::NotPositiveDefinite);
  H(2, 2) = 1e-10;  // ill-conditioned but positive definite
  EXPECT_EQ(solver.solve(H, g, MatrixXd(0, 3), VectorXd(0), MatrixXd(0, 3), VectorXd(0), VectorXd(0), r),
            Status::Solved);
}

TEST(QpSolver, InvalidInput) {
  QpSolver solver(3, 2, 2);
  QpResult r = solver.make_result();
  const MatrixXd H = MatrixXd::Identity(3, 3);
  const VectorXd g = VectorXd::Ones(3);
  const MatrixXd A = MatrixXd::Ones(1, 3);
  const VectorXd b = VectorXd::Ones(1);
  const MatrixXd C = MatrixXd::Identity(2, 3);
  const VectorXd l = VectorXd::Constant(2, -1.0), u = VectorXd::Constant(2, 1.0);
  ASSERT_EQ(solver.solve(H, g, A, b, C, l, u, r), Status::Solved);
  auto expect_invalid = [&](const MatrixXd& H_, const VectorXd& g_, const MatrixXd& A_, const VectorXd& b_,
                            const MatrixXd& C_, const VectorXd& l_, const VectorXd& u_, const char* what) {
    const Status s = solver.solve(H_, g_, A_, b_, C_, l_, u_, r);
    EXPECT_EQ(s, Status::InvalidInput) << what;
    EXPECT_EQ(r.status, Status::InvalidInput) << what;
    EXPECT_TRUE(r.x().isZero(0.0)) << what;
    EXPECT_EQ(r.num_active, 0) << what;
  };
  expect_invalid(MatrixXd::Identity(2, 2), g, A, b, C, l, u, "H too small");
  expect_invalid(MatrixXd::Identity(3, 2), g, A, b, C, l, u, "H not square");
  expect_invalid(H, g, MatrixXd::Ones(1, 2), b, C, l, u, "A_eq columns");
  expect_invalid(H, g, MatrixXd::Ones(2, 3), b, C, l, u, "A_eq rows vs b_eq");
  expect_invalid(H, g, A, b, MatrixXd::Identity(3, 3), l, u, "C rows vs l");
  expect_invalid(H, g, A, b, C, l, VectorXd::Ones(3), "u size");
  expect_invalid(MatrixXd::Identity(4, 4), VectorXd::Ones(4), MatrixXd(0, 4), VectorXd(0), MatrixXd(0, 4),
                 VectorXd(0), VectorXd(0), "more variables than the maximum");
  expect_invalid(H, g, MatrixXd::Ones(3, 3), VectorXd::Ones(3), C, l, u, "more equalities than the maximum");
  expect_invalid(H, g, A, b, MatrixXd::Identity(3, 3), VectorXd::Zero(3), VectorXd::Ones(3),
                 "more inequalities than the maximum");
  MatrixXd Hn = H;
  Hn(0, 1) = std::nan("");
  expect_invalid(Hn, g, A, b, C, l, u, "NaN in H");
  VectorXd gi = g;
  gi[2] = kInf;
  expect_invalid(H, gi, A, b, C, l, u, "inf in g");
  MatrixXd An = A;
  An(0, 0) = -kInf;
  expect_invalid(H, g, An, b, C, l, u, "inf in A_eq");
  VectorXd bn = b;
  bn[0] = std::nan("");
  expect_invalid(H, g, A, bn, C, l, u, "NaN in b_eq");
  MatrixXd Cn = C;
  Cn(1, 2) = kInf;
  expect_invalid(H, g, A, b, Cn, l, u, "inf in C");
  VectorXd ln = l;
  ln[1] = std::nan("");
  expect_invalid(H, g, A, b, C, ln, u, "NaN in l");
  VectorXd un = u;
  un[0] = std::nan("");
  expect_invalid(H, g, A, b, C, l, un, "NaN in u");
  VectorXd lg = l;
  lg[0] = 1.5;
  expect_invalid(H, g, A, b, C, lg, u, "l > u");
  lg[0] = kInf;
  VectorXd ug = u;
  ug[0] = kInf;
  expect_invalid(H, g, A, b, C, lg, ug, "l = +inf");
  VectorXd lm = l, um = u;
  lm[1] = -kInf;
  um[1] = -kInf;
  expect_invalid(H, g, A, b, C, lm, um, "u = -inf");
  VectorXd gn = g;
  gn[1] = std::nan("");
  expect_invalid(H, gn, A, b, C, l, u, "NaN in g (H = I)");
  expect_invalid(2.0 * H, gn, A, b, C, l, u, "NaN in g (H = 2 I)");
  expect_invalid(2.0 * H, gi, A, b, C, l, u, "inf in g (H = 2 I)");
  // The solver recovers after invalid input.
  EXPECT_EQ(solver.solve(H, g, A, b, C, l, u, r), Status::Solved);
}

TEST(QpSolver, UndersizedResultIsInvalidInputWithoutAllocating) {
  QpSolver solver(2, 0, 1);
  QpResult r;  // no storage: solve() must not allocate it
  MatrixXd C(1, 2);
  C << 1.0, 1.0;
  const VectorXd l = VectorXd::Constant(1, 1.0), u = VectorXd::Constant(1, kInf);
  const MatrixXd H = MatrixXd::Identity(2, 2), A(0, 2);
  const VectorXd g = VectorXd::Zero(2), b(0);
  {
    rangeguard_test::AllocationCounter counter;
    EXPECT_EQ(solver.solve(H, g, A, b, C, l, u, r), Status::InvalidInput);
    EXPECT_EQ(counter.count(), 0);
  }
  QpResult sized = solver.make_result();
  ASSERT_EQ(solver.solve(H, g, A, b, C, l, u, sized), Status::Solved);
  EXPECT_NEAR(sized.x()[0], 0.5, 1e-14);
  EXPECT_NEAR(sized.x()[1], 0.5, 1e-14);
}

TEST(QpSolver, MaxIterations) {
  // Box constraints on every variable, all active: needs n iterations.
  const int n = 6;
  QpSettings s;
  s.max_iterations = 2;
  QpSolver limited(n, 0, n, s), unlimited(n, 0, n);
  QpResult r = limited.make_result();
  const MatrixXd H = MatrixXd::Identity(n, n);
  const VectorXd g = VectorXd::LinSpaced(n, 5.0, 10.0);
  const VectorXd l = VectorXd::Constant(n, -1.0), u = VectorXd::Constant(n, 1.0);
  EXPECT_EQ(limited.solve(H, g, MatrixXd(0, n), VectorXd(0), MatrixXd::Identity(n, n), l, u, r),
            Status::MaxIterations);
  EXPECT_TRUE(r.x().isZero(0.0));
  EXPECT_EQ(r.iterations, 2);
  EXPECT_EQ(unlimited.solve(H, g, MatrixXd(0, n), VectorXd(0), MatrixXd::Identity(n, n), l, u, r), Status::Solved);
  EXPECT_EQ(r.iterations, n);
  EXPECT_TRUE(r.x().isApproxToConstant(-1.0, 1e-14));
}

// ------------------------------------------------------------------------------------------------
// Randomized tests

/// count small mixed problems (n <= 6, <= 2 equalities, <= 6 rows) of seed stream `stream` against
/// brute-force KKT enumeration (when g_identity_hessian is set, every H is I: the fast path).
void brute_force_cases(int stream, int count, const char* label) {
  QpSolver solver = big_solver();
  QpResult r = solver.make_result();
  FailureLog log;
  int feasible = 0, infeasible = 0;
  for (int i = 0; i < count; ++i) {
    const std::uint64_t seed = case_seed(stream, i);
    Rng rng(seed);
    const int n = rng.integer(1, 6);
    const int neq = rng.integer(0, std::min(2, n));
    const int nrows = rng.integer(0, 6);
    const QpProblem p = make_mixed(rng, n, neq, nrows);
    if (g_identity_hessian) ASSERT_TRUE(p.H.isIdentity(0.0));
    const Reference ref = brute_force(p);
    (ref.feasible ? feasible : infeasible)++;
    solver.solve(p, r);
    check_against_reference(p, ref, r, describe(label, i, seed, p), log);
  }
  EXPECT_EQ(log.failures, 0);
  EXPECT_GT(feasible, count / 2);
  EXPECT_GT(infeasible, count / 20);
  std::printf("[ info ] %d problems vs brute-force KKT enumeration (%s): %d feasible, %d infeasible\n", count, label,
              feasible, infeasible);
}

TEST(QpRandom, SmallAgainstBruteForceEnumeration) { brute_force_cases(10, rangeguard_test::count(8000), "brute force"); }

TEST(QpRandom, KnownOptimumUpToTwelveVariablesFortyRows) {
  const int count = rangeguard_test::count(8000);
  QpSolver solver = big_solver();
  QpResult r = solver.make_result();
  FailureLog log;
  long total_active = 0, more_active_than_n = 0;
  for (int i = 0; i < count; ++i) {
    const std::uint64_t seed = case_seed(11, i);
    Rng rng(seed);
    const int n = rng.integer(1, 12);
    const int neq = rng.integer(0, std::min(4, n));
    const int nrows = rng.integer(0, 40);
    const Constructed c = make_known_optimum(rng, n, neq, nrows);
    Reference ref;
    ref.feasible = true;
    ref.x = c.x_star;
    ref.objective = objective(c.p, c.x_star);
    solver.solve(c.p, r);
    check_against_reference(c.p, ref, r, describe("known optimum", i, seed, c.p), log);
    total_active += r.num_active;
    more_active_than_n += r.num_active > n;
  }
  EXPECT_EQ(log.failures, 0);
  std::printf("[ info ] %d known-optimum problems, mean active rows %.2f, %ld with more active rows than n\n", count,
              static_cast<double>(total_active) / std::max(count, 1), more_active_than_n);
}

TEST(QpRandom, RandomFeasibleKktConditions) {
  const int count = rangeguard_test::count(3000);
  QpSolver solver = big_solver();
  QpResult r = solver.make_result();
  FailureLog log;
  for (int i = 0; i < count; ++i) {
    const std::uint64_t seed = case_seed(12, i);
    Rng rng(seed);
    const int n = rng.integer(1, 12);
    const int neq = rng.integer(0, std::min(4, n - 1));
    const int nrows = rng.integer(0, 40);
    const QpProblem p = make_random_feasible(rng, n, neq, nrows);
    const std::string tag = describe("random feasible", i, seed, p);
    if (solver.solve(p, r) != Status::Solved) {
      log.fail(tag + ": status " + rangeguard::to_string(r.status));
      continue;
    }
    const Kkt k = kkt(p, r);
    if (!(k.worst() <= kTol)) log.fail(tag + ": KKT " + k.str());
    if (std::abs(r.objective - objective(p, r.x())) > 1e-12 * (1 + std::abs(r.objective))) log.fail(tag + ": objective");
  }
  EXPECT_EQ(log.failures, 0);
}

// With identity_h, every H is I (the solver's H = I path); the seeds differ between the two runs.
void infeasible_cases(bool identity_h, std::uint64_t test_id) {
  g_identity_hessian = identity_h;
  const int count = rangeguard_test::count(2000);
  QpSolver solver = big_solver();
  QpResult r = solver.make_result();
  FailureLog log;
  for (int i = 0; i < count; ++i) {
    const std::uint64_t seed = case_seed(test_id, i);
    Rng rng(seed);
    const int n = rng.integer(1, 12);
    const int neq = rng.integer(0, std::min(4, n - 1));
    const int nrows = rng.integer(0, 37);
    const QpProblem p = make_infeasible(rng, n, neq, nrows);
    const Status s = solver.solve(p, r);
    if (s != Status::Infeasible || !r.x().isZero(0.0) || r.num_active != 0)
      log.fail(describe(identity_h ? "infeasible, H = I" : "infeasible", i, seed, p) + ": status " +
               rangeguard::to_string(s));
  }
  g_identity_hessian = false;
  EXPECT_EQ(log.failures, 0);
}

TEST(QpRandom, InfeasibleAreReportedInfeasible) { infeasible_cases(false, 13); }

void nearly_parallel_cases(bool identity_h, std::uint64_t test_id) {
  // Known-optimum problems plus near-copies (relative perturbation 1e-8..1e-4) of active rows and
  // equalities, all consistent at x*. The vertex is ill-conditioned, so rounding-level residuals
  // of dependent sides must not be reported as infeasibility. Accuracy of x degrades with the
  // conditioning (~1e-16 / perturbation, then amplified by the steps); the check is the status
  // (must be Solved), the KKT residuals to 1e-4 and x to 1e-4 (measured worst: ~1e-5).
  g_identity_hessian = identity_h;
  const int count = rangeguard_test::count(2000);
  double worst_kkt = 0.0, worst_dx = 0.0;
  int skipped_sides = 0;
  QpSolver solver = big_solver();
  QpResult r = solver.make_result();
  FailureLog log;
  for (int i = 0; i < count; ++i) {
    const std::uint64_t seed = case_seed(test_id, i);
    Rng rng(seed);
    const int n = rng.integer(2, 8);
    Constructed c = make_known_optimum(rng, n, rng.integer(0, std::min(3, n - 1)), rng.integer(1, 20));
    QpProblem& p = c.p;
    const int extra = rng.integer(1, 4);
    const int m0 = p.num_inequalities();
    p.C.conservativeResize(m0 + extra, n);
    p.l.conservativeResize(m0 + extra);
    p.u.conservativeResize(m0 + extra);
    for (int e = 0; e < extra; ++e) {
      const bool from_eq = p.num_equalities() > 0 && rng.chance(0.5);
      VectorXd row = from_eq ? VectorXd(p.A_eq.row(rng.integer(0, p.num_equalities() - 1)).transpose())
                             : VectorXd(p.C.row(rng.integer(0, m0 - 1)).transpose());
      row += std::pow(10.0, rng.uniform(-8.0, -4.0)) * row.norm() * rng.vec(n);
      const double v = row.dot(c.x_star);
      const int t = rng.integer(0, 2);  // zero multiplier: x* stays optimal
      p.C.row(m0 + e) = row.transpose();
      p.l[m0 + e] = t == 1 ? -kInf : v;
      p.u[m0 + e] = t == 0 ? kInf : v;
    }
    const std::string tag = describe(identity_h ? "nearly parallel, H = I" : "nearly parallel", i, seed, p);
    if (solver.solve(p, r) != Status::Solved) {
      log.fail(tag + ": status " + rangeguard::to_string(r.status));
      continue;
    }
    const Kkt k = kkt(p, r);
    const double residual = std::max({k.stationarity, k.primal, k.dual, k.complementarity});
    if (!(residual <= 1e-4)) log.fail(tag + ": KKT " + k.str());
    const double dx = (r.x() - c.x_star).lpNorm<Eigen::Infinity>() / (1.0 + c.x_star.lpNorm<Eigen::Infinity>());
    if (!(dx <= 1e-4)) log.fail(tag + ": |x - x*| " + std::to_string(dx));
    // Every inequality side holds to max(tol + rounding, the solver's reported dependent_slack)
    // (an l = u row, an equality, to 100 tol),
    // and that slack stays within its documented cap 1e-6 (1 + Σ|c_j x_j| / ‖c‖).
    for (int j = 0; j < p.num_inequalities(); ++j) {
      const double norm = p.C.row(j).norm();
      if (norm == 0.0) continue;  // an all-zero row (the known-optimum builder makes some)
      const double value = p.C.row(j).dot(r.x()) / norm;
      const double magnitude = (p.C.row(j).cwiseAbs() * r.x().cwiseAbs()).sum() / norm;
      const double dep = r.dependent_slack()(j);
      if (dep > 0.0) ++skipped_sides;
      if (!(dep >= 0.0 && dep <= std::max(1e-10 + 1e3 * n * 2.3e-16 * magnitude, 1e-6 * (1.0 + magnitude)) * (1 + 1e-12)))
        log.fail(tag + ": dependent_slack " + std::to_string(dep) + " beyond its cap");
      const double row_tol = p.l[j] == p.u[j] ? 1e-8 : 1e-10;  // l = u rows are equalities: 100 tol
      const double slack = std::max(row_tol + 1e3 * n * 2.3e-16 * (magnitude + std::abs(value)), dep);
      if (value < p.l[j] / norm - slack || value > p.u[j] / norm + slack)
        log.fail(tag + ": row " + std::to_string(j) + " violated beyond its reported slack");
    }
    worst_kkt = std::max(worst_kkt, residual);
    worst_dx = std::max(worst_dx, dx);
  }
  g_identity_hessian = false;
  EXPECT_EQ(log.failures, 0);
  EXPECT_GT(skipped_sides, 0) << "the cases no longer exercise dependent (skipped) sides";
  std::printf("[ info ] %d nearly parallel problems%s: worst KKT residual %.2e, worst |x - x*| %.2e, %d sides skipped "
              "as dependent\n", count, identity_h ? " (H = I)" : "", worst_kkt, worst_dx, skipped_sides);
}

TEST(QpRandom, NearlyParallelActiveRowsAreSolved) { nearly_parallel_cases(false, 17); }

TEST(QpRandom, WarmStartSameAnswerFewerIterations) {
  const int sequences = rangeguard_test::count(200);
  QpSettings warm_settings;
  warm_settings.warm_start = true;
  long cold_total = 0, warm_total = 0;
  int worse_steps = 0, steps = 0, worse_sequences = 0;
  FailureLog log;
  for (int sq = 0; sq < sequences; ++sq) {
    const std::uint64_t seed = case_seed(14, sq);
    Rng rng(seed);
    const int n = rng.integer(2, 9);
    const int nrows = rng.integer(n, 30);
    QpSolver cold(n, 0, nrows), warm(n, 0, nrows, warm_settings);
    QpResult rc = cold.make_result(), rw = warm.make_result();
    QpProblem p = make_random_feasible(rng, n, 0, nrows);
    long cold_seq = 0, warm_seq = 0;
    const VectorXd g0 = 3.0 * rng.vec(n), dg = 0.05 * rng.vec(n);
    for (int k = 0; k < 20; ++k) {
      p.g = g0 + k * dg + 0.01 * rng.vec(n);  // a slowly moving target, as in a control loop
      const Status sc = cold.solve(p, rc), sw = warm.solve(p, rw);
      ++steps;
      if (sc != Status::Solved || sw != Status::Solved) {
        log.fail("warm start sequence " + std::to_string(sq) + " step " + std::to_string(k) + ": not solved");
        continue;
      }
      if ((rc.x() - rw.x()).lpNorm<Eigen::Infinity>() > 1e-9 * (1 + rc.x().lpNorm<Eigen::Infinity>()))
        log.fail("warm start sequence " + std::to_string(sq) + " step " + std::to_string(k) + ": different x");
      cold_seq += rc.iterations;
      warm_seq += rw.iterations;
      worse_steps += rw.iterations > rc.iterations;
    }
    cold_total += cold_seq;
    warm_total += warm_seq;
    worse_sequences += warm_seq > cold_seq;
    // reset_warm_start() makes the next solve a cold one.
    warm.reset_warm_start();
    warm.solve(p, rw);
    cold.solve(p, rc);
    EXPECT_EQ(rw.iterations, rc.iterations);
  }
  EXPECT_EQ(log.failures, 0);
  // Per sequence the warm solver needs at most as many iterations as the cold one. A single solve
  // can occasionally need more (a remembered constraint that has to be dropped again).
  EXPECT_LE(warm_total, cold_total);
  EXPECT_EQ(worse_sequences, 0);
  EXPECT_LE(worse_steps, steps / 100);
  std::printf("[ info ] warm start: %ld iterations vs %ld cold over %d solves (%d sequences); %d solves and %d "
              "sequences needed more\n",
              warm_total, cold_total, steps, sequences, worse_steps, worse_sequences);
}

// ------------------------------------------------------------------------------------------------
// Real-time properties

TEST(QpSolver, SolveDoesNotAllocate) {
  QpSolver solver = big_solver();
  QpSettings ws;
  ws.warm_start = true;
  QpSolver warm_solver(14, 14, 48, ws);
  QpResult r = solver.make_result();
  std::vector<QpProblem> problems;
  Rng rng(case_seed(15, 0));
  for (int i = 0; i < 60; ++i) {
    const int n = rng.integer(1, 12), neq = rng.integer(0, std::min(4, n - 1)), nrows = rng.integer(0, 36);
    if (i % 3 == 0) problems.push_back(make_known_optimum(rng, n, neq, nrows).p);
    else if (i % 3 == 1) problems.push_back(make_random_feasible(rng, n, neq, nrows));
    else problems.push_back(make_infeasible(rng, n, neq, nrows));
  }
  QpProblem npd = problems[0];
  npd.H.setZero();
  problems.push_back(npd);
  QpProblem invalid = problems[1];
  invalid.g[0] = std::nan("");
  problems.push_back(invalid);
  std::vector<Status> statuses(problems.size() * 3);
  long allocations = 0;
  {
    rangeguard_test::AllocationCounter counter;
    for (int rep = 0; rep < 3; ++rep)
      for (size_t i = 0; i < problems.size(); ++i) {
        const QpProblem& p = problems[i];
        statuses[rep * problems.size() + i] =
            rep == 1 ? warm_solver.solve(p, r) : solver.solve(p.H, p.g, p.A_eq, p.b_eq, p.C, p.l, p.u, r);
      }
    allocations = counter.count();
  }
  EXPECT_EQ(allocations, 0);
  int solved = 0, infeasible = 0;
  for (Status s : statuses) {
    solved += s == Status::Solved;
    infeasible += s == Status::Infeasible;
  }
  EXPECT_GT(solved, 0);
  EXPECT_GT(infeasible, 0);
  // The counter works: an Eigen allocation is seen.
  rangeguard_test::AllocationCounter counter;
  VectorXd v = VectorXd::Ones(100);
  EXPECT_GT(counter.count(), 0);
  EXPECT_EQ(v.size(), 100);
}

// Solve times are measured by benchmarks/bench_filter.cpp, not asserted in unit tests.

}  // namespace

// ------------------------------------------------------------------------------------------------
// The H = I fast path (no factorization) and warm starts that begin from a wrong active set

namespace {

TEST(QpIdentity, AgainstBruteForceEnumeration) {
  const IdentityHessian identity;
  brute_force_cases(30, rangeguard_test::count(6000), "H = I, brute force");
}

// The cases that put the Gram-Schmidt updates of J1 at the rounding edge: nearly parallel active rows.
TEST(QpIdentity, NearlyParallelActiveRowsAreSolved) { nearly_parallel_cases(true, 35); }
TEST(QpIdentity, InfeasibleAreReportedInfeasible) { infeasible_cases(true, 36); }

TEST(QpIdentity, KnownOptimumAndKkt) {
  const IdentityHessian identity;
  const int count = rangeguard_test::count(6000);
  QpSolver solver = big_solver();
  QpResult r = solver.make_result();
  FailureLog log;
  for (int i = 0; i < count; ++i) {
    const std::uint64_t seed = case_seed(31, i);
    Rng rng(seed);
    const int n = rng.integer(1, 12);
    const int neq = rng.integer(0, std::min(4, n));
    const Constructed c = make_known_optimum(rng, n, neq, rng.integer(0, 40));
    Reference ref;
    ref.feasible = true;
    ref.x = c.x_star;
    ref.objective = objective(c.p, c.x_star);
    solver.solve(c.p, r);
    check_against_reference(c.p, ref, r, describe("H = I, known optimum", i, seed, c.p), log);
    // And a random feasible problem of the same size: KKT of the returned pair.
    const QpProblem q = make_random_feasible(rng, n, std::min(neq, n - 1), rng.integer(0, 40));
    const std::string tag = describe("H = I, random feasible", i, seed, q);
    if (solver.solve(q, r) != Status::Solved) log.fail(tag + ": status " + rangeguard::to_string(r.status));
    else if (!(kkt(q, r).worst() <= kTol)) log.fail(tag + ": KKT " + kkt(q, r).str());
  }
  EXPECT_EQ(log.failures, 0);
}

// The fast path against the factorizing path on the same minimizer: H = I, g and H = 2I, 2g (the
// objective doubled) have the same x; statuses, active sets and x must agree.
TEST(QpIdentity, SameAnswerAsTheFactorizingPath) {
  const IdentityHessian identity;
  const int count = rangeguard_test::count(6000);
  QpSolver solver = big_solver();
  QpResult r = solver.make_result(), r2 = solver.make_result();
  FailureLog log;
  int solved = 0;
  for (int i = 0; i < count; ++i) {
    const std::uint64_t seed = case_seed(32, i);
    Rng rng(seed);
    const int n = rng.integer(1, 12);
    const int neq = rng.integer(0, std::min(3, n - 1));
    const int nrows = rng.integer(0, 30);
    const QpProblem p = make_mixed(rng, n, neq, nrows);
    QpProblem p2 = p;
    p2.H *= 2.0;
    p2.g *= 2.0;
    const Status s1 = solver.solve(p, r), s2 = solver.solve(p2, r2);
    const std::string tag = describe("H = I vs 2I", i, seed, p);
    if (s1 != s2) {
      log.fail(tag + ": status " + rangeguard::to_string(s1) + " vs " + rangeguard::to_string(s2));
      continue;
    }
    if (s1 != Status::Solved) continue;
    ++solved;
    const double dx = (r.x() - r2.x()).lpNorm<Eigen::Infinity>() / (1.0 + r2.x().lpNorm<Eigen::Infinity>());
    if (!(dx <= 1e-9)) log.fail(tag + ": |x - x_2I| " + std::to_string(dx));
    if (!(std::abs(2.0 * r.objective - r2.objective) <= 1e-9 * (1.0 + std::abs(r2.objective))))
      log.fail(tag + ": objective");
  }
  EXPECT_EQ(log.failures, 0);
  EXPECT_GT(solved, count / 2);
}

// H = I is recognized exactly however it is stored: -0 off-diagonal entries (the byte comparison
// with I fails, the exact test accepts them) and a block of a larger matrix (outer stride > n) give
// the same bits as a plain contiguous I, on problems that take active-set steps. A subnormal
// off-diagonal entry is not the identity: that H takes the factorizing path, and its answer still
// agrees with H = I to rounding.
TEST(QpIdentity, RecognizedWithNegativeZerosAndStrides) {
  const int count = rangeguard_test::count(400);
  QpSolver solver = big_solver();
  QpResult r0 = solver.make_result(), r1 = solver.make_result(), r2 = solver.make_result(),
           r3 = solver.make_result();
  FailureLog log;
  int stepped = 0;
  auto same_bits = [](const QpResult& a, const QpResult& b) {
    return a.status == b.status && a.iterations == b.iterations && a.x() == b.x() && a.z() == b.z() &&
           a.y_eq() == b.y_eq() && a.active() == b.active();
  };
  for (int i = 0; i < count; ++i) {
    const std::uint64_t seed = case_seed(37, i);
    Rng rng(seed);
    const int n = rng.integer(2, 10);
    const QpProblem p = make_mixed(rng, n, rng.integer(0, std::min(3, n - 1)), rng.integer(1, 25));
    const std::string tag = describe("H = I stored differently", i, seed, p);
    MatrixXd I_signed = MatrixXd::Identity(n, n);
    I_signed(n - 1, 0) = -0.0;
    I_signed(0, n - 1) = -0.0;
    MatrixXd big = MatrixXd::Identity(n + 3, n + 3);
    const auto I_block = big.topLeftCorner(n, n);
    MatrixXd I_subnormal = MatrixXd::Identity(n, n);
    I_subnormal(1, 0) = I_subnormal(0, 1) = 4.9e-324;
    const Status s0 = solver.solve(MatrixXd::Identity(n, n), p.g, p.A_eq, p.b_eq, p.C, p.l, p.u, r0);
    solver.solve(I_signed, p.g, p.A_eq, p.b_eq, p.C, p.l, p.u, r1);
    solver.solve(I_block, p.g, p.A_eq, p.b_eq, p.C, p.l, p.u, r2);
    const Status s3 = solver.solve(I_subnormal, p.g, p.A_eq, p.b_eq, p.C, p.l, p.u, r3);
    if (!same_bits(r0, r1)) log.fail(tag + ": -0 entries give other bits than I");
    if (!same_bits(r0, r2)) log.fail(tag + ": a strided I gives other bits than I");
    if (s0 != s3) {
      log.fail(tag + ": subnormal off-diagonal: status " + rangeguard::to_string(s3) + " vs " + rangeguard::to_string(s0));
    } else if (s0 == Status::Solved) {
      stepped += r0.iterations > 0;
      const double dx = (r0.x() - r3.x()).lpNorm<Eigen::Infinity>() / (1.0 + r0.x().lpNorm<Eigen::Infinity>());
      if (!(dx <= 1e-9)) log.fail(tag + ": subnormal off-diagonal: |x - x_I| " + std::to_string(dx));
    }
  }
  EXPECT_EQ(log.failures, 0);
  EXPECT_GT(stepped, count / 4) << "the problems should take active-set steps";
}

// Warm start from an unrelated previous problem (a wrong active set, rows of the right count): the
// answer must still be the brute-force optimum, for general H and for H = I.
void warm_start_from_wrong_active_set(bool identity_h, std::uint64_t test_id) {
  g_identity_hessian = identity_h;
  const int count = rangeguard_test::count(3000);
  QpSettings ws;
  ws.warm_start = true;
  QpSolver warm = big_solver(ws);
  QpResult r = warm.make_result();
  FailureLog log;
  int warm_used = 0;
  for (int i = 0; i < count; ++i) {
    const std::uint64_t seed = case_seed(test_id, i);
    Rng rng(seed);
    const int n = rng.integer(1, 6);
    const int neq = rng.integer(0, std::min(2, n - 1));
    const int nrows = rng.integer(1, 6);
    // First an unrelated problem of the same sizes (its active set is stored), then the one checked.
    const QpProblem first = make_known_optimum(rng, n, neq, nrows).p;
    const QpProblem p = rng.chance(0.8) ? make_known_optimum(rng, n, neq, nrows).p
                                         : make_infeasible(rng, n, neq, std::min(nrows, 3));
    if (warm.solve(first, r) == Status::Solved && r.num_active > 0) ++warm_used;
    const Reference ref = brute_force(p);
    warm.solve(p, r);
    check_against_reference(p, ref, r, describe(identity_h ? "warm, wrong set, H = I" : "warm, wrong set", i, seed, p),
                            log);
  }
  g_identity_hessian = false;
  EXPECT_EQ(log.failures, 0);
  EXPECT_GT(warm_used, count / 4) << "the first problems should leave active sets to start from";
}

// A row active in one solve and free, (-inf, +inf), in the next: the warm start tries it first, and
// it must be neither chosen nor reported active. Then bounded again, it is active again.
TEST(QpWarmStart, RowFreedAfterItWasActive) {
  for (const double h : {1.0, 2.0}) {  // H = I (J1 form) and the factorizing path
    QpSettings ws;
    ws.warm_start = true;
    QpSolver solver(3, 0, 3, ws);
    QpResult r = solver.make_result();
    const MatrixXd H = h * MatrixXd::Identity(3, 3);
    VectorXd g(3);
    g << -2.0, 1.0, -0.5;  // unconstrained optimum -g / h
    MatrixXd C(3, 3);
    C << 1.0, 0.0, 0.0,  //
        1.0, 1.0, 0.0,   //
        0.0, 0.0, 1.0;
    VectorXd l(3), u(3);
    l << -kInf, -kInf, -kInf;
    u << 0.5, 10.0, 10.0;  // x0 <= 0.5 is active at the optimum
    const MatrixXd A0(0, 3);
    const VectorXd b0(0);
    ASSERT_EQ(solver.solve(H, g, A0, b0, C, l, u, r), Status::Solved);
    EXPECT_EQ(r.active()[0], 1);
    EXPECT_NEAR(r.x()[0], 0.5, 1e-14);
    u[0] = kInf;  // row 0 free now
    ASSERT_EQ(solver.solve(H, g, A0, b0, C, l, u, r), Status::Solved);
    const VectorXd x_free = -g / h;
    EXPECT_TRUE(r.x().isApprox(x_free, 1e-15)) << "h = " << h << ": x = " << r.x().transpose();
    EXPECT_EQ(r.iterations, 0);
    EXPECT_EQ(r.num_active, 0);
    EXPECT_TRUE(r.active().isZero()) << "h = " << h;
    EXPECT_TRUE(r.z().isZero(0.0)) << "h = " << h;
    u[0] = 0.5;
    ASSERT_EQ(solver.solve(H, g, A0, b0, C, l, u, r), Status::Solved);
    EXPECT_EQ(r.active()[0], 1);
    EXPECT_NEAR(r.x()[0], 0.5, 1e-14);
    EXPECT_NEAR(r.z()[0], h * (2.0 / h - 0.5), 1e-13);  // stationarity: h x0 + g0 + z0 = 0
  }
}

TEST(QpWarmStart, WrongPreviousActiveSetGeneralHessian) { warm_start_from_wrong_active_set(false, 33); }
TEST(QpWarmStart, WrongPreviousActiveSetIdentityHessian) { warm_start_from_wrong_active_set(true, 34); }

}  // namespace

// ------------------------------------------------------------------------------------------------
// Far unconstrained minima and ill-conditioned H: the active rows are refined to rounding

namespace {

/// The solver's answer checked against the exact optimum of its own active set: the KKT system of
/// the reported active rows (and every equality) solved in long double (stationarity rows divided by
/// max(1, |g|), so that multipliers of 1e9 leave no 1e-10 in the rows), verified in long double (every
/// row to 1e-12 of its scale plus the solver's feasibility tolerance, every inequality multiplier's sign
/// to 1e-12 of the largest). Returns
/// |x − x_ld|∞ / max(1, |x_ld|∞), or +inf when that active set is not optimal or the status not Solved.
double error_against_own_active_set(const QpProblem& p, const QpResult& r, std::string* why = nullptr) {
  using LMat = Eigen::Matrix<long double, Eigen::Dynamic, Eigen::Dynamic>;
  using LVec = Eigen::Matrix<long double, Eigen::Dynamic, 1>;
  if (r.status != Status::Solved) return kInf;
  const int n = p.num_variables(), neq = p.num_equalities(), nin = p.num_inequalities();
  std::vector<int> rows, sides;  // C rows and sides (+1 lower, -1 upper) in the active set
  for (int j = 0; j < nin; ++j)
    if (r.active()[j] != 0) {
      rows.push_back(j);
      sides.push_back(p.l[j] == p.u[j] ? 1 : -r.active()[j]);
    }
  const int q = neq + static_cast<int>(rows.size());
  if (q > n) return kInf;
  const long double s = std::max<long double>(1.0L, p.g.cwiseAbs().maxCoeff());
  LMat K = LMat::Zero(n + q, n + q), N(q, n);
  LVec rhs(n + q), b(q);
  for (int i = 0; i < neq; ++i) {
    N.row(i) = p.A_eq.row(i).cast<long double>();
    b[i] = p.b_eq[i];
  }
  for (std::size_t k = 0; k < rows.size(); ++k) {
    const int j = rows[k];
    N.row(neq + k) = sides[k] * p.C.row(j).cast<long double>();
    b[neq + k] = sides[k] > 0 ? static_cast<long double>(p.l[j]) : -static_cast<long double>(p.u[j]);
  }
  const LMat H = p.H.cast<long double>();
  const LVec g = p.g.cast<long double>();
  K.topLeftCorner(n, n) = H / s;
  K.topRightCorner(n, q) = -N.transpose();
  K.bottomLeftCorner(q, n) = N;
  rhs.head(n) = -g / s;
  rhs.tail(q) = b;
  const LVec sol = K.fullPivLu().solve(rhs);
  const LVec x = sol.head(n), mu = sol.tail(q) * s;
  const LVec stat = H * x + g - N.transpose() * mu;
  const long double scale = 1 + g.cwiseAbs().maxCoeff() + H.cwiseAbs().maxCoeff() * (1 + x.cwiseAbs().maxCoeff());
  if (!(stat.cwiseAbs().maxCoeff() <= 1e-12L * scale)) {
    if (why) *why = "stationarity " + std::to_string(static_cast<double>(stat.cwiseAbs().maxCoeff() / scale));
    return kInf;
  }
  for (int j = 0; j < nin; ++j) {
    const long double cx = p.C.row(j).cast<long double>().dot(x);
    const long double mag = p.C.row(j).cast<long double>().cwiseAbs().dot(x.cwiseAbs()) +
                            (std::isfinite(p.l[j]) ? std::abs(p.l[j]) : 0.0) +
                            (std::isfinite(p.u[j]) ? std::abs(p.u[j]) : 0.0);
    // inactive rows hold to the solver's feasibility_tolerance (per unit row): a row missed by less is
    // not added, and the exact optimum of the active set may then cross it by as much
    const long double allow = 1e-12L * mag + 1e-10L * p.C.row(j).norm();
    if (cx < static_cast<long double>(p.l[j]) - allow || cx > static_cast<long double>(p.u[j]) + allow) {
      if (why) *why = "row " + std::to_string(j) + " violated";
      return kInf;
    }
  }
  const long double mscale = 1 + (q > 0 ? mu.cwiseAbs().maxCoeff() : 0.0L);
  for (std::size_t k = 0; k < rows.size(); ++k)
    if (p.l[rows[k]] != p.u[rows[k]] && mu[neq + k] < -1e-12L * mscale) {
      if (why) *why = "multiplier " + std::to_string(static_cast<double>(mu[neq + k] / mscale));
      return kInf;
    }
  const VectorXd xd = x.cast<double>();
  return (r.x() - xd).lpNorm<Eigen::Infinity>() / std::max(1.0, xd.lpNorm<Eigen::Infinity>());
}

/// cond(H) = cond (eigenvalues log-spaced, random orientation, scale 10^U(-3,3)), the unconstrained
/// minimum at distance `ratio` in a random direction, up to 3 equalities and 1..5 general rows plus
/// up to 4 box rows, one- or two-sided, all satisfied by a point ~ N(0, I) (benchmarks/qp_robustness.py).
QpProblem ill_conditioned_qp(Rng& rng, double cond, double ratio) {
  const int n = rng.integer(2, 12);
  const Eigen::HouseholderQR<MatrixXd> qr(rng.mat(n, n));
  const MatrixXd Q = qr.householderQ();
  VectorXd eig(n);
  for (int i = 0; i < n; ++i) eig[i] = std::pow(cond, -static_cast<double>(i) / (n - 1));
  QpProblem p;
  p.H = Q * eig.asDiagonal() * Q.transpose() * std::pow(10.0, rng.uniform(-3.0, 3.0));
  p.H = 0.5 * (p.H + p.H.transpose()).eval();
  VectorXd d = rng.vec(n);
  p.g = -p.H * (ratio * d / d.norm());
  const VectorXd xf = rng.vec(n);
  const int neq = rng.chance(0.5) ? rng.integer(0, std::min(3, n - 1)) : 0;
  p.A_eq = rng.mat(neq, n);
  p.b_eq = p.A_eq * xf;
  const int m = rng.integer(1, 5), nbox = rng.integer(0, std::min(4, n));
  p.C = MatrixXd::Zero(m + nbox, n);
  for (int j = 0; j < m; ++j) p.C.row(j) = rng.vec(n).transpose() * std::pow(10.0, rng.uniform(-1.0, 1.0));
  std::vector<int> cols(n);
  for (int i = 0; i < n; ++i) cols[i] = i;
  std::shuffle(cols.begin(), cols.end(), rng.gen);
  for (int k = 0; k < nbox; ++k) p.C(m + k, cols[k]) = 1.0;
  const VectorXd cx = p.C * xf;
  p.l.resize(m + nbox);
  p.u.resize(m + nbox);
  for (int j = 0; j < m + nbox; ++j) {
    p.l[j] = cx[j] - rng.uniform(0.05, 2.0);
    p.u[j] = cx[j] + rng.uniform(0.05, 2.0);
    const double side = rng.uniform(0.0, 1.0);
    if (side < 0.35) p.l[j] = -kInf;
    else if (side < 0.7) p.u[j] = kInf;
  }
  return p;
}

}  // namespace

TEST(QpSolver, FarUnconstrainedMinimumOntoAnInequality) {
  // min ½·1e-7·x² − x s.t. x ≤ 0.3: x0 = 1e7, and the step onto the row leaves 1e7·eps ≈ 2e-9 of
  // rounding in it, 20 tolerances outside. Refined on the active set: x = 0.3, z = 1 − 3e-8. Before
  // the refinement covered active inequality sides this was NumericalError (as an equality: Solved).
  QpSolver solver(1, 1, 1);
  QpResult r = solver.make_result();
  QpProblem p;
  p.H = MatrixXd::Constant(1, 1, 1e-7);
  p.g = VectorXd::Constant(1, -1.0);
  p.A_eq.resize(0, 1);
  p.b_eq.resize(0);
  p.C = MatrixXd::Ones(1, 1);
  p.l = VectorXd::Constant(1, -kInf);
  p.u = VectorXd::Constant(1, 0.3);
  ASSERT_EQ(solver.solve(p, r), Status::Solved);
  EXPECT_NEAR(r.x()[0], 0.3, 1e-15);
  EXPECT_NEAR(r.z()[0], 1.0 - 3e-8, 1e-15);
  EXPECT_LE(kkt(p, r).worst(), 1e-14) << kkt(p, r).str();
  QpProblem e = p;  // the same row as an equality (A_eq), and the mirrored lower side
  e.A_eq = MatrixXd::Ones(1, 1);
  e.b_eq = VectorXd::Constant(1, 0.3);
  e.C.resize(0, 1);
  e.l.resize(0);
  e.u.resize(0);
  ASSERT_EQ(solver.solve(e, r), Status::Solved);
  EXPECT_NEAR(r.x()[0], 0.3, 1e-15);
  QpProblem m = p;
  m.g[0] = 1.0;
  m.l[0] = -0.3;
  m.u[0] = kInf;
  ASSERT_EQ(solver.solve(m, r), Status::Solved);
  EXPECT_NEAR(r.x()[0], -0.3, 1e-15);
  EXPECT_NEAR(r.z()[0], -(1.0 - 3e-8), 1e-15);
}

TEST(QpRandom, LargeRatioScalarQpsAreSolvedExactly) {
  // min ½hx² + gx s.t. l ≤ cx ≤ u, feasible by construction, |g/h| = 1e6 … 1e9, h = 10^U(-9, 1): the
  // answer is −g/h clamped to the row's interval, to 1e-12 relative (an active row is refined to 1e3 eps of its terms).
  const int count = rangeguard_test::count(4000);
  QpSolver solver(1, 0, 1);
  QpResult r = solver.make_result();
  int refused = 0, wrong = 0;
  FailureLog log;
  for (int i = 0; i < count; ++i) {
    Rng rng(case_seed(40, i));
    const double ratio = std::pow(10.0, rng.integer(6, 9));
    QpProblem p;
    const double h = std::pow(10.0, rng.uniform(-9.0, 1.0));
    p.H = MatrixXd::Constant(1, 1, h);
    p.g = VectorXd::Constant(1, (rng.chance(0.5) ? 1.0 : -1.0) * ratio * h);
    p.A_eq.resize(0, 1);
    p.b_eq.resize(0);
    const double c = (rng.chance(0.5) ? 1.0 : -1.0) * std::pow(10.0, rng.uniform(-2.0, 2.0));
    p.C = MatrixXd::Constant(1, 1, c);
    const double cx = c * rng.uniform(-1.0, 1.0), side = rng.uniform(0.0, 1.0);
    p.l = VectorXd::Constant(1, side < 0.35 ? -kInf : cx - rng.uniform(0.0, 2.0));
    p.u = VectorXd::Constant(1, side >= 0.35 && side < 0.7 ? kInf : cx + rng.uniform(0.0, 2.0));
    const double lo = c > 0 ? p.l[0] / c : p.u[0] / c, hi = c > 0 ? p.u[0] / c : p.l[0] / c;
    const double x_star = std::min(std::max(-p.g[0] / h, lo), hi);
    if (solver.solve(p, r) != Status::Solved) {
      ++refused;
      continue;
    }
    if (!(std::abs(r.x()[0] - x_star) <= 1e-12 * std::max(1.0, std::abs(x_star)))) {
      ++wrong;
      std::ostringstream os;
      os << describe("large ratio scalar", i, case_seed(40, i), p) << ": x " << r.x()[0] << " x* " << x_star
         << " h " << h << " g " << p.g[0] << " c " << c << " l " << p.l[0] << " u " << p.u[0];
      log.fail(os.str());
    }
  }
  EXPECT_EQ(wrong, 0);
  EXPECT_LE(refused, count / 1000) << refused << " of " << count << " refused";  // measured (default seed): 0
}

TEST(QpRandom, ConditionAndDistanceSweepAgainstLongDouble) {
  // cond(H) = 1 … 1e8, unconstrained minimum at |x0| = 1 … 1e9: every answer is checked against the
  // long-double solution of its own active set (verified optimal there) to 1e-7.
  const int count = rangeguard_test::count(100);
  QpSolver solver(12, 3, 9);
  QpResult r = solver.make_result();
  int cases = 0, refused = 0, off = 0;
  std::string misses;  // the first few, reported with the count (a few are allowed)
  for (double cond : {1.0, 1e2, 1e4, 1e6, 1e7, 1e8})
    for (double ratio : {1.0, 1e3, 1e6, 1e9})
      for (int i = 0; i < count; ++i, ++cases) {
        const std::uint64_t seed = case_seed(41, cases);
        Rng rng(seed);
        const QpProblem p = ill_conditioned_qp(rng, cond, ratio);
        if (solver.solve(p, r) != Status::Solved) {
          ++refused;
          continue;
        }
        std::string why;
        const double err = error_against_own_active_set(p, r, &why);
        if (!(err <= 1e-7)) {
          ++off;
          std::ostringstream os;
          os << describe("condition sweep", cases, seed, p) << " cond " << cond << " |x0| " << ratio << ": error "
             << err << " " << why << "\n";
          if (off <= 5) misses += os.str();
        }
      }
  // Measured (default seed): none refused; 1 of 2 400 (cond 1e8, |x0| 1e9) whose own active set's
  // long-double optimum crosses an inactive row by more than the tolerance (that optimum is then not
  // the problem's; the solver's x holds the row to 1e-10).
  EXPECT_LE(off, cases / 1000) << off << " of " << cases << ":\n" << misses;
  EXPECT_LE(refused, cases / 200) << refused << " of " << cases << " refused";
}

// QpSolveOptions::hessian_is_identity: the stated H = I gives bitwise the result of the detected one
// (H's entries are then not read: a NaN there changes nothing), and start_time moves the start of
// solve_time_us to the caller's clock read.
TEST(QpSolveOptions, StatedIdentityMatchesDetectedAndStartTimeIsUsed) {
  const int cases = rangeguard_test::count(500);
  int solved = 0;
  for (int i = 0; i < cases; ++i) {
    Rng rng(case_seed(41, i));
    const int n = rng.integer(1, 9), nin = rng.integer(0, 14);
    const MatrixXd I = MatrixXd::Identity(n, n);
    const VectorXd g = rng.vec(n);
    const MatrixXd C = rng.mat(nin, n);
    VectorXd l(nin), u(nin);
    for (int j = 0; j < nin; ++j) {
      l[j] = rng.chance(0.5) ? -kInf : rng.uniform(-2.0, 0.0);
      u[j] = rng.chance(0.2) ? kInf : rng.uniform(0.0, 2.0);
    }
    const MatrixXd Aeq(0, n);
    const VectorXd beq(0);
    QpSolver a(n, 0, nin), b(n, 0, nin);
    QpResult ra = a.make_result(), rb = b.make_result();
    const Status sa = a.solve(I, g, Aeq, beq, C, l, u, ra);
    MatrixXd H_nan = MatrixXd::Constant(n, n, std::numeric_limits<double>::quiet_NaN());
    rangeguard::QpSolveOptions options;
    options.hessian_is_identity = true;
    const Status sb = b.solve(H_nan, g, Aeq, beq, C, l, u, rb, options);
    ASSERT_EQ(sa, sb) << "case " << i;
    solved += sa == Status::Solved;
    EXPECT_EQ(ra.iterations, rb.iterations);
    EXPECT_EQ(0, std::memcmp(ra.x().data(), rb.x().data(), sizeof(double) * n)) << "case " << i;
    if (nin > 0) {
      EXPECT_EQ(0, std::memcmp(ra.z().data(), rb.z().data(), sizeof(double) * nin)) << "case " << i;
      EXPECT_TRUE(ra.active() == rb.active());
    }
    EXPECT_EQ(ra.objective, rb.objective);
  }
  EXPECT_GT(solved, cases / 2);

  QpSolver s(2, 0, 0);
  QpResult r = s.make_result();
  rangeguard::QpSolveOptions options;
  options.start_time = std::chrono::steady_clock::now() - std::chrono::milliseconds(50);
  ASSERT_EQ(s.solve(MatrixXd::Identity(2, 2), VectorXd::Ones(2), MatrixXd(0, 2), VectorXd(0), MatrixXd(0, 2),
                    VectorXd(0), VectorXd(0), r, options),
            Status::Solved);
  EXPECT_GE(r.solve_time_us, 50000.0);
  ASSERT_EQ(s.solve(MatrixXd::Identity(2, 2), VectorXd::Ones(2), MatrixXd(0, 2), VectorXd(0), MatrixXd(0, 2),
                    VectorXd(0), VectorXd(0), r),
            Status::Solved);
  EXPECT_LT(r.solve_time_us, 50000.0);
}

// QpSolveOptions::row_tolerance_factor: a row held to t · tol. Closed form: min ½‖x − (1e-11, 0.5)‖²
// s.t. x0 ≤ 0 violates the row by 1e-11 at the unconstrained minimum, within tol = 1e-10, so the
// default answer is that minimum; with t = 1e-3 the row is added and x = (0, 0.5) with z0 = 1e-11.
// Factors of 1 give bitwise the default's result; a factor outside (0, 1] is InvalidInput.
TEST(QpSolveOptions, RowToleranceFactorHoldsARowTighter) {
  QpSolver s(2, 0, 1);
  QpResult r = s.make_result();
  const MatrixXd I = MatrixXd::Identity(2, 2), C = (MatrixXd(1, 2) << 1.0, 0.0).finished();
  const VectorXd g = (VectorXd(2) << -1e-11, -0.5).finished(), l = VectorXd::Constant(1, -kInf), u = VectorXd::Zero(1);
  const MatrixXd Aeq(0, 2);
  const VectorXd beq(0);
  ASSERT_EQ(s.solve(I, g, Aeq, beq, C, l, u, r), Status::Solved);
  EXPECT_EQ(r.x()[0], 1e-11);
  EXPECT_EQ(r.num_active, 0);
  const double tight = 1e-3;
  rangeguard::QpSolveOptions options;
  options.row_tolerance_factor = &tight;
  ASSERT_EQ(s.solve(I, g, Aeq, beq, C, l, u, r, options), Status::Solved);
  EXPECT_LE(std::abs(r.x()[0]), 1e-25);
  EXPECT_EQ(r.x()[1], 0.5);
  EXPECT_EQ(r.num_active, 1);
  EXPECT_NEAR(r.z()[0], 1e-11, 1e-20);  // H x + g + Cᵀ z = 0: z0 = −(x0 + g0)
  for (const double bad : {0.0, -1.0, 2.0, std::numeric_limits<double>::quiet_NaN()}) {
    options.row_tolerance_factor = &bad;
    EXPECT_EQ(s.solve(I, g, Aeq, beq, C, l, u, r, options), Status::InvalidInput) << bad;
  }

  const int cases = rangeguard_test::count(500);
  for (int i = 0; i < cases; ++i) {
    Rng rng(case_seed(43, i));
    const int n = rng.integer(1, 9), nin = rng.integer(1, 14);
    const Constructed c = make_known_optimum(rng, n, 0, nin);
    const int rows = c.p.num_inequalities();
    const std::vector<double> ones(rows, 1.0);
    QpSolver a(n, 0, std::max(rows, 1)), b(n, 0, std::max(rows, 1));
    QpResult ra = a.make_result(), rb = b.make_result();
    const Status sa = a.solve(c.p, ra);
    options.row_tolerance_factor = ones.data();
    ASSERT_EQ(sa, b.solve(c.p, rb, options)) << "case " << i;
    EXPECT_EQ(ra.iterations, rb.iterations);
    EXPECT_EQ(0, std::memcmp(ra.x().data(), rb.x().data(), sizeof(double) * n)) << "case " << i;
    if (rows > 0) EXPECT_EQ(0, std::memcmp(ra.z().data(), rb.z().data(), sizeof(double) * rows)) << "case " << i;
  }
}

// Random factors down to 1e-8 on problems with known optima (degenerate rows, more active rows than
// variables, l = u rows): every answer is Solved, at the optimum and with the KKT conditions met,
// and each row holds to its t · tol per unit-normalised row plus rounding.
TEST(QpSolveOptions, RowToleranceFactorsKeepKnownOptima) {
  const int count = rangeguard_test::count(3000);
  QpSolver solver = big_solver();
  QpResult r = solver.make_result();
  FailureLog log;
  for (int i = 0; i < count; ++i) {
    const std::uint64_t seed = case_seed(44, i);
    Rng rng(seed);
    const int n = rng.integer(1, 12), neq = rng.integer(0, std::min(4, n));
    const Constructed c = make_known_optimum(rng, n, neq, rng.integer(1, 40));
    const int rows = c.p.num_inequalities();
    std::vector<double> factors(rows);
    for (double& t : factors) t = rng.chance(0.3) ? 1.0 : std::pow(10.0, rng.uniform(-4.0, 0.0));
    rangeguard::QpSolveOptions options;
    options.row_tolerance_factor = factors.data();
    solver.solve(c.p, r, options);
    Reference ref;
    ref.feasible = true;
    ref.x = c.x_star;
    ref.objective = objective(c.p, c.x_star);
    check_against_reference(c.p, ref, r, describe("known optimum, row tolerance factors", i, seed, c.p), log);
    if (r.status != Status::Solved) continue;
    for (int j = 0; j < rows; ++j) {
      const double norm = c.p.C.row(j).norm();
      if (norm == 0.0) continue;
      const double v = c.p.C.row(j).dot(r.x()), terms = (c.p.C.row(j).cwiseAbs() * r.x().cwiseAbs()).sum();
      // (a side skipped as dependent on the active rows holds to its reported dependent_slack instead)
      const double allowed = std::max(factors[j] * 1e-10 * norm + 1e4 * n * 2.2e-16 * terms,
                                      r.dependent_slack()(j) * norm * (1.0 + 1e-12));
      if (!(v >= c.p.l[j] - allowed && v <= c.p.u[j] + allowed)) {
        std::ostringstream os;
        os << std::setprecision(17) << "case " << i << " row " << j << ": " << v << " outside [" << c.p.l[j] << ", " << c.p.u[j] << "] by more than "
           << allowed << " (factor " << factors[j] << ")";
        log.fail(os.str());
      }
    }
  }
  EXPECT_EQ(log.failures, 0);
}

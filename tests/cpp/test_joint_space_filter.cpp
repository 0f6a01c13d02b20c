// Tests of the joint-space reformulation (paper eq. 37-38): agreement with the task-space
// filter on full-column-rank Jacobians, the singular Hessian JᵀWJ of a redundant arm, the
// regularized variant, and the per-step contract. QP references come from brute-force KKT
// enumeration written here (independent of the library's solver).
#include <gtest/gtest.h>

#include <Eigen/Dense>
#include <algorithm>
#include <cmath>
#include <functional>
#include <limits>
#include <memory>
#include <optional>
#include <random>
#include <sstream>
#include <stdexcept>
#include <string>
#include <vector>

#include "rangeguard/barriers.hpp"
#include "rangeguard/joint_space_filter.hpp"
#include "rangeguard/safety_filter.hpp"
#include "test_reference.hpp"
#include "test_scenario.hpp"
#include "test_support.hpp"

using Eigen::MatrixXd;
using Eigen::VectorXd;
using namespace rangeguard;
using rangeguard_test::random_matrix;
using rangeguard_test::random_vector;
using rangeguard_test::reference_qp;
using rangeguard_test::Scenario;
using rangeguard_test::add_random_barrier;
using rangeguard_test::expect_zero_fallback;

namespace {

constexpr double kInf = std::numeric_limits<double>::infinity();
constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();


double max_abs(const VectorXd& v) { return v.size() ? v.cwiseAbs().maxCoeff() : 0.0; }

Scenario random_scenario(std::mt19937_64& rng, int m, int n, bool weighted, bool limits) {
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  Scenario s;
  s.m = m;
  s.n = n;
  s.J = random_matrix(rng, m, n);
  s.x = random_vector(rng, m);
  s.u_nom = random_vector(rng, m, 2.0);
  if (weighted) {
    const MatrixXd A = random_matrix(rng, m, m);
    s.W = A * A.transpose() + 0.5 * MatrixXd::Identity(m, m);
  }
  if (limits) {
    s.qlim.resize(n);
    for (int i = 0; i < n; ++i) s.qlim(i) = 0.2 + 1.3 * unit(rng);
  }
  s.G.resize(0, m);
  const int nb = std::uniform_int_distribution<int>(0, 3)(rng);
  for (int i = 0; i < nb; ++i) add_random_barrier(s, rng);
  return s;
}

template <class S>
S settings_for(const Scenario& s) {
  S st;
  st.task_dim = s.m;
  st.joint_dim = s.n;
  st.weight = s.W;
  st.joint_velocity_limit = s.qlim;
  return st;
}

/// Joint-space reference: H = JᵀWJ + λI, g = −JᵀW u_nom, rows −G J q̇ ≤ κh and |q̇| ≤ q̇_lim.
std::optional<VectorXd> reference_qdot(const Scenario& s, double lambda) {
  const MatrixXd W = s.weight();
  const MatrixXd H = s.J.transpose() * W * s.J + lambda * MatrixXd::Identity(s.n, s.n);
  const VectorXd g = -s.J.transpose() * W * s.u_nom;
  const int nb = static_cast<int>(s.h.size()), nl = static_cast<int>(s.qlim.size());
  MatrixXd C(nb + nl, s.n);
  VectorXd l(nb + nl), u(nb + nl);
  for (int i = 0; i < nb; ++i) {
    C.row(i) = s.G.row(i) * s.J;  // ∂h/∂x J q̇ ≥ −κh
    l(i) = -s.kappa(i) * s.h(i);
    u(i) = kInf;
  }
  if (nl > 0) {
    C.bottomRows(nl) = MatrixXd::Identity(s.n, s.n);
    l.tail(nl) = -s.qlim;
    u.tail(nl) = s.qlim;
  }
  QpProblem p;
  p.H = H;
  p.g = g;
  p.A_eq.resize(0, s.n);
  p.b_eq.resize(0);
  p.C = C;
  p.l = l;
  p.u = u;
  return reference_qp(p);
}

std::string describe(const Scenario& s) {
  std::ostringstream os;
  os << "m=" << s.m << " n=" << s.n << " barrier rows=" << s.h.size() << " limits=" << (s.qlim.size() > 0)
     << " weighted=" << (s.W.size() > 0) << "\nJ=\n"
     << s.J << "\nu_nom=" << s.u_nom.transpose();
  return os.str();
}



}  // namespace

TEST(JointSpaceFilter, FullColumnRankMatchesTaskSpaceFilter) {
  // m ≥ n and rank J = n: q̇ ↦ J q̇ is a bijection onto range(J), so (37) and (9) give the same
  // executed task velocity.
  std::mt19937_64 rng(rangeguard_test::seed());
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  int active = 0;
  for (int c = 0; c < rangeguard_test::count(300); ++c) {
    const int n = std::uniform_int_distribution<int>(1, 4)(rng);
    const int m = n + std::uniform_int_distribution<int>(0, 3)(rng);
    const Scenario s = random_scenario(rng, m, n, unit(rng) < 0.5, unit(rng) < 0.6);
    SCOPED_TRACE("case " + std::to_string(c) + ": " + describe(s));
    const double scale = std::max(1.0, s.u_nom.norm());

    JointSpaceFilter js(settings_for<JointSpaceFilterSettings>(s), s.barriers);
    FilterOutput jo = js.make_output();
    ASSERT_EQ(js.filter(s.J, s.x, s.u_nom, jo), Status::Solved);
    EXPECT_EQ(jo.status, Status::Solved);
    EXPECT_EQ(jo.rank, -1);  // no SVD in joint space
    EXPECT_EQ(jo.sigma_min, 0.0);

    for (FeasibilityMode mode : {FeasibilityMode::RangeSpace, FeasibilityMode::Equality}) {
      auto st = settings_for<SafetyFilterSettings>(s);
      st.mode = mode;
      SafetyFilter ts(st, s.barriers);
      FilterOutput to = ts.make_output();
      ASSERT_EQ(ts.filter(s.J, s.x, s.u_nom, to), Status::Solved);
      EXPECT_LE((jo.u_exec - to.u_exec).norm(), 1e-7 * scale) << to_string(mode);
      EXPECT_LE((jo.qdot - to.qdot).norm(), 1e-7 * scale * std::max(1.0, 1.0 / to.sigma_min)) << to_string(mode);
      EXPECT_NEAR(jo.qp_cost, to.qp_cost, 1e-7 * scale * scale);
    }

    // Independent reference in q̇.
    const auto qref = reference_qdot(s, 0.0);
    ASSERT_TRUE(qref.has_value());
    Eigen::JacobiSVD<MatrixXd> svd(s.J);
    const double cond = svd.singularValues()(0) / svd.singularValues()(n - 1);
    EXPECT_LE((jo.qdot - *qref).norm(), 1e-8 * scale * cond * cond) << "qdot=" << jo.qdot.transpose()
                                                                     << " ref=" << qref->transpose();
    // Reported quantities: u = u_exec = J q̇, ḣ = ∂h/∂x u_exec, qp_cost = ½‖u − u_nom‖²_W.
    EXPECT_LE((jo.u - s.J * jo.qdot).norm(), 1e-12 * scale * (1.0 + s.J.norm()));
    EXPECT_EQ(jo.u, jo.u_exec);
    EXPECT_LE(max_abs(jo.h - s.h), 1e-10 * (1.0 + max_abs(s.h)));
    if (s.h.size() > 0) {
      EXPECT_LE((jo.hdot - s.G * jo.u_exec).norm(), 1e-10 * scale * (1.0 + s.G.norm()));
      for (int i = 0; i < s.h.size(); ++i) {
        EXPECT_GE(jo.hdot(i) + s.kappa(i) * s.h(i), -1e-8 * scale * (1.0 + s.G.row(i).norm()));
        active += jo.barrier_active(i);
      }
    }
    const VectorXd e = jo.u - s.u_nom;
    EXPECT_NEAR(jo.qp_cost, 0.5 * e.dot(s.weight() * e), 1e-10 * (1.0 + e.squaredNorm()));
    if (s.qlim.size() > 0) EXPECT_LE((jo.qdot.cwiseAbs() - s.qlim).maxCoeff(), 1e-9);
  }
  EXPECT_GT(active, 0);
}

TEST(JointSpaceFilter, RedundantArmUnregularizedIsNotPositiveDefinite) {
  // 6 x 7 (redundant arm on a 6-D task): JᵀWJ has rank 6 < 7 (paper IV-F).
  std::mt19937_64 rng(rangeguard_test::seed() + 1);
  for (int c = 0; c < rangeguard_test::count(50); ++c) {
    Scenario s = random_scenario(rng, 6, 7, c % 2 == 1, c % 3 != 0);
    JointSpaceFilter js(settings_for<JointSpaceFilterSettings>(s), s.barriers);
    FilterOutput out = js.make_output();
    EXPECT_EQ(js.filter(s.J, s.x, s.u_nom, out), Status::NotPositiveDefinite) << "case " << c;
    expect_zero_fallback(out, Status::NotPositiveDefinite);
    // The task-space filter has no such problem on the same data.
    SafetyFilter ts(settings_for<SafetyFilterSettings>(s), s.barriers);
    FilterOutput to = ts.make_output();
    EXPECT_EQ(ts.filter(s.J, s.x, s.u_nom, to), Status::Solved);
  }
  // Also an underactuated but rank-deficient J (m > n, repeated column): rank 2 < n = 3.
  MatrixXd J = random_matrix(rng, 5, 3);
  J.col(2) = J.col(0);
  JointSpaceFilterSettings st;
  st.task_dim = 5;
  st.joint_dim = 3;
  JointSpaceFilter js(st);
  FilterOutput out = js.make_output();
  EXPECT_EQ(js.filter(J, VectorXd::Zero(5), VectorXd::Ones(5), out), Status::NotPositiveDefinite);
  expect_zero_fallback(out, Status::NotPositiveDefinite);
}

TEST(JointSpaceFilter, RegularizedRedundantArm) {
  std::mt19937_64 rng(rangeguard_test::seed() + 2);
  int active = 0;
  for (int c = 0; c < rangeguard_test::count(100); ++c) {
    const Scenario s = random_scenario(rng, 6, 7, c % 2 == 1, c % 3 != 0);
    SCOPED_TRACE("case " + std::to_string(c) + ": " + describe(s));
    const double lambda = c % 4 == 0 ? 1e-6 : 1e-2;
    auto st = settings_for<JointSpaceFilterSettings>(s);
    st.regularization = lambda;
    JointSpaceFilter js(st, s.barriers);
    FilterOutput out = js.make_output();
    ASSERT_EQ(js.filter(s.J, s.x, s.u_nom, out), Status::SolvedRegularized);
    EXPECT_EQ(out.status, Status::SolvedRegularized);
    EXPECT_TRUE(is_success(out.status));
    const double scale = std::max(1.0, s.u_nom.norm());
    // Constraints hold for the executed velocity.
    EXPECT_LE((out.u_exec - s.J * out.qdot).norm(), 1e-12 * scale * (1.0 + s.J.norm()));
    for (int i = 0; i < s.h.size(); ++i) {
      EXPECT_GE(out.hdot(i) + s.kappa(i) * s.h(i), -1e-8 * scale * (1.0 + s.G.row(i).norm())) << "row " << i;
      active += out.barrier_active(i);
    }
    if (s.qlim.size() > 0) EXPECT_LE((out.qdot.cwiseAbs() - s.qlim).maxCoeff(), 1e-9);
    // And q̇ is the regularized QP's minimizer.
    if (lambda >= 1e-2) {
      const auto qref = reference_qdot(s, lambda);
      ASSERT_TRUE(qref.has_value());
      EXPECT_LE((out.qdot - *qref).norm(), 1e-7 * scale) << "qdot=" << out.qdot.transpose()
                                                          << " ref=" << qref->transpose();
    }
  }
  EXPECT_GT(active, 0);
}

TEST(JointSpaceFilter, BuildProblem) {
  std::mt19937_64 rng(rangeguard_test::seed() + 3);
  const Scenario s = random_scenario(rng, 5, 4, true, true);
  auto st = settings_for<JointSpaceFilterSettings>(s);
  st.regularization = 0.25;
  JointSpaceFilter js(st, s.barriers);
  const QpProblem p = js.build_problem(s.J, s.x, s.u_nom);
  const int nb = static_cast<int>(s.h.size());
  ASSERT_EQ(p.num_variables(), 4);
  ASSERT_EQ(p.num_equalities(), 0);
  ASSERT_EQ(p.num_inequalities(), nb + 4);
  EXPECT_LE((p.H - (s.J.transpose() * s.W * s.J + 0.25 * MatrixXd::Identity(4, 4))).norm(), 1e-10 * s.W.norm());
  EXPECT_LE((p.g + s.J.transpose() * s.W * s.u_nom).norm(), 1e-10 * s.W.norm() * (1.0 + s.u_nom.norm()));
  for (int i = 0; i < nb; ++i) {
    EXPECT_LE((p.C.row(i) + s.G.row(i) * s.J).norm(), 1e-10 * (1.0 + s.G.row(i).norm()));
    EXPECT_NEAR(p.u(i), s.kappa(i) * s.h(i), 1e-12);
    EXPECT_EQ(p.l(i), -kInf);
  }
  EXPECT_EQ(p.C.bottomRows(4), MatrixXd::Identity(4, 4));
  EXPECT_EQ(p.l.tail(4), -s.qlim);
  EXPECT_EQ(p.u.tail(4), s.qlim);
  EXPECT_THROW(js.build_problem(s.J.leftCols(3), s.x, s.u_nom), std::invalid_argument);
}

TEST(JointSpaceFilter, InvalidInputAndInfeasibleGiveZeroFallback) {
  std::mt19937_64 rng(rangeguard_test::seed() + 4);
  const int m = 3, n = 3;
  const MatrixXd J = MatrixXd::Identity(m, n) + 0.1 * random_matrix(rng, m, n);
  const VectorXd x = VectorXd::Zero(m);
  const VectorXd u_nom = random_vector(rng, m);
  auto wall = std::make_shared<HalfSpace>(Eigen::Vector3d(1.0, 0.0, 0.0), -1.0, 1.0);  // h = 1
  JointSpaceFilterSettings st;
  st.task_dim = m;
  st.joint_dim = n;
  st.joint_velocity_limit = VectorXd::Constant(n, 0.5);
  JointSpaceFilter js(st, {wall});
  FilterOutput out = js.make_output();
  auto check = [&](const Eigen::Ref<const MatrixXd>& Jb, const Eigen::Ref<const VectorXd>& xb,
                   const Eigen::Ref<const VectorXd>& ub, const char* what) {
    ASSERT_EQ(js.filter(J, x, u_nom, out), Status::Solved) << what;
    ASSERT_GT(out.u.norm(), 0.0);
    EXPECT_EQ(js.filter(Jb, xb, ub, out), Status::InvalidInput) << what;
    expect_zero_fallback(out, Status::InvalidInput);
  };
  for (double bad : {kNaN, kInf}) {
    MatrixXd Jb = J;
    Jb(1, 1) = bad;
    check(Jb, x, u_nom, "J");
    VectorXd xb = x;
    xb(2) = bad;
    check(J, xb, u_nom, "x");
    VectorXd ub = u_nom;
    ub(0) = -bad;
    check(J, x, ub, "u_nom");
  }
  check(MatrixXd::Identity(m, n + 1), x, u_nom, "J size");
  check(J, VectorXd::Zero(m + 1), u_nom, "x size");
  check(J, x, VectorXd::Zero(m - 1), "u_nom size");

  // Infeasible: wall x0 ≥ 1 at x = 0 (h = −1) needs ẋ0 ≥ 1 but |q̇| ≤ 0.5 with J = I.
  auto far_wall = std::make_shared<HalfSpace>(Eigen::Vector3d(1.0, 0.0, 0.0), 1.0, 1.0);
  JointSpaceFilter inf(st, {far_wall});
  FilterOutput io = inf.make_output();
  ASSERT_EQ(inf.filter(MatrixXd::Identity(3, 3), Eigen::Vector3d(2.0, 0.0, 0.0), u_nom, io), Status::Solved);
  EXPECT_EQ(inf.filter(MatrixXd::Identity(3, 3), x, u_nom, io), Status::Infeasible);
  expect_zero_fallback(io, Status::Infeasible);
}

TEST(JointSpaceFilter, FilterDoesNotAllocate) {
  std::mt19937_64 rng(rangeguard_test::seed() + 5);
  const int m = 6, n = 7;
  const VectorXd x = 0.1 * random_vector(rng, m);
  const VectorXd u_nom = random_vector(rng, m);
  const VectorXd a = random_vector(rng, m);
  std::vector<BarrierPtr> barriers{
      std::make_shared<SphereObstacle>(Eigen::Vector3d(x.head(3) + Eigen::Vector3d(0.3, 0.0, 0.0)), 0.2, 2.0),
      std::make_shared<HalfSpace>(Eigen::Vector3d(0.0, 1.0, 1.0), x(4) + x(5) - 0.05, 3.0, 3),
      std::make_shared<GeneralInequality>(
          [a](const Eigen::Ref<const VectorXd>&, GradientRef g) {
            g = a;
            return 0.2;
          },
          m, 1.0),
      std::make_shared<RelaxedEquality>(
          [](const Eigen::Ref<const VectorXd>& xx, GradientRef g) {
            g.setZero();
            g(5) = 1.0;
            return 0.0 * xx(5);
          },
          m, 0.01, 5.0)};
  std::vector<MatrixXd> Js{random_matrix(rng, m, n), random_matrix(rng, m, n), MatrixXd::Zero(m, n)};
  MatrixXd bad = Js[0];
  bad(3, 3) = kNaN;
  Js.push_back(bad);
  const MatrixXd A = random_matrix(rng, m, m);
  for (double lambda : {0.0, 1e-3}) {
    for (bool weighted : {false, true}) {
      JointSpaceFilterSettings st;
      st.task_dim = m;
      st.joint_dim = n;
      st.regularization = lambda;
      st.joint_velocity_limit = VectorXd::Constant(n, 0.7);
      if (weighted) st.weight = A * A.transpose() + MatrixXd::Identity(m, m);
      JointSpaceFilter js(st, barriers);
      FilterOutput out = js.make_output();
      std::vector<Status> statuses;
      statuses.reserve(16);
      long allocations = 0;
      {
        rangeguard_test::AllocationCounter counter;
        for (int rep = 0; rep < 2; ++rep)
          for (const MatrixXd& J : Js) statuses.push_back(js.filter(J, x, u_nom, out));
        allocations = counter.count();
      }
      EXPECT_EQ(allocations, 0) << "lambda=" << lambda << " weighted=" << weighted;
      EXPECT_EQ(statuses[0], lambda > 0 ? Status::SolvedRegularized : Status::NotPositiveDefinite);
      EXPECT_EQ(statuses[3], Status::InvalidInput);
    }
  }
}

TEST(JointSpaceFilter, ConfigurationErrorsThrow) {
  auto base = [] {
    JointSpaceFilterSettings st;
    st.task_dim = 3;
    st.joint_dim = 2;
    return st;
  };
  {
    auto st = base();
    st.regularization = -1e-3;
    EXPECT_INVALID(JointSpaceFilter f(st), "regularization");
    st.regularization = kNaN;
    EXPECT_INVALID(JointSpaceFilter f(st), "regularization");
    st.regularization = kInf;
    EXPECT_INVALID(JointSpaceFilter f(st), "regularization");
    st.regularization = 0.0;
    EXPECT_NO_THROW(JointSpaceFilter f(st));
  }
  {
    auto st = base();
    st.task_dim = 0;
    EXPECT_INVALID(JointSpaceFilter f(st), "task_dim");
    st = base();
    st.weight = MatrixXd::Identity(2, 2);
    EXPECT_INVALID(JointSpaceFilter f(st), "weight");
    st.weight = -MatrixXd::Identity(3, 3);
    EXPECT_INVALID(JointSpaceFilter f(st), "positive definite");
    st = base();
    st.joint_velocity_limit = Eigen::Vector3d(1.0, 1.0, 1.0);
    EXPECT_INVALID(JointSpaceFilter f(st), "joint_velocity_limit");
    st.joint_velocity_limit = Eigen::Vector2d(1.0, 0.0);
    EXPECT_INVALID(JointSpaceFilter f(st), "joint_velocity_limit");
  }
  {
    auto st = base();
    st.dt = 0.1;  // 1/dt = 10
    auto hot = std::make_shared<HalfSpace>(Eigen::Vector3d::UnitZ(), 0.0, 11.0);
    EXPECT_INVALID(JointSpaceFilter f(st, {hot}), "1/dt");
    st.allow_kappa_above_sample_bound = true;
    EXPECT_NO_THROW(JointSpaceFilter f(st, {hot}));
    auto wide = std::make_shared<HalfSpace>(Eigen::Vector3d::UnitZ(), 0.0, 1.0, 2);
    EXPECT_INVALID(JointSpaceFilter f(st, {wide}), "task_dim");
  }
}

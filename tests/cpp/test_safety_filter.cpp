// Tests of the task-space safety filter (paper eqs. 9-18, 25-30, 35).
//
// References are independent of the library's SVD and QP solver: Jacobian ranges from a
// column-pivoting Householder QR, pseudoinverses from that QR (J = B R, J† = Rᵀ(RRᵀ)⁻¹Bᵀ),
// barrier values and gradients from their closed forms, and QP solutions from brute-force
// enumeration of the KKT conditions over linearly independent active sets.
#include <gtest/gtest.h>

#include <Eigen/Dense>
#include <Eigen/QR>
#include <algorithm>
#include <cmath>
#include <functional>
#include <sstream>
#include <limits>
#include <memory>
#include <optional>
#include <random>
#include <stdexcept>
#include <string>
#include <vector>

#include "rangeguard/barriers.hpp"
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
constexpr FeasibilityMode kAllModes[] = {FeasibilityMode::None, FeasibilityMode::NullspacePair,
                                         FeasibilityMode::Equality, FeasibilityMode::RangeSpace};
constexpr FeasibilityMode kFeasibleModes[] = {FeasibilityMode::NullspacePair, FeasibilityMode::Equality,
                                              FeasibilityMode::RangeSpace};

// ---------------------------------------------------------------------------------------------
// Random scenarios with closed-form barrier data.
// ---------------------------------------------------------------------------------------------

enum class JKind { FullColumnRank, RepeatedColumns, FullRowRank };

Scenario random_scenario(std::mt19937_64& rng, JKind kind, bool weighted, bool limits, int max_barriers = 3) {
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  Scenario s;
  switch (kind) {
    case JKind::FullColumnRank: {  // underactuated: m > n = rank
      s.n = std::uniform_int_distribution<int>(1, 3)(rng);
      s.m = s.n + std::uniform_int_distribution<int>(1, 3)(rng);
      s.J = random_matrix(rng, s.m, s.n);
      s.expected_rank = s.n;
      break;
    }
    case JKind::RepeatedColumns: {  // rank k < m with exactly repeated columns (n may exceed m)
      const int k = std::uniform_int_distribution<int>(1, 3)(rng);
      s.m = k + std::uniform_int_distribution<int>(1, 2)(rng);
      s.n = k + std::uniform_int_distribution<int>(1, 2)(rng);
      const MatrixXd base = random_matrix(rng, s.m, k);
      s.J.resize(s.m, s.n);
      std::vector<int> cols;
      for (int j = 0; j < s.n; ++j) cols.push_back(j < k ? j : std::uniform_int_distribution<int>(0, k - 1)(rng));
      std::shuffle(cols.begin(), cols.end(), rng);
      for (int j = 0; j < s.n; ++j) s.J.col(j) = base.col(cols[j]);
      s.expected_rank = k;
      break;
    }
    case JKind::FullRowRank: {  // m ≤ n: every u is feasible
      s.m = std::uniform_int_distribution<int>(1, 3)(rng);
      s.n = s.m + std::uniform_int_distribution<int>(0, 2)(rng);
      s.J = random_matrix(rng, s.m, s.n);
      s.expected_rank = s.m;
      break;
    }
  }
  s.x = random_vector(rng, s.m);
  s.u_nom = random_vector(rng, s.m, 2.0);
  if (weighted) {
    const MatrixXd A = random_matrix(rng, s.m, s.m);
    s.W = A * A.transpose() + 0.5 * MatrixXd::Identity(s.m, s.m);
  }
  if (limits) {
    s.qlim.resize(s.n);
    for (int i = 0; i < s.n; ++i) s.qlim(i) = 0.2 + 1.3 * unit(rng);
  }
  s.G.resize(0, s.m);
  const int nb = std::uniform_int_distribution<int>(0, max_barriers)(rng);
  for (int i = 0; i < nb; ++i) add_random_barrier(s, rng);
  return s;
}

SafetyFilterSettings settings_for(const Scenario& s, FeasibilityMode mode) {
  SafetyFilterSettings st;
  st.task_dim = s.m;
  st.joint_dim = s.n;
  st.weight = s.W;
  st.joint_velocity_limit = s.qlim;
  st.mode = mode;
  return st;
}

/// Independent pseudoinverse and orthonormal range basis of J.
struct RefBasis {
  MatrixXd pinv, B;
  int rank = 0;
};
RefBasis reference_basis(const MatrixXd& J) {
  RefBasis rb;
  Eigen::ColPivHouseholderQR<MatrixXd> qr(J);
  qr.setThreshold(1e-9);
  rb.rank = static_cast<int>(qr.rank());
  const MatrixXd Q = qr.householderQ() * MatrixXd::Identity(J.rows(), J.rows());
  rb.B = Q.leftCols(rb.rank);
  // J = B R with R = Bᵀ J of full row rank, so J† = R† Bᵀ = Rᵀ (R Rᵀ)⁻¹ Bᵀ.
  const MatrixXd R = rb.B.transpose() * J;
  rb.pinv = R.transpose() * (R * R.transpose()).ldlt().solve(rb.B.transpose());
  return rb;
}

/// The filter QP (paper eq. 9) written in w with u = B w (feasible modes) or in u (B = I, mode None).
QpProblem reference_problem(const Scenario& s, const MatrixXd& B, const MatrixXd& pinv) {
  const MatrixXd W = s.weight();
  const int nb = static_cast<int>(s.h.size()), nl = static_cast<int>(s.qlim.size());
  QpProblem p;
  p.H = B.transpose() * W * B;
  p.g = -B.transpose() * W * s.u_nom;
  p.A_eq.resize(0, B.cols());
  p.b_eq.resize(0);
  p.C.resize(nb + nl, B.cols());
  p.l.resize(nb + nl);
  p.u.resize(nb + nl);
  for (int i = 0; i < nb; ++i) {  // ∂h/∂x u + κ h ≥ 0
    p.C.row(i) = s.G.row(i) * B;
    p.l(i) = -s.kappa(i) * s.h(i);
    p.u(i) = kInf;
  }
  if (nl > 0) {
    p.C.bottomRows(nl) = pinv * B;
    p.l.tail(nl) = -s.qlim;
    p.u.tail(nl) = s.qlim;
  }
  return p;
}

VectorXd reference_u(const Scenario& s, bool feasibility) {
  const RefBasis rb = reference_basis(s.J);
  const MatrixXd B = feasibility ? rb.B : MatrixXd(MatrixXd::Identity(s.m, s.m));
  const auto w = reference_qp(reference_problem(s, B, rb.pinv));
  EXPECT_TRUE(w.has_value()) << "reference QP infeasible (should not happen with h >= 0)";
  return w ? VectorXd(B * *w) : VectorXd(VectorXd::Zero(s.m));
}

double max_abs(const VectorXd& v) { return v.size() ? v.cwiseAbs().maxCoeff() : 0.0; }

double scale_of(const Scenario& s) { return std::max(1.0, s.u_nom.norm()); }

std::string describe(const Scenario& s) {
  std::ostringstream os;
  os << "m=" << s.m << " n=" << s.n << " rank=" << s.expected_rank << " barrier rows=" << s.h.size()
     << " limits=" << (s.qlim.size() > 0) << " weighted=" << (s.W.size() > 0) << "\nJ=\n"
     << s.J << "\nx=" << s.x.transpose() << "\nu_nom=" << s.u_nom.transpose();
  return os.str();
}


// Paper Example 1: J = (−1, 1)ᵀ, ∂h/∂x = (1, 0), α(h) = 0.1, u_nom = (0, 1).
MatrixXd example1_J() {
  MatrixXd J(2, 1);
  J << -1.0, 1.0;
  return J;
}

}  // namespace

// =============================================================================================
// Paper Example 1
// =============================================================================================

class Example1 : public ::testing::TestWithParam<int> {};

TEST_P(Example1, ThroughSafetyFilter) {
  // Barrier variant 0: half-space x0 ≥ −0.1 at x = 0 with κ = 1 (κh = 0.1).
  // Barrier variant 1: general inequality c(x) = 0.05 + x0 with κ = 2 (κc = 0.1).
  std::vector<BarrierPtr> barriers;
  if (GetParam() == 0) {
    barriers.push_back(std::make_shared<HalfSpace>(Eigen::Vector2d(1.0, 0.0), -0.1, 1.0));
  } else {
    barriers.push_back(std::make_shared<GeneralInequality>(
        [](const Eigen::Ref<const VectorXd>& x, GradientRef g) {
          g(0) = 1.0;
          g(1) = 0.0;
          return 0.05 + x(0);
        },
        2, 2.0));
  }
  const MatrixXd J = example1_J();
  const Eigen::Vector2d x(0.0, 0.0), u_nom(0.0, 1.0);
  for (FeasibilityMode mode : kAllModes) {
    SCOPED_TRACE(to_string(mode));
    SafetyFilterSettings st;
    st.task_dim = 2;
    st.joint_dim = 1;
    st.mode = mode;
    SafetyFilter f(st, barriers);
    FilterOutput out = f.make_output();
    ASSERT_EQ(f.filter(J, x, u_nom, out), Status::Solved);
    EXPECT_EQ(out.status, Status::Solved);
    EXPECT_EQ(out.rank, 1);
    EXPECT_NEAR(out.sigma_min, std::sqrt(2.0), 1e-14);
    ASSERT_EQ(out.h.size(), 1);
    EXPECT_NEAR(GetParam() == 0 ? out.h(0) : 2.0 * out.h(0), 0.1, 1e-15);  // κh = 0.1
    if (mode == FeasibilityMode::None) {
      // û = u_nom, q̇ = J†û = 0.5, u_exec = (−0.5, 0.5): the executed motion violates u_x ≥ −0.1.
      EXPECT_NEAR(out.u(0), 0.0, 1e-12);
      EXPECT_NEAR(out.u(1), 1.0, 1e-12);
      EXPECT_NEAR(out.qdot(0), 0.5, 1e-12);
      EXPECT_NEAR(out.u_exec(0), -0.5, 1e-12);
      EXPECT_NEAR(out.u_exec(1), 0.5, 1e-12);
      EXPECT_NEAR(out.hdot(0), -0.5, 1e-12);  // ḣ reported with u_exec, not with û
      EXPECT_LT(out.hdot(0) + 0.1, 0.0) << "barrier condition broken after pseudoinverse execution";
      EXPECT_NEAR(out.qp_cost, 0.0, 1e-12);
      EXPECT_EQ(out.barrier_active(0), 0);
    } else {
      // u* = (−0.1, 0.1) ∈ range(J), executed exactly.
      EXPECT_NEAR(out.u(0), -0.1, 1e-12);
      EXPECT_NEAR(out.u(1), 0.1, 1e-12);
      EXPECT_NEAR(out.qdot(0), 0.1, 1e-12);
      EXPECT_NEAR(out.u_exec(0), -0.1, 1e-12);
      EXPECT_NEAR(out.u_exec(1), 0.1, 1e-12);
      EXPECT_NEAR(out.hdot(0), -0.1, 1e-12);
      EXPECT_GE(out.hdot(0) + 0.1, -1e-12);
      EXPECT_NEAR(out.qp_cost, 0.5 * (0.01 + 0.81), 1e-12);
      EXPECT_EQ(out.barrier_active(0), 1);
      EXPECT_GE(out.num_active, 1);
    }
  }
}

INSTANTIATE_TEST_SUITE_P(Barrier, Example1, ::testing::Values(0, 1));

TEST(SafetyFilter, Example1WithoutBarrierIsProjection) {
  // No barrier: every feasible mode gives the W-weighted projection of u_nom onto range(J);
  // with W = I that is J J† u_nom = (−0.5, 0.5).
  for (FeasibilityMode mode : kFeasibleModes) {
    SafetyFilterSettings st;
    st.task_dim = 2;
    st.joint_dim = 1;
    st.mode = mode;
    SafetyFilter f(st);
    FilterOutput out = f.make_output();
    ASSERT_EQ(f.filter(example1_J(), Eigen::Vector2d::Zero(), Eigen::Vector2d(0.0, 1.0), out), Status::Solved);
    EXPECT_NEAR(out.u(0), -0.5, 1e-12) << to_string(mode);
    EXPECT_NEAR(out.u(1), 0.5, 1e-12) << to_string(mode);
    EXPECT_NEAR(out.qp_cost, 0.25, 1e-12) << to_string(mode);
  }
}

// =============================================================================================
// Random underactuated problems against the brute-force reference
// =============================================================================================

void run_random_against_reference(JKind kind, int cases, std::uint64_t seed_offset) {
  std::mt19937_64 rng(rangeguard_test::seed() + seed_offset);
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  int active_cases = 0;
  for (int c = 0; c < cases; ++c) {
    const Scenario s = random_scenario(rng, kind, unit(rng) < 0.5, unit(rng) < 0.6);
    SCOPED_TRACE("case " + std::to_string(c) + ": " + describe(s));
    const double scale = scale_of(s);
    const RefBasis rb = reference_basis(s.J);
    ASSERT_EQ(rb.rank, s.expected_rank);
    const VectorXd u_ref = reference_u(s, true);
    const VectorXd u_hat_ref = reference_u(s, false);

    std::vector<VectorXd> solutions;
    for (FeasibilityMode mode : kAllModes) {
      SCOPED_TRACE(to_string(mode));
      SafetyFilter f(settings_for(s, mode), s.barriers);
      EXPECT_EQ(f.num_barrier_rows(), s.h.size());
      FilterOutput out = f.make_output();
      const Status st = f.filter(s.J, s.x, s.u_nom, out);
      ASSERT_EQ(st, Status::Solved);
      EXPECT_EQ(out.status, Status::Solved);
      EXPECT_EQ(out.rank, s.expected_rank);
      // Reported h is the closed-form value, ḣ is ∂h/∂x · u_exec.
      EXPECT_LE(max_abs(out.h - s.h), 1e-10 * (1.0 + max_abs(s.h)));
      // Executed velocity: q̇ = J† u*, u_exec = J q̇.
      EXPECT_LE((out.qdot - rb.pinv * out.u).norm(), 1e-8 * scale * std::max(1.0, rb.pinv.norm()));
      EXPECT_LE((out.u_exec - s.J * out.qdot).norm(), 1e-10 * scale * std::max(1.0, s.J.norm()));
      if (s.h.size() > 0) EXPECT_LE((out.hdot - s.G * out.u_exec).norm(), 1e-9 * scale * (1.0 + s.G.norm()));
      // qp_cost = ½‖u* − u_nom‖²_W.
      const VectorXd e = out.u - s.u_nom;
      const double cost = 0.5 * e.dot(s.weight() * e);
      EXPECT_NEAR(out.qp_cost, cost, 1e-10 * (1.0 + cost));
      if (s.qlim.size() > 0) {
        EXPECT_EQ(out.joint_limit_active.size(), s.n);
        EXPECT_LE(((rb.pinv * out.u).cwiseAbs() - s.qlim).maxCoeff(), 1e-8);
      }

      if (mode == FeasibilityMode::None) {
        // û solves the QP without feasibility; u_exec = J J† û.
        EXPECT_LE((out.u - u_hat_ref).norm(), 1e-8 * scale) << "u=" << out.u.transpose()
                                                             << " ref=" << u_hat_ref.transpose();
        EXPECT_LE((out.u_exec - s.J * rb.pinv * u_hat_ref).norm(), 1e-8 * scale);
        continue;
      }
      // Feasible modes: u* = reference, u* ∈ range(J) (J J† u* = u*), executed exactly.
      EXPECT_LE((out.u - u_ref).norm(), 1e-8 * scale) << "u=" << out.u.transpose() << " ref=" << u_ref.transpose();
      EXPECT_LE((s.J * (rb.pinv * out.u) - out.u).norm(), 1e-8 * scale);
      EXPECT_LE((out.u_exec - out.u).norm(), 1e-8 * scale);
      // Every barrier condition holds for the executed velocity.
      for (int i = 0; i < s.h.size(); ++i) {
        EXPECT_GE(out.hdot(i) + s.kappa(i) * s.h(i), -1e-8 * scale * (1.0 + s.G.row(i).norm())) << "row " << i;
        if (out.barrier_active(i)) {
          EXPECT_NEAR(out.hdot(i) + s.kappa(i) * s.h(i), 0.0, 1e-7 * scale * (1.0 + s.G.row(i).norm()))
              << "active row " << i;
          ++active_cases;
        }
      }
      solutions.push_back(out.u);
    }
    ASSERT_EQ(solutions.size(), 3u);
    EXPECT_LE((solutions[0] - solutions[2]).norm(), 1e-8 * scale) << "nullspace_pair vs range_space";
    EXPECT_LE((solutions[1] - solutions[2]).norm(), 1e-8 * scale) << "equality vs range_space";
  }
  EXPECT_GT(active_cases, 0) << "no case with an active barrier: the generator is too easy";
}

TEST(SafetyFilterRandom, UnderactuatedFullColumnRank) {
  run_random_against_reference(JKind::FullColumnRank, rangeguard_test::count(300), 10);
}

TEST(SafetyFilterRandom, RankDeficientRepeatedColumns) {
  run_random_against_reference(JKind::RepeatedColumns, rangeguard_test::count(300), 20);
}

TEST(SafetyFilterRandom, FullRowRankAllModesAgree) {
  run_random_against_reference(JKind::FullRowRank, rangeguard_test::count(100), 30);
}

TEST(SafetyFilterRandom, ModeNoneBreaksBarrierWhereFeasibleModesDoNot) {
  // The paper's point, on random instances: the feasible modes never violate a barrier with
  // the executed velocity; the ablated baseline does on some instances.
  std::mt19937_64 rng(rangeguard_test::seed() + 40);
  int none_violations = 0;
  for (int c = 0; c < rangeguard_test::count(300); ++c) {
    const Scenario s = random_scenario(rng, JKind::FullColumnRank, false, false);
    if (s.h.size() == 0) continue;
    for (FeasibilityMode mode : {FeasibilityMode::None, FeasibilityMode::RangeSpace}) {
      SafetyFilter f(settings_for(s, mode), s.barriers);
      FilterOutput out = f.make_output();
      ASSERT_EQ(f.filter(s.J, s.x, s.u_nom, out), Status::Solved);
      const double worst = (out.hdot + s.kappa.cwiseProduct(s.h)).minCoeff();
      if (mode == FeasibilityMode::RangeSpace) EXPECT_GE(worst, -1e-8 * scale_of(s));
      else if (worst < -1e-6) ++none_violations;
    }
  }
  EXPECT_GT(none_violations, 0);
}

TEST(SafetyFilterRandom, PandaSizedProblemsModesAgree) {
  // Paper sizes: S1/S2 (6-D task, joints 3 and 5 locked: n = 5), S3 (9-D task, n = 7), and a
  // 9 x 7 Jacobian with two repeated columns (rank 5). Too large for the brute-force reference:
  // the three feasible modes must agree, u* ∈ range(J), and every constraint must hold.
  std::mt19937_64 rng(rangeguard_test::seed() + 45);
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  const std::pair<int, int> sizes[] = {{6, 5}, {9, 7}, {9, 7}};
  for (int c = 0; c < rangeguard_test::count(150); ++c) {
    const auto [m, n] = sizes[c % 3];
    Scenario s;
    s.m = m;
    s.n = n;
    s.J = random_matrix(rng, m, n);
    s.expected_rank = n;
    if (c % 3 == 2) {
      s.J.col(5) = s.J.col(0);
      s.J.col(6) = s.J.col(3);
      s.expected_rank = 5;
    }
    s.x = random_vector(rng, m);
    s.u_nom = random_vector(rng, m, 2.0);
    if (unit(rng) < 0.5) {
      const MatrixXd A = random_matrix(rng, m, m);
      s.W = A * A.transpose() + 0.5 * MatrixXd::Identity(m, m);
    }
    if (unit(rng) < 0.7) s.qlim = VectorXd::Constant(n, 0.3 + unit(rng));
    s.G.resize(0, m);
    const int nb = std::uniform_int_distribution<int>(1, 6)(rng);
    for (int i = 0; i < nb; ++i) add_random_barrier(s, rng);
    SCOPED_TRACE("case " + std::to_string(c) + ": " + describe(s));
    const double scale = scale_of(s);
    const RefBasis rb = reference_basis(s.J);
    ASSERT_EQ(rb.rank, s.expected_rank);
    std::vector<VectorXd> solutions;
    for (FeasibilityMode mode : kFeasibleModes) {
      SafetyFilter f(settings_for(s, mode), s.barriers);
      FilterOutput out = f.make_output();
      ASSERT_EQ(f.filter(s.J, s.x, s.u_nom, out), Status::Solved) << to_string(mode);
      EXPECT_EQ(out.rank, s.expected_rank);
      EXPECT_LE((s.J * (rb.pinv * out.u) - out.u).norm(), 1e-8 * scale) << to_string(mode);
      EXPECT_LE((out.u_exec - out.u).norm(), 1e-8 * scale) << to_string(mode);
      for (int i = 0; i < s.h.size(); ++i)
        EXPECT_GE(out.hdot(i) + s.kappa(i) * s.h(i), -1e-8 * scale * (1.0 + s.G.row(i).norm()))
            << to_string(mode) << " row " << i;
      if (s.qlim.size() > 0) EXPECT_LE((out.qdot.cwiseAbs() - s.qlim).maxCoeff(), 1e-8) << to_string(mode);
      solutions.push_back(out.u);
    }
    EXPECT_LE((solutions[0] - solutions[2]).norm(), 1e-8 * scale) << "nullspace_pair vs range_space";
    EXPECT_LE((solutions[1] - solutions[2]).norm(), 1e-8 * scale) << "equality vs range_space";
  }
}

// =============================================================================================
// build_problem
// =============================================================================================

TEST(SafetyFilter, BuildProblemSizesAndContentPerMode) {
  std::mt19937_64 rng(rangeguard_test::seed() + 50);
  for (int c = 0; c < rangeguard_test::count(100); ++c) {
    const JKind kind = c % 2 ? JKind::RepeatedColumns : JKind::FullColumnRank;
    const Scenario s = random_scenario(rng, kind, true, c % 3 != 0);
    SCOPED_TRACE("case " + std::to_string(c) + ": " + describe(s));
    const int m = s.m, r = s.expected_rank, nb = static_cast<int>(s.h.size()), nl = static_cast<int>(s.qlim.size());
    const double scale = scale_of(s);
    for (FeasibilityMode mode : kAllModes) {
      SCOPED_TRACE(to_string(mode));
      SafetyFilter f(settings_for(s, mode), s.barriers);
      const QpProblem p = f.build_problem(s.J, s.x, s.u_nom);
      ASSERT_EQ(f.range_basis().rank(), r);
      int nvar = m, neq = 0, nin = nb + nl;
      if (mode == FeasibilityMode::RangeSpace) nvar = r;
      if (mode == FeasibilityMode::NullspacePair) nin += 2 * (m - r);
      if (mode == FeasibilityMode::Equality) neq = m - r;
      ASSERT_EQ(p.num_variables(), nvar);
      ASSERT_EQ(p.num_equalities(), neq);
      ASSERT_EQ(p.num_inequalities(), nin);
      ASSERT_EQ(p.H.rows(), nvar);
      ASSERT_EQ(p.H.cols(), nvar);
      ASSERT_EQ(p.A_eq.rows(), neq);
      ASSERT_EQ(p.A_eq.cols(), nvar);
      ASSERT_EQ(p.C.rows(), nin);
      ASSERT_EQ(p.C.cols(), nvar);
      ASSERT_EQ(p.u.size(), nin);
      // The basis used to write the problem: u = T v (T = U_r in range_space, I otherwise).
      const MatrixXd T = mode == FeasibilityMode::RangeSpace ? MatrixXd(f.range_basis().range())
                                                             : MatrixXd(MatrixXd::Identity(m, m));
      const MatrixXd W = s.weight();
      EXPECT_LE((p.H - T.transpose() * W * T).norm(), 1e-10 * W.norm());
      EXPECT_LE((p.g + T.transpose() * W * s.u_nom).norm(), 1e-10 * W.norm() * scale);
      // First rows: barriers (−∂h/∂x T v ≤ κ h), then joint-rate rows (J† T v within ±q̇_lim).
      for (int i = 0; i < nb; ++i) {
        EXPECT_LE((p.C.row(i) + s.G.row(i) * T).norm(), 1e-10 * (1.0 + s.G.row(i).norm()));
        EXPECT_NEAR(p.u(i), s.kappa(i) * s.h(i), 1e-10 * (1.0 + std::abs(s.kappa(i) * s.h(i))));
        EXPECT_EQ(p.l(i), -kInf);
      }
      const RefBasis rb = reference_basis(s.J);
      if (nl > 0) {
        EXPECT_LE((p.C.middleRows(nb, nl) - rb.pinv * T).norm(), 1e-8 * std::max(1.0, rb.pinv.norm()));
        EXPECT_EQ(p.l.segment(nb, nl), -s.qlim);
        EXPECT_EQ(p.u.segment(nb, nl), s.qlim);
      }
      // Feasibility rows: ±Nᵀu ≤ 0 (pair) or Nᵀu = 0 (equality), with N spanning null(Jᵀ).
      if (mode == FeasibilityMode::NullspacePair) {
        const MatrixXd Nt = p.C.middleRows(nb + nl, m - r);
        EXPECT_LE((p.C.bottomRows(m - r) + Nt).norm(), 1e-14);
        EXPECT_LE((Nt * s.J).norm(), 1e-10 * (1.0 + s.J.norm()));
        EXPECT_LE((Nt * Nt.transpose() - MatrixXd::Identity(m - r, m - r)).norm(), 1e-10);
        EXPECT_EQ(p.u.tail(2 * (m - r)), VectorXd::Zero(2 * (m - r)));
        EXPECT_TRUE((p.l.tail(2 * (m - r)).array() == -kInf).all());
      }
      if (mode == FeasibilityMode::Equality) {
        EXPECT_LE((p.A_eq * s.J).norm(), 1e-10 * (1.0 + s.J.norm()));
        EXPECT_LE((p.A_eq * p.A_eq.transpose() - MatrixXd::Identity(m - r, m - r)).norm(), 1e-10);
        EXPECT_EQ(p.b_eq, VectorXd::Zero(m - r));
      }
      // Solving the built problem with the reference solver reproduces filter()'s u*.
      const auto v = reference_qp(p);
      ASSERT_TRUE(v.has_value());
      FilterOutput out = f.make_output();
      ASSERT_EQ(f.filter(s.J, s.x, s.u_nom, out), Status::Solved);
      EXPECT_LE((T * *v - out.u).norm(), 1e-8 * scale);
    }
  }
}

TEST(SafetyFilter, BuildProblemThrowsOnBadInput) {
  SafetyFilterSettings st;
  st.task_dim = 2;
  st.joint_dim = 1;
  SafetyFilter f(st);
  EXPECT_THROW(f.build_problem(MatrixXd::Zero(3, 1), VectorXd::Zero(2), VectorXd::Zero(2)), std::invalid_argument);
  EXPECT_THROW(f.build_problem(example1_J(), VectorXd::Zero(3), VectorXd::Zero(2)), std::invalid_argument);
  EXPECT_THROW(f.build_problem(example1_J(), VectorXd::Zero(2), Eigen::Vector2d(kNaN, 0.0)), std::invalid_argument);
}

TEST(SafetyFilter, RangeSpaceWithZeroJacobianHasNoVariables) {
  // rank 0: nothing is realizable, u* = 0 in every feasible mode.
  SphereObstacle s(Eigen::Vector3d(5.0, 0.0, 0.0), 1.0, 1.0);
  std::vector<BarrierPtr> b{std::make_shared<SphereObstacle>(s)};
  for (FeasibilityMode mode : kFeasibleModes) {
    SafetyFilterSettings st;
    st.task_dim = 3;
    st.joint_dim = 2;
    st.mode = mode;
    st.joint_velocity_limit = Eigen::Vector2d(1.0, 1.0);
    SafetyFilter f(st, b);
    const QpProblem p = f.build_problem(MatrixXd::Zero(3, 2), VectorXd::Zero(3), Eigen::Vector3d(1.0, 2.0, 3.0));
    if (mode == FeasibilityMode::RangeSpace) EXPECT_EQ(p.num_variables(), 0);
    FilterOutput out = f.make_output();
    ASSERT_EQ(f.filter(MatrixXd::Zero(3, 2), VectorXd::Zero(3), Eigen::Vector3d(1.0, 2.0, 3.0), out), Status::Solved)
        << to_string(mode);
    EXPECT_EQ(out.rank, 0);
    EXPECT_LE(out.u.norm(), 1e-12) << to_string(mode);
    EXPECT_LE(out.qdot.norm(), 1e-12);
    EXPECT_NEAR(out.qp_cost, 0.5 * 14.0, 1e-12);
  }
}

// =============================================================================================
// Configuration errors
// =============================================================================================

TEST(SafetyFilter, ConfigurationErrorsThrow) {
  auto base = [] {
    SafetyFilterSettings st;
    st.task_dim = 3;
    st.joint_dim = 2;
    return st;
  };
  auto wall = std::make_shared<HalfSpace>(Eigen::Vector3d(0.0, 0.0, 1.0), 0.0, 10.0);
  // Sizes.
  {
    auto st = base();
    st.task_dim = 0;
    EXPECT_INVALID(SafetyFilter f(st), "task_dim");
  }
  {
    auto st = base();
    st.joint_dim = -1;
    EXPECT_INVALID(SafetyFilter f(st), "joint_dim");
  }
  // Weight: wrong size, not symmetric, not positive definite, non-finite.
  {
    auto st = base();
    st.weight = MatrixXd::Identity(2, 2);
    EXPECT_INVALID(SafetyFilter f(st), "weight");
    st.weight = MatrixXd::Identity(3, 2);
    EXPECT_INVALID(SafetyFilter f(st), "weight");
    st.weight = MatrixXd::Identity(3, 3);
    st.weight(0, 1) = 0.5;
    EXPECT_INVALID(SafetyFilter f(st), "symmetric");
    st.weight = Eigen::Vector3d(1.0, -1.0, 1.0).asDiagonal();
    EXPECT_INVALID(SafetyFilter f(st), "positive definite");
    st.weight = Eigen::Vector3d(1.0, 0.0, 1.0).asDiagonal();
    EXPECT_INVALID(SafetyFilter f(st), "positive definite");
    st.weight = MatrixXd::Zero(3, 3);
    EXPECT_INVALID(SafetyFilter f(st), "positive definite");
    MatrixXd indefinite(3, 3);
    indefinite << 1, 2, 0, 2, 1, 0, 0, 0, 1;  // eigenvalues 3, −1, 1
    st.weight = indefinite;
    EXPECT_INVALID(SafetyFilter f(st), "positive definite");
    st.weight = MatrixXd::Identity(3, 3);
    st.weight(2, 2) = kNaN;
    EXPECT_INVALID(SafetyFilter f(st), "weight");
    st.weight = 2.0 * MatrixXd::Identity(3, 3);
    EXPECT_NO_THROW(SafetyFilter f(st));
  }
  // Joint limits: wrong size, ≤ 0, NaN.
  {
    auto st = base();
    st.joint_velocity_limit = Eigen::Vector3d(1.0, 1.0, 1.0);
    EXPECT_INVALID(SafetyFilter f(st), "joint_velocity_limit");
    st.joint_velocity_limit = Eigen::Vector2d(1.0, 0.0);
    EXPECT_INVALID(SafetyFilter f(st), "joint_velocity_limit");
    st.joint_velocity_limit = Eigen::Vector2d(-1.0, 1.0);
    EXPECT_INVALID(SafetyFilter f(st), "joint_velocity_limit");
    st.joint_velocity_limit = Eigen::Vector2d(kNaN, 1.0);
    EXPECT_INVALID(SafetyFilter f(st), "joint_velocity_limit");
    st.joint_velocity_limit = Eigen::Vector2d(kInf, 1.0);  // +inf = unlimited
    EXPECT_NO_THROW(SafetyFilter f(st));
  }
  // Barrier configuration errors surface when constructing the barrier.
  EXPECT_INVALID(SphereObstacle(Eigen::Vector3d::Zero(), -0.5, 1.0), "radius");
  EXPECT_INVALID(HalfSpace(Eigen::Vector3d::UnitX(), 0.0, 0.0), "kappa");
  EXPECT_INVALID(HalfSpace(Eigen::Vector3d::UnitX(), 0.0, -3.0), "kappa");
  // Barrier needing a larger task.
  {
    auto st = base();
    auto big = std::make_shared<SphereObstacle>(Eigen::Vector3d::Zero(), 0.1, 1.0, 1, "elbow");
    EXPECT_INVALID(SafetyFilter f(st, {big}), "elbow");
    EXPECT_INVALID(SafetyFilter f(st, {big}), "task_dim");
    auto gi = std::make_shared<GeneralInequality>(
        [](const Eigen::Ref<const VectorXd>&, GradientRef g) {
          g.setZero();
          return 1.0;
        },
        4, 1.0);
    EXPECT_INVALID(SafetyFilter f(st, {gi}), "task_dim");
    EXPECT_INVALID(SafetyFilter f(st, {BarrierPtr{}}), "null");
  }
  // Sample-and-hold bound κ ≤ 1/Δt (paper eq. 35).
  {
    auto st = base();
    st.dt = 0.05;  // 1/dt = 20
    auto k25 = std::make_shared<HalfSpace>(Eigen::Vector3d::UnitZ(), 0.0, 25.0, 0, "wall25");
    EXPECT_INVALID(SafetyFilter f(st, {wall, k25}), "1/dt");
    EXPECT_INVALID(SafetyFilter f(st, {wall, k25}), "wall25");
    auto k20 = std::make_shared<HalfSpace>(Eigen::Vector3d::UnitZ(), 0.0, 20.0);
    EXPECT_NO_THROW(SafetyFilter f(st, {k20}));
    st.allow_kappa_above_sample_bound = true;
    EXPECT_NO_THROW(SafetyFilter f(st, {wall, k25}));
    st.allow_kappa_above_sample_bound = false;
    st.dt = 0.0;  // unknown Δt: no bound
    EXPECT_NO_THROW(SafetyFilter f(st, {wall, k25}));
    st.dt = -0.01;
    EXPECT_INVALID(SafetyFilter f(st), "dt");
    st.dt = kNaN;
    EXPECT_INVALID(SafetyFilter f(st), "dt");
  }
  // Nested settings are validated too.
  {
    auto st = base();
    st.rank.relative_tolerance = -1.0;
    EXPECT_THROW(SafetyFilter f(st), std::invalid_argument);
    st = base();
    st.qp.max_iterations = -5;
    EXPECT_THROW(SafetyFilter f(st), std::invalid_argument);
  }
}

TEST(SafetyFilter, ModeNames) {
  for (FeasibilityMode mode : kAllModes) EXPECT_EQ(feasibility_mode_from_string(to_string(mode)), mode);
  EXPECT_STREQ(to_string(FeasibilityMode::RangeSpace), "range_space");
  EXPECT_STREQ(to_string(FeasibilityMode::NullspacePair), "nullspace_pair");
  EXPECT_INVALID(feasibility_mode_from_string("range-space"), "range_space");
  EXPECT_EQ(SafetyFilterSettings{}.mode, FeasibilityMode::RangeSpace);  // documented default
}

// =============================================================================================
// Per-step failures: invalid input, infeasibility
// =============================================================================================

namespace {
}  // namespace

TEST(SafetyFilter, InvalidInputGivesZeroFallback) {
  std::mt19937_64 rng(rangeguard_test::seed() + 60);
  const int m = 4, n = 2;
  const MatrixXd J = random_matrix(rng, m, n);
  const VectorXd x = random_vector(rng, m), u_nom = random_vector(rng, m);
  auto wall = std::make_shared<HalfSpace>(Eigen::Vector2d(1.0, 1.0), x(0) + x(1) - 5.0, 1.0);
  for (FeasibilityMode mode : kAllModes) {
    SCOPED_TRACE(to_string(mode));
    SafetyFilterSettings st;
    st.task_dim = m;
    st.joint_dim = n;
    st.mode = mode;
    st.joint_velocity_limit = Eigen::Vector2d(0.5, 0.5);
    SafetyFilter f(st, {wall});
    FilterOutput out = f.make_output();
    auto check = [&](const Eigen::Ref<const MatrixXd>& Jb, const Eigen::Ref<const VectorXd>& xb,
                     const Eigen::Ref<const VectorXd>& ub, const char* what) {
      ASSERT_EQ(f.filter(J, x, u_nom, out), Status::Solved) << what;
      ASSERT_GT(out.u.norm(), 0.0);  // the fallback must overwrite a previous nonzero result
      ASSERT_EQ(out.rank, 2);
      EXPECT_EQ(f.filter(Jb, xb, ub, out), Status::InvalidInput) << what;
      expect_zero_fallback(out, Status::InvalidInput);
      // J was not decomposed: rank = -1 and sigma_min = 0 (documented), not the previous step's.
      EXPECT_EQ(out.rank, -1) << what;
      EXPECT_EQ(out.sigma_min, 0.0) << what;
    };
    for (double bad : {kNaN, kInf, -kInf}) {
      MatrixXd Jb = J;
      Jb(2, 1) = bad;
      check(Jb, x, u_nom, "J");
      VectorXd xb = x;
      xb(3) = bad;
      check(J, xb, u_nom, "x");
      VectorXd ub = u_nom;
      ub(0) = bad;
      check(J, x, ub, "u_nom");
    }
    check(random_matrix(rng, m + 1, n), x, u_nom, "J rows");
    check(random_matrix(rng, m, n + 1), x, u_nom, "J cols");
    check(J, random_vector(rng, m - 1), u_nom, "x size");
    check(J, x, random_vector(rng, m + 1), "u_nom size");
    // A barrier whose callback produces NaN.
    auto nan_barrier = std::make_shared<GeneralInequality>(
        [](const Eigen::Ref<const VectorXd>& xx, GradientRef g) {
          g.setZero();
          return xx(0) > 100.0 ? kNaN : 1.0;
        },
        m, 1.0);
    SafetyFilter f2(st, {nan_barrier});
    FilterOutput out2 = f2.make_output();
    ASSERT_EQ(f2.filter(J, x, u_nom, out2), Status::Solved);
    VectorXd far = x;
    far(0) = 200.0;
    EXPECT_EQ(f2.filter(J, far, u_nom, out2), Status::InvalidInput);
    expect_zero_fallback(out2, Status::InvalidInput);
    // A mis-sized output is rejected (nothing is written into it).
    FilterOutput small = f.make_output();
    small.u.resize(m - 1);
    EXPECT_EQ(f.filter(J, x, u_nom, small), Status::InvalidInput);
    EXPECT_EQ(small.status, Status::InvalidInput);
    // Recovers on the next valid call.
    EXPECT_EQ(f.filter(J, x, u_nom, out), Status::Solved);
  }
}

TEST(SafetyFilter, InfeasibleGivesZeroFallback) {
  // Example 1 geometry with h < 0: the wall x0 ≥ 1 at x = 0 (h = −1, κ = 1) needs u_x ≥ 1, i.e.
  // q̇ ≤ −1 on range(J) = {(−t, t)}, beyond the limit |q̇| ≤ 0.5.
  const MatrixXd J = example1_J();
  auto wall = std::make_shared<HalfSpace>(Eigen::Vector2d(1.0, 0.0), 1.0, 1.0);
  for (FeasibilityMode mode : kFeasibleModes) {
    SCOPED_TRACE(to_string(mode));
    SafetyFilterSettings st;
    st.task_dim = 2;
    st.joint_dim = 1;
    st.mode = mode;
    st.joint_velocity_limit = VectorXd::Constant(1, 0.5);
    SafetyFilter f(st, {wall});
    FilterOutput out = f.make_output();
    // Feasible first (x far enough: h = 0.5 ≥ 0), so the fallback must overwrite a real result.
    ASSERT_EQ(f.filter(J, Eigen::Vector2d(1.5, 0.0), Eigen::Vector2d(0.0, 1.0), out), Status::Solved);
    ASSERT_GT(out.u.norm(), 0.0);
    EXPECT_EQ(f.filter(J, Eigen::Vector2d(0.0, 0.0), Eigen::Vector2d(0.0, 1.0), out), Status::Infeasible);
    expect_zero_fallback(out, Status::Infeasible);
    EXPECT_NEAR(out.h(0), -1.0, 1e-15);  // h is still reported
    // Looser limit: feasible again with q̇ = −1, u* = (1, −1).
    st.joint_velocity_limit = VectorXd::Constant(1, 1.5);
    SafetyFilter g(st, {wall});
    FilterOutput out2 = g.make_output();
    ASSERT_EQ(g.filter(J, Eigen::Vector2d(0.0, 0.0), Eigen::Vector2d(0.0, 1.0), out2), Status::Solved);
    EXPECT_NEAR(out2.u(0), 1.0, 1e-10);
    EXPECT_NEAR(out2.u(1), -1.0, 1e-10);
    EXPECT_NEAR(out2.qdot(0), -1.0, 1e-10);
  }
}

TEST(SafetyFilter, InfeasibleOnlyBecauseOfMotionFeasibility) {
  // Walls u_x ≥ 1 and u_y ≥ 1 (h = −1 each): satisfiable in R² (mode None solves) but not on
  // range(J) = {(−t, t)}: the feasible modes report Infeasible with the zero fallback.
  const MatrixXd J = example1_J();
  std::vector<BarrierPtr> walls{std::make_shared<HalfSpace>(Eigen::Vector2d(1.0, 0.0), 1.0, 1.0),
                                std::make_shared<HalfSpace>(Eigen::Vector2d(0.0, 1.0), 1.0, 1.0)};
  for (FeasibilityMode mode : kAllModes) {
    SafetyFilterSettings st;
    st.task_dim = 2;
    st.joint_dim = 1;
    st.mode = mode;
    SafetyFilter f(st, walls);
    FilterOutput out = f.make_output();
    const Status status = f.filter(J, Eigen::Vector2d::Zero(), Eigen::Vector2d(0.0, 0.0), out);
    if (mode == FeasibilityMode::None) {
      ASSERT_EQ(status, Status::Solved);
      EXPECT_NEAR(out.u(0), 1.0, 1e-10);
      EXPECT_NEAR(out.u(1), 1.0, 1e-10);
      EXPECT_LE(out.u_exec.norm(), 1e-10);  // (1, 1) ⟂ range(J): nothing is executed
    } else {
      EXPECT_EQ(status, Status::Infeasible) << to_string(mode);
      expect_zero_fallback(out, Status::Infeasible);
    }
  }
}

// =============================================================================================
// No heap allocation per call
// =============================================================================================

TEST(SafetyFilter, FilterDoesNotAllocate) {
  std::mt19937_64 rng(rangeguard_test::seed() + 70);
  const int m = 9, n = 7;
  // Jacobians whose rank changes between calls: full (7), repeated columns (5), zero, NaN, a
  // strided block of a larger matrix, and an infeasible step.
  std::vector<MatrixXd> Js;
  Js.push_back(random_matrix(rng, m, n));
  MatrixXd D = random_matrix(rng, m, n);
  D.col(5) = D.col(1);
  D.col(6) = D.col(2);
  Js.push_back(D);
  Js.push_back(random_matrix(rng, m, n));
  Js.push_back(MatrixXd::Zero(m, n));
  MatrixXd bad = Js[0];
  bad(0, 0) = kNaN;
  Js.push_back(bad);
  const MatrixXd big = random_matrix(rng, m + 3, n + 2);
  const VectorXd x = 0.1 * random_vector(rng, m);
  const VectorXd u_nom = 2.0 * random_vector(rng, m);
  const VectorXd zero_u = VectorXd::Zero(m);
  const Eigen::Vector3d p = x.head(3);
  const VectorXd a = random_vector(rng, m);
  std::vector<BarrierPtr> barriers{
      std::make_shared<SphereObstacle>(Eigen::Vector3d(p + Eigen::Vector3d(0.3, 0.0, 0.0)), 0.2, 2.0),
      std::make_shared<HalfSpace>(Eigen::Vector3d(0.0, 1.0, 1.0), x(4) + x(5) - 0.05, 3.0, 3),
      std::make_shared<GeneralInequality>(
          [a](const Eigen::Ref<const VectorXd>& xx, GradientRef g) {
            g = a;
            return 0.2 - a.dot(xx) + a.dot(xx);  // constant 0.2, gradient a
          },
          m, 1.0),
      std::make_shared<RelaxedEquality>(
          [](const Eigen::Ref<const VectorXd>& xx, GradientRef g) {
            g.setZero();
            g(8) = 1.0;
            return xx(8) - xx(8);
          },
          m, 0.01, 5.0)};
  const MatrixXd A = random_matrix(rng, m, m);
  const MatrixXd W = A * A.transpose() + MatrixXd::Identity(m, m);
  for (FeasibilityMode mode : kAllModes) {
    for (bool weighted : {false, true}) {
      SafetyFilterSettings st;
      st.task_dim = m;
      st.joint_dim = n;
      st.mode = mode;
      st.dt = 0.01;
      if (weighted) st.weight = W;
      st.joint_velocity_limit = VectorXd::Constant(n, 0.8);
      SafetyFilter f(st, barriers);
      FilterOutput out = f.make_output();
      std::vector<Status> statuses;
      statuses.reserve(32);
      long allocations = 0;
      {
        rangeguard_test::AllocationCounter counter;
        for (int rep = 0; rep < 2; ++rep) {
          for (const MatrixXd& J : Js) statuses.push_back(f.filter(J, x, u_nom, out));
          statuses.push_back(f.filter(big.block(1, 2, m, n), x, u_nom, out));
          statuses.push_back(f.filter(Js[1], x, zero_u, out));
        }
        allocations = counter.count();
      }
      EXPECT_EQ(allocations, 0) << to_string(mode) << (weighted ? " weighted" : "");
      EXPECT_EQ(statuses[0], Status::Solved) << to_string(mode);
      EXPECT_EQ(statuses[1], Status::Solved) << to_string(mode);
      EXPECT_EQ(statuses[4], Status::InvalidInput) << to_string(mode);
    }
  }
}

TEST(SafetyFilter, OutputReportsDiagnostics) {
  std::mt19937_64 rng(rangeguard_test::seed() + 80);
  const Scenario s = random_scenario(rng, JKind::FullColumnRank, false, true);
  SafetyFilter f(settings_for(s, FeasibilityMode::RangeSpace), s.barriers);
  FilterOutput out = f.make_output();
  EXPECT_EQ(out.u.size(), s.m);
  EXPECT_EQ(out.qdot.size(), s.n);
  EXPECT_EQ(out.u_exec.size(), s.m);
  EXPECT_EQ(out.h.size(), s.h.size());
  EXPECT_EQ(out.hdot.size(), s.h.size());
  EXPECT_EQ(out.barrier_active.size(), s.h.size());
  EXPECT_EQ(out.joint_limit_active.size(), s.n);
  ASSERT_EQ(f.filter(s.J, s.x, s.u_nom, out), Status::Solved);
  EXPECT_GE(out.total_time_us, 0.0);
  EXPECT_GE(out.total_time_us, out.solve_time_us);
  EXPECT_GE(out.iterations, 0);
  Eigen::JacobiSVD<MatrixXd> svd(s.J);
  EXPECT_NEAR(out.sigma_min, svd.singularValues().minCoeff(), 1e-12);
  EXPECT_EQ(out.num_active, out.barrier_active.sum() + out.joint_limit_active.cwiseAbs().sum());
}

// ---------------------------------------------------------------------------------------------
// Near-singular J (within its rank), damping off, requests far beyond the joint-rate limits
// ---------------------------------------------------------------------------------------------

namespace {

struct RateLimitedCase {
  MatrixXd J;
  VectorXd x, u_nom, limit;
};

// J = U diag(σ) Vᵀ, 6 x 7 of rank 6 with σ log-spaced from 1 to 1/cond, cond = 10^U(log_cond); u_nom in
// a random direction, scaled so that J† u_nom exceeds the limits by a factor 10^U(log_factor).
RateLimitedCase rate_limited_case(std::mt19937_64& rng, double log_cond_lo, double log_cond_hi, double log_factor_lo,
                                  double log_factor_hi) {
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  const int m = 6, n = 7;
  const MatrixXd U = Eigen::HouseholderQR<MatrixXd>(random_matrix(rng, m, m)).householderQ();
  const MatrixXd V = Eigen::HouseholderQR<MatrixXd>(random_matrix(rng, n, n)).householderQ();
  const double cond = std::pow(10.0, log_cond_lo + (log_cond_hi - log_cond_lo) * unit(rng));
  VectorXd sigma(m);
  for (int i = 0; i < m; ++i) sigma[i] = std::pow(cond, -static_cast<double>(i) / (m - 1));
  RateLimitedCase c;
  c.J = U * sigma.asDiagonal() * V.leftCols(m).transpose();
  c.x = 0.1 * random_vector(rng, m);
  c.limit = VectorXd::Constant(n, 1.0);
  for (int i = 0; i < n; ++i)
    if (unit(rng) < 0.5) c.limit[i] = 0.2 + 2.0 * unit(rng);
  const VectorXd d = random_vector(rng, m);
  const VectorXd qd = c.J.completeOrthogonalDecomposition().pseudoInverse() * d;
  const double over = (qd.array().abs() / c.limit.array()).maxCoeff();
  const double factor = std::pow(10.0, log_factor_lo + (log_factor_hi - log_factor_lo) * unit(rng));
  c.u_nom = d * factor / over;
  return c;
}

// Runs `count` cases; every step must be Solved, hold the limits to the verification tolerance,
// execute u_exec = J q̇ (to rounding), and track u_nom at least as well as the scaled-down nominal
// J† u_nom · min_i(lim_i / |(J† u_nom)_i|), which is feasible. Returns the number not Solved.
int run_rate_limited(std::uint64_t seed, int count, double lc0, double lc1, double lf0, double lf1, bool barrier) {
  std::mt19937_64 rng(rangeguard_test::seed() + seed);
  int refused = 0;
  for (int i = 0; i < count; ++i) {
    const RateLimitedCase c = rate_limited_case(rng, lc0, lc1, lf0, lf1);
    SafetyFilterSettings st;
    st.task_dim = 6;
    st.joint_dim = 7;
    st.joint_velocity_limit = c.limit;
    std::vector<BarrierPtr> barriers;  // a wall the step stays far from (its row inactive)
    if (barrier) barriers.push_back(std::make_shared<HalfSpace>(Eigen::Vector3d(0.0, 0.0, 1.0), -10.0, 1.0, 0));
    SafetyFilter f(st, barriers);
    FilterOutput out = f.make_output();
    const Status status = f.filter(c.J, c.x, c.u_nom, out);
    if (status != Status::Solved) {
      ++refused;
      EXPECT_NE(status, Status::Infeasible) << "case " << i;  // u = 0 is feasible
      continue;
    }
    for (int j = 0; j < 7; ++j) EXPECT_LE(std::abs(out.qdot[j]), c.limit[j] + 1e-9 * std::max(1.0, c.limit[j])) << i;
    const VectorXd u_exec = c.J * out.qdot;
    EXPECT_LE((u_exec - out.u_exec).lpNorm<Eigen::Infinity>(), 1e-12 * (1.0 + u_exec.lpNorm<Eigen::Infinity>())) << i;
    const VectorXd qn = c.J.completeOrthogonalDecomposition().pseudoInverse() * c.u_nom;
    const VectorXd q_scaled = qn * (c.limit.array() / qn.array().abs()).minCoeff();
    const double e_filter = (out.u_exec - c.u_nom).norm(), e_scaled = (c.J * q_scaled - c.u_nom).norm();
    EXPECT_LE(e_filter, e_scaled * (1.0 + 1e-9)) << "case " << i;
  }
  return refused;
}

}  // namespace

TEST(SafetyFilterRandom, NearSingularJacobianRequestsBeyondRateLimits) {
  // cond(J) = 1e5 … 1e8 within the rank, damping off, requests 10 … 1e4 times beyond the limits.
  // The joint-rate rows are rows of J† (norm up to 1e8): an answer exact to rounding carries
  // ε |z| / σ_r ≈ 1e-8 rad/s in q̇, beyond the 1e-9 verification; the filter holds such a q̇_i at
  // its limit (the rounding of its own evaluation only) before u_exec = J q̇ is computed and verified.
  const int count = rangeguard_test::count(1500);
  EXPECT_EQ(run_rate_limited(200, count, 5.0, 8.0, 1.0, 4.0, false), 0);
  EXPECT_EQ(run_rate_limited(201, count / 3, 5.0, 8.0, 1.0, 4.0, true), 0);
}

TEST(SafetyFilterRandom, HugeRequestsWithRateLimitsSaturate) {
  // |u_nom| 1e7 … 1e9 times beyond the rate limits: the saturated answer, not NumericalError.
  // A margin of 1 %: measured (default seed) 0 or 1 of 600 refused per block while this was written.
  const int count = rangeguard_test::count(600);
  EXPECT_LE(run_rate_limited(202, count, 0.0, 3.0, 7.0, 9.0, false), count / 100);
  EXPECT_LE(run_rate_limited(203, count, 5.0, 7.0, 7.0, 8.0, false), count / 100);
}

// SafetyFilter::set_joint_velocity_bounds: a box lower ≤ q̇ ≤ upper within the joint-rate limits, which
// need not contain 0 (a command held near the previous one). Checked against the closed form of a
// diagonal J, against brute-force KKT enumeration of the problem in q̇, and bit for bit against the
// limits when the box is ∓q̇_lim.
#include <gtest/gtest.h>

#include <Eigen/Dense>
#include <cmath>
#include <limits>
#include <memory>
#include <random>
#include <vector>

#include "rangeguard/barriers.hpp"
#include "rangeguard/safety_filter.hpp"
#include "test_reference.hpp"
#include "test_support.hpp"

using namespace rangeguard;
using Eigen::MatrixXd;
using Eigen::VectorXd;

namespace {

const FeasibilityMode kFeasibleModes[] = {FeasibilityMode::RangeSpace, FeasibilityMode::Equality,
                                          FeasibilityMode::NullspacePair};

SafetyFilterSettings settings(int m, int n, FeasibilityMode mode, double limit) {
  SafetyFilterSettings s;
  s.task_dim = m;
  s.joint_dim = n;
  s.mode = mode;
  s.dt = 0.01;
  s.joint_velocity_limit = VectorXd::Constant(n, limit);
  return s;
}

}  // namespace

// Diagonal J, no barriers: the QP separates per joint, so q̇ is the free answer J⁻¹u_nom clamped to the box.
TEST(JointVelocityBounds, DiagonalJacobianClampsToTheBox) {
  const MatrixXd J = VectorXd((VectorXd(3) << 1.0, 2.0, 0.5).finished()).asDiagonal();
  const VectorXd x = VectorXd::Zero(3);
  const VectorXd lower = (VectorXd(3) << 0.5, -1.0, -2.0).finished();
  const VectorXd upper = (VectorXd(3) << 1.5, -0.2, 2.0).finished();
  const VectorXd qfree = (VectorXd(3) << 0.1, 0.5, 1.0).finished();
  const VectorXd expected = (VectorXd(3) << 0.5, -0.2, 1.0).finished();
  for (FeasibilityMode mode : kFeasibleModes) {
    SafetyFilter f(settings(3, 3, mode, 2.0), {});
    ASSERT_EQ(f.set_joint_velocity_bounds(lower, upper), Status::Solved);
    FilterOutput out = f.make_output();
    ASSERT_EQ(f.filter(J, x, J * qfree, out), Status::Solved) << to_string(mode);
    EXPECT_LT((out.qdot - expected).cwiseAbs().maxCoeff(), 1e-12) << to_string(mode) << ": " << out.qdot.transpose();
    EXPECT_LT((out.u_exec - J * expected).cwiseAbs().maxCoeff(), 1e-12) << to_string(mode);
    // Rows at a side are reported: joint 0 at its lower side, joint 1 at its upper side.
    EXPECT_EQ(out.joint_limit_active(0), -1) << to_string(mode);
    EXPECT_EQ(out.joint_limit_active(1), +1) << to_string(mode);
    EXPECT_EQ(out.joint_limit_active(2), 0) << to_string(mode);
  }
}

// Random full-column-rank J (m ≥ n) with half-space barriers and random boxes (some without 0, some empty
// for the barriers): q̇ against brute-force KKT enumeration of
//   minimize ½‖J q̇ − u_nom‖² s.t. −∂h/∂x J q̇ ≤ κh, lower ≤ q̇ ≤ upper;
// where the enumeration finds no KKT point the filter reports Infeasible.
TEST(JointVelocityBounds, RandomBoxesAgainstBruteForce) {
  std::mt19937_64 rng(rangeguard_test::seed() + 31);
  std::uniform_real_distribution<double> U(0.0, 1.0);
  int solved = 0, infeasible = 0, without_zero = 0;
  const int count = rangeguard_test::count(300);
  for (int trial = 0; trial < count; ++trial) {
    const int n = 2 + static_cast<int>(U(rng) * 4), m = n + static_cast<int>(U(rng) * 3);
    const FeasibilityMode mode = kFeasibleModes[trial % 3];
    const double limit = 1.0;
    SafetyFilterSettings s = settings(m, n, mode, limit);
    s.infeasible = InfeasibleResponse::Stop;
    const VectorXd x = rangeguard_test::random_vector(rng, m);
    std::vector<BarrierPtr> barriers;
    const int nb = static_cast<int>(U(rng) * 3);
    for (int k = 0; k < nb; ++k) {
      const VectorXd normal = rangeguard_test::random_vector(rng, m).normalized();
      const double h0 = 0.2 * U(rng);
      barriers.push_back(std::make_shared<HalfSpace>(normal, normal.dot(x) - h0, 5.0));
    }
    SafetyFilter f(s, barriers);
    VectorXd lower(n), upper(n);
    for (int i = 0; i < n; ++i) {
      const double a = -limit + 2.0 * limit * U(rng), b = -limit + 2.0 * limit * U(rng);
      lower(i) = std::min(a, b);
      upper(i) = std::max(a, b);
    }
    without_zero += ((lower.array() > 0.0) || (upper.array() < 0.0)).any() ? 1 : 0;
    ASSERT_EQ(f.set_joint_velocity_bounds(lower, upper), Status::Solved);
    const MatrixXd J = rangeguard_test::random_matrix(rng, m, n);
    const VectorXd u_nom = rangeguard_test::random_vector(rng, m, 2.0);
    FilterOutput out = f.make_output();
    const Status st = f.filter(J, x, u_nom, out);

    QpProblem p;
    p.H = J.transpose() * J;
    p.g = -J.transpose() * u_nom;
    p.A_eq.resize(0, n);
    p.b_eq.resize(0);
    p.C.resize(nb + n, n);
    p.l.resize(nb + n);
    p.u.resize(nb + n);
    for (int k = 0; k < nb; ++k) {
      VectorXd h(1);
      MatrixXd G(1, m);
      ASSERT_TRUE(barriers[k]->evaluate(x, h, G));
      p.C.row(k) = -G * J;
      p.l(k) = -std::numeric_limits<double>::infinity();
      p.u(k) = barriers[k]->kappa() * h(0);
    }
    p.C.bottomRows(n).setIdentity();
    p.l.tail(n) = lower;
    p.u.tail(n) = upper;
    const auto ref = rangeguard_test::reference_qp(p);
    if (!ref) {
      EXPECT_EQ(st, Status::Infeasible) << "trial " << trial << " " << to_string(mode);
      ++infeasible;
      continue;
    }
    ASSERT_EQ(st, Status::Solved) << "trial " << trial << " " << to_string(mode);
    ++solved;
    const double scale = std::max(1.0, ref->cwiseAbs().maxCoeff());
    EXPECT_LT((out.qdot - *ref).cwiseAbs().maxCoeff(), 1e-7 * scale)
        << "trial " << trial << " " << to_string(mode) << "\n  qdot " << out.qdot.transpose() << "\n  ref  "
        << ref->transpose();
    const double tau = s.verification_tolerance;
    for (int i = 0; i < n; ++i) {
      EXPECT_LE(out.qdot(i), upper(i) + tau * std::max(1.0, std::abs(upper(i)))) << "trial " << trial;
      EXPECT_GE(out.qdot(i), lower(i) - tau * std::max(1.0, std::abs(lower(i)))) << "trial " << trial;
    }
  }
  // The draws cover what the test is about.
  EXPECT_GT(solved, count / 2);
  EXPECT_GT(without_zero, count / 4);
  EXPECT_GT(infeasible, 0);
}

// The box ∓q̇_lim is the limits: the same outputs, bit for bit, with and without setting it.
TEST(JointVelocityBounds, SymmetricBoxIsTheLimits) {
  std::mt19937_64 rng(rangeguard_test::seed() + 32);
  for (FeasibilityMode mode : kFeasibleModes) {
    const int m = 6, n = 7;
    SafetyFilterSettings s = settings(m, n, mode, 0.3);
    const VectorXd x = rangeguard_test::random_vector(rng, m);
    const VectorXd normal = rangeguard_test::random_vector(rng, m).normalized();
    std::vector<BarrierPtr> barriers{std::make_shared<HalfSpace>(normal, normal.dot(x) - 0.05, 10.0)};
    SafetyFilter a(s, barriers), b(s, barriers);
    ASSERT_EQ(b.set_joint_velocity_bounds(-s.joint_velocity_limit, s.joint_velocity_limit), Status::Solved);
    FilterOutput oa = a.make_output(), ob = b.make_output();
    for (int k = 0; k < 20; ++k) {
      const MatrixXd J = rangeguard_test::random_matrix(rng, m, n);
      const VectorXd u_nom = rangeguard_test::random_vector(rng, m, 3.0);
      ASSERT_EQ(a.filter(J, x, u_nom, oa), b.filter(J, x, u_nom, ob));
      EXPECT_EQ(oa.qdot, ob.qdot) << to_string(mode);
      EXPECT_EQ(oa.u_exec, ob.u_exec) << to_string(mode);
    }
  }
}

TEST(JointVelocityBounds, RefusesBadBoundsAndKeepsTheOldOnes) {
  const VectorXd lim = VectorXd::Constant(2, 1.0);
  SafetyFilter f(settings(2, 2, FeasibilityMode::RangeSpace, 1.0), {});
  const VectorXd lo = (VectorXd(2) << 0.1, -0.5).finished(), hi = (VectorXd(2) << 0.2, 0.5).finished();
  ASSERT_EQ(f.set_joint_velocity_bounds(lo, hi), Status::Solved);
  const double nan = std::numeric_limits<double>::quiet_NaN();
  struct Case {
    VectorXd lower, upper;
    InputError error;
  };
  const std::vector<Case> cases = {
      {VectorXd::Zero(3), VectorXd::Zero(3), InputError::JointLimitSize},
      {(VectorXd(2) << 0.3, 0.0).finished(), (VectorXd(2) << 0.2, 0.0).finished(), InputError::JointLimitInvalid},
      {(VectorXd(2) << -1.5, 0.0).finished(), (VectorXd(2) << 0.2, 0.0).finished(), InputError::JointLimitInvalid},
      {(VectorXd(2) << 0.0, 0.0).finished(), (VectorXd(2) << 0.2, 1.5).finished(), InputError::JointLimitInvalid},
      {(VectorXd(2) << nan, 0.0).finished(), (VectorXd(2) << 0.2, 0.0).finished(), InputError::JointLimitInvalid},
      {(VectorXd(2) << 0.0, 0.0).finished(), (VectorXd(2) << nan, 0.0).finished(), InputError::JointLimitInvalid},
  };
  for (const Case& c : cases) {
    InputError e = InputError::None;
    EXPECT_EQ(f.set_joint_velocity_bounds(c.lower, c.upper, &e), Status::InvalidInput);
    EXPECT_EQ(e, c.error);
    EXPECT_EQ(f.joint_velocity_lower(), lo);
    EXPECT_EQ(f.joint_velocity_upper(), hi);
  }
  // New limits reset the box to ∓q̇_lim.
  ASSERT_EQ(f.set_joint_velocity_limit(VectorXd::Constant(2, 0.7)), Status::Solved);
  EXPECT_EQ(f.joint_velocity_lower(), VectorXd::Constant(2, -0.7));
  EXPECT_EQ(f.joint_velocity_upper(), VectorXd::Constant(2, 0.7));
  // A filter built without limits has no joint-rate rows to bound.
  SafetyFilterSettings none = settings(2, 2, FeasibilityMode::RangeSpace, 1.0);
  none.joint_velocity_limit.resize(0);
  SafetyFilter g(none, {});
  InputError e = InputError::None;
  EXPECT_EQ(g.set_joint_velocity_bounds(lo, hi, &e), Status::InvalidInput);
  EXPECT_EQ(e, InputError::JointLimitsNotConfigured);
  EXPECT_EQ(g.joint_velocity_lower().size(), 0);
}

TEST(JointVelocityBounds, SettingAndFilteringAllocateNothing) {
  const int m = 6, n = 7;
  std::mt19937_64 rng(rangeguard_test::seed() + 33);
  SafetyFilter f(settings(m, n, FeasibilityMode::RangeSpace, 1.0), {});
  FilterOutput out = f.make_output();
  const MatrixXd J = rangeguard_test::random_matrix(rng, m, n);
  const VectorXd x = VectorXd::Zero(m), u_nom = rangeguard_test::random_vector(rng, m);
  const VectorXd lo = VectorXd::Constant(n, 0.1), hi = VectorXd::Constant(n, 0.4);
  ASSERT_EQ(f.filter(J, x, u_nom, out), Status::Solved);  // warm
  long allocations = 0;
  Status st;
  {
    rangeguard_test::AllocationCounter counter;
    f.set_joint_velocity_bounds(lo, hi);
    st = f.filter(J, x, u_nom, out);
    allocations = counter.count();
  }
  EXPECT_EQ(allocations, 0);
  ASSERT_EQ(st, Status::Solved);
  EXPECT_GE(out.qdot.minCoeff(), 0.1 - 1e-9);
  EXPECT_LE(out.qdot.maxCoeff(), 0.4 + 1e-9);
}

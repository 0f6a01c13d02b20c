// SafetyFilter with configuration barriers (rows −∂c/∂q J† u ≤ κ c): closed forms, equality with
// the task-space barrier of the same constraint, a brute-force KKT reference built independently of
// the filter (Eigen's SVD and pseudoinverse), scaling, reporting, errors and allocations.
#include <gtest/gtest.h>

#include <Eigen/Dense>
#include <cmath>
#include <limits>
#include <memory>
#include <random>

#include "rangeguard/barriers.hpp"
#include "rangeguard/configuration_barriers.hpp"
#include "rangeguard/safety_filter.hpp"
#include "test_reference.hpp"
#include "test_support.hpp"

using namespace rangeguard;
using rangeguard_test::random_matrix;
using rangeguard_test::random_vector;

namespace {
constexpr double kInf = std::numeric_limits<double>::infinity();
const FeasibilityMode kModes[] = {FeasibilityMode::None, FeasibilityMode::NullspacePair, FeasibilityMode::Equality,
                                  FeasibilityMode::RangeSpace};
const FeasibilityMode kFeasibleModes[] = {FeasibilityMode::NullspacePair, FeasibilityMode::Equality,
                                          FeasibilityMode::RangeSpace};

SafetyFilterSettings settings_for(int m, int n, FeasibilityMode mode, double dt = 0.0) {
  SafetyFilterSettings s;
  s.task_dim = m;
  s.joint_dim = n;
  s.mode = mode;
  s.dt = dt;
  return s;
}

std::shared_ptr<const ConfigurationBarrierSet> limits_set(const Eigen::VectorXd& lo, const Eigen::VectorXd& hi,
                                                          double kappa, double margin = 0.0) {
  std::vector<ConfigurationBarrierPtr> b{std::make_shared<JointPositionLimits>(lo, hi, margin, kappa)};
  return std::make_shared<ConfigurationBarrierSet>(b, static_cast<int>(lo.size()), 0);
}

const Eigen::Matrix3Xd kNoPoints(3, 0);
const Eigen::MatrixXd& no_jacobians(int n) {
  static Eigen::MatrixXd j[16];
  j[n].resize(0, n);
  return j[n];
}
}  // namespace

// J = diag(d): q̇_i = u_i / d_i, the cost is separable, so u*_i = d_i clamp(u_nom,i / d_i, −κ(q_i − lo_i), κ(hi_i − q_i)).
TEST(ConfigurationFilter, JointLimitsOnDiagonalJacobianMatchTheClosedForm) {
  const Eigen::Vector3d d(2.0, 0.5, -1.0), lo(-1, -1, -1), hi(1, 1, 1), q(0.9, 0.0, -0.95);
  const double kappa = 10.0;
  const Eigen::Matrix3d J = d.asDiagonal();
  for (double scale : {1.0, 1e7, 1e-3}) {
    const Eigen::Vector3d u_nom = scale * Eigen::Vector3d(5.0, -0.2, 3.0);
    for (FeasibilityMode mode : kModes) {
      SafetyFilter f(settings_for(3, 3, mode), {}, limits_set(lo, hi, kappa));
      FilterOutput out = f.make_output();
      ASSERT_EQ(out.configuration_h.size(), 6);
      const Status st = f.filter(J, Eigen::Vector3d::Zero(), u_nom, q, kNoPoints, no_jacobians(3), out);
      ASSERT_EQ(st, Status::Solved) << to_string(mode) << " scale " << scale;
      for (int i = 0; i < 3; ++i) {
        const double qd = std::clamp(u_nom(i) / d(i), -kappa * (q(i) - lo(i)), kappa * (hi(i) - q(i)));
        EXPECT_NEAR(out.qdot(i), qd, 1e-9 * std::max(1.0, std::abs(qd))) << to_string(mode) << " " << i;
        EXPECT_NEAR(out.u(i), d(i) * qd, 1e-9 * std::max(1.0, std::abs(d(i) * qd)));
        EXPECT_DOUBLE_EQ(out.configuration_h(2 * i), q(i) - lo(i));
        EXPECT_DOUBLE_EQ(out.configuration_h(2 * i + 1), hi(i) - q(i));
        EXPECT_NEAR(out.configuration_hdot(2 * i), out.qdot(i), 1e-15);
        EXPECT_NEAR(out.configuration_hdot(2 * i + 1), -out.qdot(i), 1e-15);
        const bool upper = u_nom(i) / d(i) > kappa * (hi(i) - q(i));
        const bool lower = u_nom(i) / d(i) < -kappa * (q(i) - lo(i));
        EXPECT_EQ(out.configuration_active(2 * i), lower ? 1 : 0) << to_string(mode) << " " << i;
        EXPECT_EQ(out.configuration_active(2 * i + 1), upper ? 1 : 0) << to_string(mode) << " " << i;
      }
    }
  }
}

// Tiny velocities: the QP is scaled by the configuration rows' demand too (κc of 1e-9 is solved to
// relative accuracy, not to the solver's absolute 1e-10).
TEST(ConfigurationFilter, TinyAndViolatedConfigurationRowsAreSolvedToRelativeAccuracy) {
  const Eigen::Vector3d lo(-1, -1, -1), hi(1, 1, 1);
  const double kappa = 10.0;
  // q just inside (κ(hi − q) = 1e-9) and just outside (violated: q̇ must be ≤ −1e-8) the upper limit.
  for (double gap : {1e-10, -1e-9}) {
    const Eigen::Vector3d q(1.0 - gap, 0.0, 0.0);
    const Eigen::Vector3d u_nom(1e-8, 0.0, 0.0);
    SafetyFilter f(settings_for(3, 3, FeasibilityMode::RangeSpace), {}, limits_set(lo, hi, kappa));
    FilterOutput out = f.make_output();
    ASSERT_EQ(f.filter(Eigen::Matrix3d::Identity(), Eigen::Vector3d::Zero(), u_nom, q, kNoPoints, no_jacobians(3), out),
              Status::Solved);
    const double expected = kappa * (hi(0) - q(0));
    EXPECT_NEAR(out.qdot(0), expected, 1e-9 * std::abs(expected)) << gap;
    EXPECT_EQ(out.configuration_active(1), 1);
  }
}

// A half-space on a point whose position is the task's first block is the same constraint as the
// task barrier on that block: −nᵀ J_p J† u = −nᵀ u_p for u ∈ range(J). Same u*, q̇, h and ḣ.
TEST(ConfigurationFilter, LinkHalfSpaceEqualsTheTaskHalfSpaceOfTheSamePoint) {
  std::mt19937_64 rng(rangeguard_test::seed());
  const int cases = rangeguard_test::count(100);
  for (int c = 0; c < cases; ++c) {
    const int n = 3 + c % 5;        // 3..7 joints
    const int m = c % 2 ? 3 : 6;    // position task, or a 6-D stack whose first block is the point
    const Eigen::MatrixXd J = random_matrix(rng, m, n);
    const Eigen::VectorXd x = random_vector(rng, m);
    const Eigen::VectorXd u_nom = random_vector(rng, m, 2.0);
    Eigen::Vector3d normal = random_vector(rng, 3).normalized();
    const double d = normal.dot(x.head<3>()) - 0.05;  // h = 0.05: often active
    const double kappa = 5.0;
    auto task_barrier = std::make_shared<HalfSpace>(normal, d, kappa, 0);
    std::vector<ConfigurationBarrierPtr> cb{std::make_shared<LinkSphereHalfSpace>(LinkSphere{0, 0.0}, normal, d, kappa)};
    auto set = std::make_shared<ConfigurationBarrierSet>(cb, n, 1);
    const Eigen::Matrix3Xd points = x.head<3>();
    const Eigen::MatrixXd Jp = J.topRows(3);
    const Eigen::VectorXd q = random_vector(rng, n);
    for (FeasibilityMode mode : kFeasibleModes) {
      SafetyFilter ft(settings_for(m, n, mode), {task_barrier});
      SafetyFilter fc(settings_for(m, n, mode), {}, set);
      FilterOutput ot = ft.make_output(), oc = fc.make_output();
      ASSERT_EQ(ft.filter(J, x, u_nom, ot), Status::Solved);
      ASSERT_EQ(fc.filter(J, x, u_nom, q, points, Jp, oc), Status::Solved);
      const double tol = 1e-8 * std::max(1.0, u_nom.lpNorm<Eigen::Infinity>());
      EXPECT_LE((ot.u - oc.u).lpNorm<Eigen::Infinity>(), tol) << "case " << c << " " << to_string(mode);
      EXPECT_LE((ot.qdot - oc.qdot).lpNorm<Eigen::Infinity>(), 1e-7) << "case " << c << " " << to_string(mode);
      EXPECT_NEAR(ot.h(0), oc.configuration_h(0), 1e-12);
      EXPECT_NEAR(ot.hdot(0), oc.configuration_hdot(0), 1e-8);
      EXPECT_EQ(ot.barrier_active(0), oc.configuration_active(0)) << "case " << c;
    }
  }
}

// Brute-force KKT reference on a QP formed here from Eigen's SVD (N = U_0) and pseudoinverse:
// minimize ½‖u − u_nom‖² s.t. Nᵀu = 0, −∂c/∂q J† u ≤ κ c, −q̇_lim ≤ J† u ≤ q̇_lim.
TEST(ConfigurationFilter, MatchesABruteForceReferenceWithLimitsSpheresAndPairs) {
  std::mt19937_64 rng(rangeguard_test::seed() + 1);
  const int cases = rangeguard_test::count(60);
  int active_seen = 0, triangular_seen = 0;
  for (int c = 0; c < cases; ++c) {
    const int n = 3 + c % 3, m = c % 2 ? 3 : 5;
    Eigen::MatrixXd J = random_matrix(rng, m, n);
    const Eigen::VectorXd q = random_vector(rng, n, 0.5);
    const Eigen::VectorXd u_nom = random_vector(rng, m, 3.0);
    // 3 link points with random Jacobians and positions.
    Eigen::Matrix3Xd points = random_matrix(rng, 3, 3);
    const Eigen::MatrixXd pj = random_matrix(rng, 9, n);
    Eigen::VectorXd lo = q.array() - 0.1, hi = q.array() + 0.3;
    std::vector<ConfigurationBarrierPtr> cb{
        std::make_shared<JointPositionLimits>(lo, hi, 0.02, 4.0),
        std::make_shared<LinkSphereObstacle>(LinkSphere{0, 0.1}, points.col(0) + Eigen::Vector3d(0.4, 0, 0), 0.2, 3.0),
        std::make_shared<LinkSpherePair>(LinkSphere{1, 0.1}, LinkSphere{2, 0.1}, 2.0),
        std::make_shared<LinkSphereBox>(LinkSphere{2, 0.05}, points.col(2) + Eigen::Vector3d(0, 0.3, 0),
                                        Eigen::Vector3d(0.1, 0.1, 0.1), 2.0)};
    auto set = std::make_shared<ConfigurationBarrierSet>(cb, n, 3);
    const int nc = set->num_rows();
    Eigen::VectorXd hc(nc);
    Eigen::MatrixXd Gc(nc, n);
    ASSERT_TRUE(set->evaluate(q, points, pj, hc, Gc));
    const Eigen::VectorXd qlim = Eigen::VectorXd::Constant(n, 2.5);

    Eigen::JacobiSVD<Eigen::MatrixXd> svd(J, Eigen::ComputeFullU | Eigen::ComputeFullV);
    const double tol = std::max(m, n) * std::numeric_limits<double>::epsilon() * svd.singularValues()(0);
    int r = 0;
    while (r < svd.singularValues().size() && svd.singularValues()(r) > tol) ++r;
    const Eigen::MatrixXd Jpinv = J.completeOrthogonalDecomposition().pseudoInverse();
    QpProblem p;
    p.H = Eigen::MatrixXd::Identity(m, m);
    p.g = -u_nom;
    p.A_eq = svd.matrixU().rightCols(m - r).transpose();
    p.b_eq = Eigen::VectorXd::Zero(m - r);
    p.C.resize(nc + n, m);
    p.C.topRows(nc) = -Gc * Jpinv;
    p.C.bottomRows(n) = Jpinv;
    p.l.resize(nc + n);
    p.u.resize(nc + n);
    p.l.head(nc).setConstant(-kInf);
    p.u.head(nc) = set->row_kappa().cwiseProduct(hc);
    p.l.tail(n) = -qlim;
    p.u.tail(n) = qlim;
    const auto ref = rangeguard_test::reference_qp(p);
    // Both range bases; with Qr and m >= n the range_space rows use the triangular R⁻¹.
    for (const Decomposition d : {Decomposition::Svd, Decomposition::Qr})
    for (FeasibilityMode mode : kFeasibleModes) {
      SafetyFilterSettings s = settings_for(m, n, mode);
      s.joint_velocity_limit = qlim;
      s.rank.decomposition = d;
      SafetyFilter f(s, {}, set);
      FilterOutput out = f.make_output();
      const Status st = f.filter(J, Eigen::VectorXd::Zero(m), u_nom, q, points, pj, out);
      if (!ref) {
        EXPECT_EQ(st, Status::Infeasible) << "case " << c << " " << to_string(mode);
        continue;
      }
      ASSERT_EQ(st, Status::Solved) << "case " << c << " " << to_string(mode);
      if (d == Decomposition::Qr && mode == FeasibilityMode::RangeSpace && m >= n)
        triangular_seen += f.range_basis().range_to_joint_upper_triangular();
      EXPECT_LE((out.u - *ref).lpNorm<Eigen::Infinity>(), 1e-7) << "case " << c << " " << to_string(mode);
      EXPECT_LE((out.configuration_h - hc).lpNorm<Eigen::Infinity>(), 0.0);
      EXPECT_LE((out.configuration_hdot - Gc * out.qdot).lpNorm<Eigen::Infinity>(), 1e-12);
      // Every configuration row holds with the executed q̇; active rows are tight.
      for (int i = 0; i < nc; ++i) {
        const double slack = set->row_kappa()(i) * hc(i) + out.configuration_hdot(i);
        EXPECT_GE(slack, -1e-8) << "case " << c << " row " << i;
        if (out.configuration_active(i)) {
          EXPECT_NEAR(slack, 0.0, 1e-7);
          ++active_seen;
        }
      }
    }
  }
  EXPECT_GT(active_seen, 0);  // the cases exercise active configuration rows
  EXPECT_GT(triangular_seen, 0);  // and the QR path's triangular joint map
}

TEST(ConfigurationFilter, BuildProblemHoldsTheConfigurationRowsAfterTheJointRateRows) {
  const Eigen::MatrixXd J = (Eigen::MatrixXd(2, 3) << 1, 0, 1, 0, 1, 1).finished();
  const Eigen::Vector3d lo(-1, -1, -1), hi(1, 1, 1), q(0.5, 0, 0);
  SafetyFilterSettings s = settings_for(2, 3, FeasibilityMode::RangeSpace);
  s.joint_velocity_limit = Eigen::Vector3d::Constant(2.0);
  SafetyFilter f(s, {}, limits_set(lo, hi, 3.0));
  const QpProblem p = f.build_problem(J, Eigen::Vector2d::Zero(), Eigen::Vector2d(1, 1), q, kNoPoints, no_jacobians(3));
  ASSERT_EQ(p.C.rows(), 3 + 6);
  const auto& V = f.range_basis().range_to_joint();
  for (int i = 0; i < 3; ++i) {
    EXPECT_LE((p.C.row(3 + 2 * i) + V.row(i)).norm(), 1e-15);  // −(+e_i) V_r Σ_r⁻¹
    EXPECT_LE((p.C.row(3 + 2 * i + 1) - V.row(i)).norm(), 1e-15);
    EXPECT_DOUBLE_EQ(p.u(3 + 2 * i), 3.0 * (q(i) + 1.0));
    EXPECT_DOUBLE_EQ(p.u(3 + 2 * i + 1), 3.0 * (1.0 - q(i)));
    EXPECT_EQ(p.l(3 + 2 * i), -kInf);
  }
}

TEST(ConfigurationFilter, ConfigurationErrorsThrowNamingTheProblem) {
  const Eigen::Vector3d lo(-1, -1, -1), hi(1, 1, 1);
  EXPECT_INVALID(SafetyFilter(settings_for(3, 4, FeasibilityMode::RangeSpace), {}, limits_set(lo, hi, 1.0)),
                 "n_active = 3 joints but the filter has joint_dim = 4");
  EXPECT_INVALID(SafetyFilter(settings_for(3, 3, FeasibilityMode::RangeSpace, 0.01), {}, limits_set(lo, hi, 150.0)),
                 "exceeds the sample-and-hold bound 1/dt = 100");
  SafetyFilterSettings s = settings_for(3, 3, FeasibilityMode::RangeSpace, 0.01);
  s.allow_kappa_above_sample_bound = true;
  EXPECT_NO_THROW(SafetyFilter(s, {}, limits_set(lo, hi, 150.0)));
  EXPECT_NO_THROW(SafetyFilter(settings_for(3, 3, FeasibilityMode::RangeSpace, 0.01), {}, limits_set(lo, hi, 100.0)));
}

TEST(ConfigurationFilter, BadConfigurationInputIsInvalidInputWithTheFallback) {
  std::vector<ConfigurationBarrierPtr> cb{
      std::make_shared<LinkSphereHalfSpace>(LinkSphere{0, 0.1}, Eigen::Vector3d(1, 0, 0), 0.0, 2.0)};
  auto set = std::make_shared<ConfigurationBarrierSet>(cb, 3, 1);
  SafetyFilter f(settings_for(3, 3, FeasibilityMode::RangeSpace), {}, set);
  FilterOutput out = f.make_output();
  const Eigen::Matrix3d J = Eigen::Matrix3d::Identity();
  const Eigen::Vector3d x = Eigen::Vector3d::Zero(), u_nom(1, 1, 1), q = Eigen::Vector3d::Zero();
  Eigen::Matrix3Xd points(3, 1);
  points << 1, 0, 0;
  const Eigen::MatrixXd pj = Eigen::MatrixXd::Identity(3, 3);

  ASSERT_EQ(f.filter(J, x, u_nom, q, points, pj, out), Status::Solved);
  EXPECT_DOUBLE_EQ(out.configuration_h(0), 0.9);

  EXPECT_EQ(f.filter(J, x, u_nom, out), Status::InvalidInput);
  EXPECT_EQ(out.input_error, InputError::ConfigurationMissing);
  EXPECT_TRUE(std::isnan(out.configuration_h(0)));
  EXPECT_EQ(out.qdot.norm(), 0.0);

  EXPECT_EQ(f.filter(J, x, u_nom, Eigen::Vector2d::Zero(), points, pj, out), Status::InvalidInput);
  EXPECT_EQ(out.input_error, InputError::ConfigurationSize);
  EXPECT_EQ(f.filter(J, x, u_nom, q, Eigen::Matrix3Xd::Zero(3, 2), pj, out), Status::InvalidInput);
  EXPECT_EQ(out.input_error, InputError::ConfigurationSize);
  EXPECT_EQ(f.filter(J, x, u_nom, q, points, Eigen::MatrixXd::Zero(3, 2), out), Status::InvalidInput);
  EXPECT_EQ(out.input_error, InputError::ConfigurationSize);

  Eigen::Matrix3Xd bad = points;
  bad(1, 0) = std::numeric_limits<double>::quiet_NaN();
  EXPECT_EQ(f.filter(J, x, u_nom, q, bad, pj, out), Status::InvalidInput);
  EXPECT_EQ(out.input_error, InputError::BarrierNotFinite);
  EXPECT_TRUE(std::isnan(out.configuration_h(0)));
  EXPECT_EQ(out.configuration_hdot(0), 0.0);
  bad = points;
  bad(0, 0) = 1e120;  // h = 1e120 − 0.1 > kMaxInputMagnitude
  EXPECT_EQ(f.filter(J, x, u_nom, q, bad, pj, out), Status::InvalidInput);
  EXPECT_EQ(out.input_error, InputError::BarrierMagnitude);

  // An output of a filter without the set does not fit.
  SafetyFilter plain(settings_for(3, 3, FeasibilityMode::RangeSpace));
  FilterOutput small = plain.make_output();
  EXPECT_EQ(small.configuration_h.size(), 0);
  EXPECT_EQ(f.filter(J, x, u_nom, q, points, pj, small), Status::InvalidInput);
  EXPECT_EQ(small.input_error, InputError::OutputSize);
  // A filter without a set ignores the configuration input.
  EXPECT_EQ(plain.filter(J, x, u_nom, Eigen::Vector2d::Zero(), points, pj, small), Status::Solved);

  // Starting inside the half-space (h < 0) with the wall demanding motion: still solved, moving out.
  points << -0.5, 0, 0;
  ASSERT_EQ(f.filter(J, x, -u_nom, q, points, pj, out), Status::Solved);
  EXPECT_NEAR(out.configuration_hdot(0), -2.0 * out.configuration_h(0), 1e-9);
}

TEST(ConfigurationFilter, StepWithConfigurationBarriersAllocatesNothing) {
  std::mt19937_64 rng(7);
  const int m = 6, n = 6, P = 10;
  const Eigen::MatrixXd J = random_matrix(rng, m, n);
  Eigen::Matrix3Xd points = random_matrix(rng, 3, P);
  const Eigen::MatrixXd pj = random_matrix(rng, 3 * P, n);
  const Eigen::VectorXd q = Eigen::VectorXd::Zero(n);
  std::vector<ConfigurationBarrierPtr> cb{std::make_shared<JointPositionLimits>(
      Eigen::VectorXd::Constant(n, -2.0), Eigen::VectorXd::Constant(n, 2.0), 0.05, 5.0)};
  for (int i = 0; i < P; ++i)
    cb.push_back(std::make_shared<LinkSphereHalfSpace>(LinkSphere{i, 0.05}, Eigen::Vector3d(0, 0, 1),
                                                       points(2, i) - 0.2, 5.0));
  auto set = std::make_shared<ConfigurationBarrierSet>(cb, n, P, 0.01);
  for (FeasibilityMode mode : kModes) {
    SafetyFilterSettings s = settings_for(m, n, mode, 0.01);
    s.joint_velocity_limit = Eigen::VectorXd::Constant(n, 2.0);
    SafetyFilter f(s, {}, set);
    FilterOutput out = f.make_output();
    const Eigen::VectorXd u_nom = random_vector(rng, m, 5.0), x = Eigen::VectorXd::Zero(m);
    ASSERT_TRUE(is_success(f.filter(J, x, u_nom, q, points, pj, out)));
    rangeguard_test::AllocationCounter counter;
    for (int k = 0; k < 20; ++k) f.filter(J, x, u_nom, q, points, pj, out);
    EXPECT_EQ(counter.count(), 0) << to_string(mode);
  }
}

// Configuration barriers of the Eigen-only core (rangeguard/configuration_barriers.hpp):
// finite-difference checks of every gradient through a synthetic smooth kinematic map,
// closed-form values, bad inputs of every constructor argument, set validation, filter rows and
// allocation-free evaluation. (Through the real Panda kinematics: test_link_points.cpp.)
// Eigen only: built with the core tests (tests/cpp/CMakeLists.txt), robot layer or not.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <memory>
#include <random>

#include "rangeguard/configuration_barriers.hpp"
#include "rangeguard/se3.hpp"
#include "fd_support.hpp"
#include "test_support.hpp"

using namespace rangeguard;
using rangeguard_test::numeric_jacobian;

namespace {

/// p_i(q) = c_i + M_i [sin q; cos q]: a smooth map R^n -> R^{3P} with a closed-form Jacobian.
struct SyntheticKinematics {
  int n, P;
  Eigen::Matrix3Xd c;
  std::vector<Eigen::MatrixXd> M;  // 3 × 2n each
  SyntheticKinematics(int n_, int P_, std::mt19937_64& rng, double scale = 0.3) : n(n_), P(P_), c(3, P_) {
    std::normal_distribution<double> g;
    for (int i = 0; i < P; ++i) {
      for (int k = 0; k < 3; ++k) c(k, i) = g(rng);
      Eigen::MatrixXd m(3, 2 * n);
      for (int r = 0; r < 3; ++r)
        for (int k = 0; k < 2 * n; ++k) m(r, k) = scale * g(rng);
      M.push_back(m);
    }
  }
  Eigen::Matrix3Xd points(const Eigen::VectorXd& q) const {
    Eigen::VectorXd sc(2 * n);
    sc << q.array().sin().matrix(), q.array().cos().matrix();
    Eigen::Matrix3Xd p(3, P);
    for (int i = 0; i < P; ++i) p.col(i) = c.col(i) + M[static_cast<std::size_t>(i)] * sc;
    return p;
  }
  Eigen::MatrixXd jacobians(const Eigen::VectorXd& q) const {
    Eigen::MatrixXd D = Eigen::MatrixXd::Zero(2 * n, n);
    for (int k = 0; k < n; ++k) {
      D(k, k) = std::cos(q(k));
      D(n + k, k) = -std::sin(q(k));
    }
    Eigen::MatrixXd J(3 * P, n);
    for (int i = 0; i < P; ++i) J.middleRows(3 * i, 3) = M[static_cast<std::size_t>(i)] * D;
    return J;
  }
};

Eigen::VectorXd eval_h(const ConfigurationBarrier& b, const SyntheticKinematics& k, const Eigen::VectorXd& q) {
  Eigen::VectorXd h(b.num_rows());
  Eigen::MatrixXd dh(b.num_rows(), q.size());
  EXPECT_TRUE(b.evaluate(q, k.points(q), k.jacobians(q), h, dh));
  return h;
}

void expect_gradient_matches(const ConfigurationBarrier& b, const SyntheticKinematics& k, const Eigen::VectorXd& q,
                             double tol = 1e-7) {
  Eigen::VectorXd h(b.num_rows());
  Eigen::MatrixXd dh(b.num_rows(), q.size());
  ASSERT_TRUE(b.evaluate(q, k.points(q), k.jacobians(q), h, dh)) << b.name();
  const Eigen::MatrixXd fd = numeric_jacobian([&](const Eigen::VectorXd& x) { return eval_h(b, k, x); }, q);
  EXPECT_LE((dh - fd).cwiseAbs().maxCoeff(), tol) << b.kind() << "\nanalytic\n" << dh << "\nfd\n" << fd;
}

}  // namespace

TEST(ConfigurationBarriers, GradientsMatchFiniteDifferences) {
  std::mt19937_64 rng(rangeguard_test::seed());
  std::normal_distribution<double> g;
  const int n = 6, P = 4;
  for (int trial = 0; trial < rangeguard_test::count(20); ++trial) {
    SyntheticKinematics k(n, P, rng);
    Eigen::VectorXd q(n);
    for (int i = 0; i < n; ++i) q(i) = g(rng);
    const Eigen::Vector3d v(g(rng), g(rng), g(rng));
    Eigen::VectorXd lo = Eigen::VectorXd::Constant(n, -3.0), hi = Eigen::VectorXd::Constant(n, 3.0);
    expect_gradient_matches(JointPositionLimits(lo, hi, 0.1, 5.0), k, q);
    expect_gradient_matches(LinkSphereObstacle({1, 0.05}, v, 0.2, 5.0), k, q);
    expect_gradient_matches(LinkSphereHalfSpace({2, 0.05}, v, 0.3, 5.0), k, q);
    expect_gradient_matches(LinkSpherePair({0, 0.05}, {3, 0.1}, 5.0), k, q);
    // Box: the point is almost surely not on a kink (face boundary / medial surface).
    const Eigen::Matrix3d R = se3::exp_so3(Eigen::Vector3d(g(rng), g(rng), g(rng)));
    expect_gradient_matches(LinkSphereBox({1, 0.05}, v, R, Eigen::Vector3d(0.3, 0.5, 0.2), 5.0), k, q);
    expect_gradient_matches(LinkSphereBox({0, 0.05}, k.points(q).col(0) + Eigen::Vector3d(0.01, -0.02, 0.015),
                                          Eigen::Vector3d(0.3, 0.5, 0.2), 5.0),
                            k, q);  // inside the box
  }
}

TEST(ConfigurationBarriers, ClosedFormValues) {
  Eigen::Matrix3Xd pts(3, 2);
  pts << 1.0, 0.0, 2.0, 0.0, 0.0, 0.0;  // p0 = (1, 2, 0), p1 = (0, 0, 0)
  Eigen::MatrixXd Jp = Eigen::MatrixXd::Zero(6, 2);
  Jp(0, 0) = 1.0;  // p0 moves along x with q0
  Jp(4, 1) = 1.0;  // p1 moves along y with q1
  const Eigen::Vector2d q(0.5, -0.5);
  Eigen::VectorXd h(1);
  Eigen::MatrixXd dh(1, 2);

  ASSERT_TRUE(LinkSphereObstacle({0, 0.1}, Eigen::Vector3d(1, 0, 0), 0.4, 1.0).evaluate(q, pts, Jp, h, dh));
  EXPECT_NEAR(h(0), 2.0 - 0.5, 1e-15);
  EXPECT_NEAR(dh(0, 0), 0.0, 1e-15);  // e = (0, 1, 0), p0 moves along x

  ASSERT_TRUE(LinkSphereHalfSpace({0, 0.1}, Eigen::Vector3d(2, 0, 0), 1.0, 1.0).evaluate(q, pts, Jp, h, dh));
  EXPECT_NEAR(h(0), 1.0 - 0.5 - 0.1, 1e-15);  // n = x, d = 0.5
  EXPECT_NEAR(dh(0, 0), 1.0, 1e-15);

  ASSERT_TRUE(LinkSpherePair({0, 0.1}, {1, 0.2}, 1.0).evaluate(q, pts, Jp, h, dh));
  EXPECT_NEAR(h(0), std::sqrt(5.0) - 0.3, 1e-15);
  EXPECT_NEAR(dh(0, 0), 1.0 / std::sqrt(5.0), 1e-15);
  EXPECT_NEAR(dh(0, 1), -2.0 / std::sqrt(5.0), 1e-15);

  // Box [−1, 1]³ at the origin: face, edge, corner, inside.
  LinkSphereBox box({0, 0.0}, Eigen::Vector3d::Zero(), Eigen::Vector3d::Ones(), 1.0);
  Eigen::Vector3d grad;
  EXPECT_NEAR(box.signed_distance(Eigen::Vector3d(3, 0.5, 0), grad), 2.0, 1e-15);
  EXPECT_TRUE(grad.isApprox(Eigen::Vector3d(1, 0, 0)));
  EXPECT_NEAR(box.signed_distance(Eigen::Vector3d(2, 2, 0), grad), std::sqrt(2.0), 1e-15);
  EXPECT_TRUE(grad.isApprox(Eigen::Vector3d(1, 1, 0) / std::sqrt(2.0)));
  EXPECT_NEAR(box.signed_distance(Eigen::Vector3d(-2, -2, 2), grad), std::sqrt(3.0), 1e-15);
  EXPECT_NEAR(box.signed_distance(Eigen::Vector3d(0.2, -0.7, 0.1), grad), -0.3, 1e-15);
  EXPECT_TRUE(grad.isApprox(Eigen::Vector3d(0, -1, 0)));
  // Oriented: the box rotated 90° about z has its long axis along y.
  const Eigen::Matrix3d Rz = se3::exp_so3(Eigen::Vector3d(0, 0, M_PI / 2));
  LinkSphereBox obox({0, 0.0}, Eigen::Vector3d::Zero(), Rz, Eigen::Vector3d(2, 1, 1), 1.0);
  EXPECT_NEAR(obox.signed_distance(Eigen::Vector3d(0, 3, 0), grad), 1.0, 1e-12);
  EXPECT_NEAR(obox.signed_distance(Eigen::Vector3d(3, 0, 0), grad), 2.0, 1e-12);
  // Continuity across the surface: just outside and just inside a face.
  EXPECT_NEAR(box.signed_distance(Eigen::Vector3d(1 + 1e-9, 0.3, 0.2), grad),
              box.signed_distance(Eigen::Vector3d(1 - 1e-9, 0.3, 0.2), grad), 3e-9);

  JointPositionLimits lim(Eigen::Vector2d(-1, -2), Eigen::Vector2d(1, 2), 0.1, 1.0);
  Eigen::VectorXd h4(4);
  Eigen::MatrixXd dh4(4, 2);
  ASSERT_TRUE(lim.evaluate(q, pts, Jp, h4, dh4));
  EXPECT_TRUE(h4.isApprox(Eigen::Vector4d(0.5 + 0.9, 0.9 - 0.5, -0.5 + 1.9, 1.9 + 0.5)));
  Eigen::MatrixXd dh4_expected(4, 2);
  dh4_expected << 1, 0, -1, 0, 0, 1, 0, -1;
  EXPECT_EQ(dh4, dh4_expected);
}

TEST(ConfigurationBarriers, CoincidentPointsGiveZeroGradient) {
  Eigen::Matrix3Xd pts = Eigen::Matrix3Xd::Zero(3, 2);
  const Eigen::MatrixXd Jp = Eigen::MatrixXd::Ones(6, 2);
  Eigen::VectorXd h(1);
  Eigen::MatrixXd dh(1, 2);
  ASSERT_TRUE(LinkSpherePair({0, 0.1}, {1, 0.1}, 1.0).evaluate(Eigen::Vector2d::Zero(), pts, Jp, h, dh));
  EXPECT_DOUBLE_EQ(h(0), -0.2);
  EXPECT_TRUE(dh.isZero(0));
  ASSERT_TRUE(LinkSphereObstacle({0, 0.1}, Eigen::Vector3d::Zero(), 0.1, 1.0).evaluate(Eigen::Vector2d::Zero(), pts, Jp, h, dh));
  EXPECT_TRUE(dh.isZero(0));
}

TEST(ConfigurationBarriers, EvaluateRejectsBadSizesAndNonFiniteValues) {
  LinkSphereObstacle b({1, 0.1}, Eigen::Vector3d::Zero(), 0.2, 1.0);
  Eigen::Matrix3Xd pts = Eigen::Matrix3Xd::Ones(3, 2);
  Eigen::MatrixXd Jp = Eigen::MatrixXd::Ones(6, 3);
  Eigen::VectorXd q = Eigen::VectorXd::Zero(3), h(1), h2(2);
  Eigen::MatrixXd dh(1, 3), dh_bad(1, 2);
  EXPECT_TRUE(b.evaluate(q, pts, Jp, h, dh));
  EXPECT_FALSE(b.evaluate(q, pts, Jp, h2, dh));                                     // h size
  EXPECT_FALSE(b.evaluate(q, pts, Jp, h, dh_bad));                                  // columns vs q
  EXPECT_FALSE(b.evaluate(q, Eigen::Matrix3Xd::Ones(3, 1), Jp.topRows(3), h, dh));  // too few points
  EXPECT_FALSE(b.evaluate(q, pts, Jp.topRows(3), h, dh));                           // Jacobian rows
  pts(0, 1) = std::numeric_limits<double>::quiet_NaN();
  EXPECT_FALSE(b.evaluate(q, pts, Jp, h, dh));
  JointPositionLimits lim(Eigen::Vector2d(-1, -1), Eigen::Vector2d(1, 1), 0.0, 1.0);
  Eigen::VectorXd h4(4);
  Eigen::MatrixXd dh4(4, 3);
  EXPECT_FALSE(lim.evaluate(q, pts, Jp, h4, dh4));  // 3 joints for a 2-joint barrier
  Eigen::MatrixXd dh42(4, 2);
  EXPECT_FALSE(lim.evaluate(Eigen::Vector2d(0, std::nan("")), pts, Jp, h4, dh42));
}

TEST(ConfigurationBarriers, BadConstructorArgumentsThrowNamingTheProblem) {
  const Eigen::Vector3d z = Eigen::Vector3d::Zero(), one = Eigen::Vector3d::Ones();
  const double inf = std::numeric_limits<double>::infinity(), nan = std::nan("");
  // kappa (every barrier shares the base check)
  EXPECT_INVALID_ARG_WITH(LinkSphereObstacle({0, 0.1}, z, 0.1, 0.0), "kappa");
  EXPECT_INVALID_ARG_WITH(LinkSphereObstacle({0, 0.1}, z, 0.1, inf), "kappa");
  EXPECT_INVALID_ARG_WITH(LinkSpherePair({0, 0.1}, {1, 0.1}, -1.0), "kappa");
  // link sphere
  EXPECT_INVALID_ARG_WITH(LinkSphereObstacle({-1, 0.1}, z, 0.1, 1.0), "link point index");
  EXPECT_INVALID_ARG_WITH(LinkSphereObstacle({0, -0.1}, z, 0.1, 1.0), "link sphere radius");
  EXPECT_INVALID_ARG_WITH(LinkSphereHalfSpace({0, nan}, one, 0.0, 1.0), "link sphere radius");
  EXPECT_INVALID_ARG_WITH(LinkSphereBox({-2, 0.1}, z, one, 1.0), "link point index");
  // sphere obstacle
  EXPECT_INVALID_ARG_WITH(LinkSphereObstacle({0, 0.1}, Eigen::Vector3d(nan, 0, 0), 0.1, 1.0), "center");
  EXPECT_INVALID_ARG_WITH(LinkSphereObstacle({0, 0.1}, z, -1.0, 1.0), "obstacle radius");
  // half-space
  EXPECT_INVALID_ARG_WITH(LinkSphereHalfSpace({0, 0.1}, z, 0.0, 1.0), "normal");
  EXPECT_INVALID_ARG_WITH(LinkSphereHalfSpace({0, 0.1}, Eigen::Vector3d(inf, 0, 0), 0.0, 1.0), "normal");
  EXPECT_INVALID_ARG_WITH(LinkSphereHalfSpace({0, 0.1}, one, nan, 1.0), "d must be finite");
  // box
  EXPECT_INVALID_ARG_WITH(LinkSphereBox({0, 0.1}, Eigen::Vector3d(0, inf, 0), one, 1.0), "center");
  EXPECT_INVALID_ARG_WITH(LinkSphereBox({0, 0.1}, z, Eigen::Vector3d(1, 0, 1), 1.0), "half_extents");
  EXPECT_INVALID_ARG_WITH(LinkSphereBox({0, 0.1}, z, 2.0 * Eigen::Matrix3d::Identity(), one, 1.0), "rotation");
  EXPECT_INVALID_ARG_WITH(LinkSphereBox({0, 0.1}, z, -Eigen::Matrix3d::Identity(), one, 1.0), "rotation");
  // pair
  EXPECT_INVALID_ARG_WITH(LinkSpherePair({1, 0.1}, {1, 0.2}, 1.0), "two different link points");
  EXPECT_INVALID_ARG_WITH(LinkSpherePair({0, 0.1}, {-1, 0.2}, 1.0), "sphere b");
  // joint limits
  EXPECT_INVALID_ARG_WITH(JointPositionLimits(Eigen::VectorXd(0), Eigen::VectorXd(0), 0.0, 1.0), "no joints");
  EXPECT_INVALID_ARG_WITH(JointPositionLimits(Eigen::Vector2d(-1, -1), Eigen::Vector3d(1, 1, 1), 0.0, 1.0), "same size");
  EXPECT_INVALID_ARG_WITH(JointPositionLimits(Eigen::Vector2d(-1, -1), Eigen::Vector2d(1, 1), -0.1, 1.0), "margin");
  EXPECT_INVALID_ARG_WITH(JointPositionLimits(Eigen::Vector2d(-1, -inf), Eigen::Vector2d(1, 1), 0.0, 1.0), "non-finite");
  EXPECT_INVALID_ARG_WITH(JointPositionLimits(Eigen::Vector2d(-1, -1), Eigen::Vector2d(1, 1), 1.0, 1.0),
                          "lower + margin < upper - margin");
}

TEST(ConfigurationBarrierSet, ValidatesSizesAndTheSampleAndHoldBound) {
  auto lim = std::make_shared<JointPositionLimits>(Eigen::Vector3d::Constant(-1), Eigen::Vector3d::Constant(1), 0.0, 10.0);
  auto sph = std::make_shared<LinkSphereObstacle>(LinkSphere{2, 0.1}, Eigen::Vector3d::Zero(), 0.2, 30.0);
  EXPECT_NO_THROW(ConfigurationBarrierSet({lim, sph}, 3, 3, 0.02));
  EXPECT_INVALID_ARG_WITH(ConfigurationBarrierSet({lim, nullptr}, 3, 3), "null");
  EXPECT_INVALID_ARG_WITH(ConfigurationBarrierSet({lim}, 4, 3), "exactly n_active");
  EXPECT_INVALID_ARG_WITH(ConfigurationBarrierSet({sph}, 3, 2), "reads link point 2");
  EXPECT_INVALID_ARG_WITH(ConfigurationBarrierSet({sph}, 3, 3, 0.05), "kappa <= 1/dt");
  EXPECT_INVALID_ARG_WITH(ConfigurationBarrierSet({sph}, 0, 3), "n_active");
  EXPECT_INVALID_ARG_WITH(ConfigurationBarrierSet({sph}, 3, -1), "num_points");
  EXPECT_INVALID_ARG_WITH(ConfigurationBarrierSet({sph}, 3, 3, -0.01), "dt");
  ConfigurationBarrierSet set({lim, sph}, 3, 3);
  EXPECT_EQ(set.num_rows(), 7);
  EXPECT_EQ(set.row_barrier(), (std::vector<int>{0, 0, 0, 0, 0, 0, 1}));
  EXPECT_DOUBLE_EQ(set.row_kappa()(6), 30.0);
}

TEST(ConfigurationBarrierSet, StacksRowsFormsFilterRowsAndAllocatesNothing) {
  std::mt19937_64 rng(rangeguard_test::seed() + 1);
  const int n = 7, P = 10, m = 9;
  SyntheticKinematics k(n, P, rng);
  std::vector<ConfigurationBarrierPtr> bs;
  bs.push_back(std::make_shared<JointPositionLimits>(Eigen::VectorXd::Constant(n, -3), Eigen::VectorXd::Constant(n, 3), 0.05, 10));
  for (int i = 0; i < P; ++i) bs.push_back(std::make_shared<LinkSphereHalfSpace>(LinkSphere{i, 0.05}, Eigen::Vector3d(0, 0, 1), -2.0, 10));
  bs.push_back(std::make_shared<LinkSphereObstacle>(LinkSphere{3, 0.05}, Eigen::Vector3d(1, 0, 0), 0.1, 10));
  bs.push_back(std::make_shared<LinkSphereBox>(LinkSphere{4, 0.05}, Eigen::Vector3d(0, 1, 0), Eigen::Vector3d::Constant(0.2), 10));
  bs.push_back(std::make_shared<LinkSpherePair>(LinkSphere{0, 0.05}, LinkSphere{9, 0.05}, 10));
  ConfigurationBarrierSet set(bs, n, P, 0.005);
  ASSERT_EQ(set.num_rows(), 2 * n + P + 3);

  const Eigen::VectorXd q = Eigen::VectorXd::LinSpaced(n, -1, 1);
  const Eigen::Matrix3Xd pts = k.points(q);
  const Eigen::MatrixXd Jp = k.jacobians(q);
  Eigen::VectorXd h(set.num_rows()), b(set.num_rows()), hdot(set.num_rows());
  Eigen::MatrixXd dh(set.num_rows(), n), A(set.num_rows(), m);
  Eigen::MatrixXd map = Eigen::MatrixXd::Random(n, m);  // stands for J† or V_r Σ_r⁻¹
  {
    rangeguard_test::AllocationCounter counter;
    for (int rep = 0; rep < 100; ++rep) {
      ASSERT_TRUE(set.evaluate(q, pts, Jp, h, dh));
      ASSERT_TRUE(set.constraint_rows(dh, h, map, A, b));
      ASSERT_TRUE(ConfigurationBarrierSet::rate(dh, q, hdot));
    }
    EXPECT_EQ(counter.count(), 0);
  }
  // Stacked values equal the barriers' own; rows are −∂h/∂q · map ≤ κh.
  int off = 0;
  for (const auto& bar : bs) {
    Eigen::VectorXd hb(bar->num_rows());
    Eigen::MatrixXd db(bar->num_rows(), n);
    ASSERT_TRUE(bar->evaluate(q, pts, Jp, hb, db));
    EXPECT_EQ(h.segment(off, bar->num_rows()), hb);
    EXPECT_EQ(dh.middleRows(off, bar->num_rows()), db);
    off += bar->num_rows();
  }
  EXPECT_LE((A + dh * map).cwiseAbs().maxCoeff(), 1e-13);
  EXPECT_LE((b - set.row_kappa().cwiseProduct(h)).cwiseAbs().maxCoeff(), 0.0);
  EXPECT_FALSE(set.evaluate(q.head(n - 1), pts, Jp, h, dh));
  EXPECT_FALSE(set.constraint_rows(dh, h, map.topRows(n - 1), A, b));
  // A non-finite value read only by the joint limits (q) or only by one half-space (point 5 and
  // its Jacobian rows), which the set evaluates without their virtual evaluate(), is reported.
  const double nan = std::numeric_limits<double>::quiet_NaN(), inf = std::numeric_limits<double>::infinity();
  Eigen::VectorXd q_bad = q;
  q_bad(2) = nan;
  EXPECT_FALSE(set.evaluate(q_bad, pts, Jp, h, dh));
  Eigen::Matrix3Xd pts_bad = pts;
  pts_bad(2, 5) = inf;
  EXPECT_FALSE(set.evaluate(q, pts_bad, Jp, h, dh));
  Eigen::MatrixXd Jp_bad = Jp;
  Jp_bad(3 * 5 + 2, 4) = nan;
  EXPECT_FALSE(set.evaluate(q, pts, Jp_bad, h, dh));
  EXPECT_TRUE(set.evaluate(q, pts, Jp, h, dh));
}

// constraint_rows and rate run blocked column loops (SSE2: four rows of two columns at a time). Every
// entry must still be the plain per-entry sum, in order from j = 0, to the bit: A(r, c) = −(0 + Σ_j
// dh(r, j) map(j, c)), hdot(r) = dh(r, 0) q̇_0 + Σ_{j ≥ 1} dh(r, j) q̇_j. Sizes cover the blocks' tails
// (rows not a multiple of 4, an odd number of columns); an overflowing or NaN entry anywhere is reported.
TEST(ConfigurationBarrierSet, ConstraintRowsAndRateAreThePerEntrySumsToTheBitAndReportOverflow) {
  std::mt19937_64 rng(rangeguard_test::seed() + 7);
  std::normal_distribution<double> normal;
  for (const int n : {1, 2, 3, 7}) {
    for (const int rows_wanted : {1, 3, 4, 5, 8, 14, 27}) {
      const int limits = rows_wanted >= 2 * n ? 1 : 0;
      const int spheres = rows_wanted - 2 * n * limits;
      if (spheres < 0) continue;
      std::vector<ConfigurationBarrierPtr> bs;
      if (limits)
        bs.push_back(std::make_shared<JointPositionLimits>(Eigen::VectorXd::Constant(n, -3), Eigen::VectorXd::Constant(n, 3), 0.0, 10));
      for (int i = 0; i < spheres; ++i)
        bs.push_back(std::make_shared<LinkSphereHalfSpace>(LinkSphere{0, 0.05}, Eigen::Vector3d(0, 0, 1), -2.0, 10));
      ConfigurationBarrierSet set(bs, n, 1);
      const int R = set.num_rows();
      ASSERT_EQ(R, rows_wanted);
      for (const int cols : {1, 2, 5, 7}) {
        Eigen::MatrixXd dh(R, n), map(n, cols), A(R, cols);
        Eigen::VectorXd h(R), b(R), qd(n), hdot(R);
        for (auto* M : {&dh, &map})
          for (Eigen::Index k = 0; k < M->size(); ++k) M->data()[k] = normal(rng);
        for (Eigen::Index k = 0; k < R; ++k) h(k) = normal(rng);
        for (Eigen::Index k = 0; k < n; ++k) qd(k) = normal(rng);
        ASSERT_TRUE(set.constraint_rows(dh, h, map, A, b));
        ASSERT_TRUE(ConfigurationBarrierSet::rate(dh, qd, hdot));
        for (int r = 0; r < R; ++r) {
          for (int c = 0; c < cols; ++c) {
            double s = 0.0;
            for (int j = 0; j < n; ++j) s += dh(r, j) * map(j, c);
            ASSERT_EQ(A(r, c), -s) << "n " << n << ", rows " << R << ", cols " << cols << ", entry " << r << ", " << c;
          }
          double s = dh(r, 0) * qd(0);
          for (int j = 1; j < n; ++j) s += dh(r, j) * qd(j);
          ASSERT_EQ(hdot(r), s) << "n " << n << ", rows " << R << ", entry " << r;
        }
        // An upper triangular map (RangeBasis::range_to_joint() after the QR path): with the flag,
        // column c sums j = 0..c only, to the bit, and equals the full product (the skipped terms
        // are products with zeros); an overflow in the part it reads is still reported.
        const Eigen::MatrixXd tri = map.triangularView<Eigen::Upper>();
        Eigen::MatrixXd At(R, cols), Af(R, cols);
        Eigen::VectorXd bt(R), bf(R);
        ASSERT_TRUE(set.constraint_rows(dh, h, tri, At, bt, true));
        ASSERT_TRUE(set.constraint_rows(dh, h, tri, Af, bf, false));
        EXPECT_EQ(bt, bf);
        for (int r = 0; r < R; ++r)
          for (int c = 0; c < cols; ++c) {
            double s = 0.0;
            for (int j = 0; j <= std::min(c, n - 1); ++j) s += dh(r, j) * tri(j, c);
            ASSERT_EQ(At(r, c), -s) << "triangular, n " << n << ", rows " << R << ", cols " << cols << ", entry " << r << ", " << c;
            ASSERT_EQ(At(r, c), Af(r, c)) << "triangular against full, entry " << r << ", " << c;
          }
        // The flag with a map that is not upper triangular (random entries below the diagonal, or one
        // NaN there) is refused, not summed as if they were zeros.
        if (n > 1) {
          EXPECT_FALSE(set.constraint_rows(dh, h, map, At, bt, true)) << "n " << n << ", cols " << cols;
          Eigen::MatrixXd tri_nan = tri;
          tri_nan(n - 1, 0) = std::numeric_limits<double>::quiet_NaN();
          EXPECT_FALSE(set.constraint_rows(dh, h, tri_nan, At, bt, true)) << "n " << n << ", cols " << cols;
        }
        for (const int r : {0, R - 1})
          for (const int c : {0, cols - 1}) {
            Eigen::MatrixXd dh_bad = dh, tri_bad = tri;
            dh_bad.row(r).setConstant(1e300);
            tri_bad.col(c).head(std::min(c + 1, n)).setConstant(1e300);
            EXPECT_FALSE(set.constraint_rows(dh_bad, h, tri_bad, At, bt, true)) << "triangular, entry " << r << ", " << c;
          }
        // One entry of A overflows (or is NaN), in a block or in a tail, first or last column.
        for (const int r : {0, R - 1}) {
          for (const int c : {0, cols - 1}) {
            for (const double big : {1e300, std::numeric_limits<double>::quiet_NaN()}) {
              Eigen::MatrixXd dh_bad = dh, map_bad = map;
              dh_bad.row(r).setConstant(big);
              map_bad.col(c).setConstant(1e300);
              // Only entry (r, c) has both factors large; with 1e300 · 1e300 it overflows.
              EXPECT_FALSE(set.constraint_rows(dh_bad, h, map_bad, A, b)) << "entry " << r << ", " << c << ", " << big;
            }
          }
          Eigen::MatrixXd dh_bad = dh;
          dh_bad(r, 0) = 1e300;
          Eigen::VectorXd qd_bad = qd;
          qd_bad(0) = 1e300;
          EXPECT_FALSE(ConfigurationBarrierSet::rate(dh_bad, qd_bad, hdot)) << "row " << r;
        }
      }
    }
  }
}

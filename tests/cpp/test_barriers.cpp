// Tests of the Table I barriers: values against the closed forms written out here, gradients
// against central finite differences of h, row layout in strided views, and constructor errors.
#include <gtest/gtest.h>

#include <Eigen/Dense>
#include <cmath>
#include <functional>
#include <limits>
#include <random>
#include <stdexcept>
#include <string>

#include "rangeguard/barriers.hpp"
#include "test_reference.hpp"
#include "test_support.hpp"

using Eigen::MatrixXd;
using Eigen::VectorXd;
using namespace rangeguard;
using rangeguard_test::random_vector;

namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
constexpr double kInf = std::numeric_limits<double>::infinity();


/// h of a barrier at x (all rows).
VectorXd h_at(const Barrier& b, const VectorXd& x) {
  VectorXd h(b.num_rows());
  MatrixXd G(b.num_rows(), x.size());
  EXPECT_TRUE(b.evaluate(x, h, G));
  return h;
}

/// Central finite-difference Jacobian of h (rows x m).
MatrixXd fd_gradient(const Barrier& b, const VectorXd& x, double step = 1e-6) {
  MatrixXd G(b.num_rows(), x.size());
  for (int j = 0; j < x.size(); ++j) {
    VectorXd xp = x, xm = x;
    xp(j) += step;
    xm(j) -= step;
    G.col(j) = (h_at(b, xp) - h_at(b, xm)) / (2.0 * step);
  }
  return G;
}

/// Evaluates into rows [row, row + num_rows) of a larger, prefilled matrix (as the filters do)
/// and checks that nothing outside those rows is touched.
void evaluate_in_block(const Barrier& b, const VectorXd& x, VectorXd& h, MatrixXd& G) {
  const int k = b.num_rows(), m = static_cast<int>(x.size());
  const int row = 1;
  MatrixXd big = MatrixXd::Constant(k + 3, m, 7.0);
  VectorXd hbig = VectorXd::Constant(k + 3, 7.0);
  EXPECT_TRUE(b.evaluate(x, hbig.segment(row, k), big.middleRows(row, k)));
  for (int i = 0; i < k + 3; ++i) {
    if (i >= row && i < row + k) continue;
    EXPECT_EQ(hbig(i), 7.0) << "row " << i << " of h written";
    EXPECT_TRUE((big.row(i).array() == 7.0).all()) << "row " << i << " of dh/dx written";
  }
  h = hbig.segment(row, k);
  G = big.middleRows(row, k);
}


// A smooth user constraint on R^m: c(x) = sin(x0) x1 + ½‖x‖² − 0.3 + x_{m-1}³ (needs m ≥ 2).
double user_c(const Eigen::Ref<const VectorXd>& x, GradientRef grad) {
  const int m = static_cast<int>(x.size());
  grad = x;
  grad(0) += std::cos(x(0)) * x(1);
  grad(1) += std::sin(x(0));
  grad(m - 1) += 3.0 * x(m - 1) * x(m - 1);
  return std::sin(x(0)) * x(1) + 0.5 * x.squaredNorm() - 0.3 + x(m - 1) * x(m - 1) * x(m - 1);
}

}  // namespace

TEST(Barriers, SphereValueAndGradientOnOffsetBlock) {
  std::mt19937_64 rng(rangeguard_test::seed());
  std::uniform_int_distribution<int> dim(1, 4), off(0, 4);
  std::uniform_real_distribution<double> rad(0.0, 1.0);
  const int cases = rangeguard_test::count(200);
  for (int c = 0; c < cases; ++c) {
    const int k = dim(rng), offset = off(rng), m = offset + k + off(rng);
    const VectorXd center = random_vector(rng, k);
    const double radius = rad(rng);
    SphereObstacle s(center, radius, 2.5, offset, "obs");
    EXPECT_EQ(s.num_rows(), 1);
    EXPECT_EQ(s.min_task_dim(), offset + k);
    EXPECT_STREQ(s.kind(), "sphere");
    EXPECT_EQ(s.name(), "obs");
    EXPECT_EQ(s.kappa(), 2.5);
    EXPECT_EQ(s.radius(), radius);
    EXPECT_EQ(s.offset(), offset);
    EXPECT_EQ(s.center(), center);
    const VectorXd x = random_vector(rng, m);
    VectorXd h;
    MatrixXd G;
    evaluate_in_block(s, x, h, G);
    // Closed form written independently.
    double href = -radius * radius;
    for (int i = 0; i < k; ++i) href += (x(offset + i) - center(i)) * (x(offset + i) - center(i));
    EXPECT_NEAR(h(0), href, 1e-12);
    for (int j = 0; j < m; ++j) {
      const double gref = (j >= offset && j < offset + k) ? 2.0 * (x(j) - center(j - offset)) : 0.0;
      EXPECT_NEAR(G(0, j), gref, 1e-12) << "column " << j;
    }
    EXPECT_LE((G - fd_gradient(s, x)).cwiseAbs().maxCoeff(), 1e-6);
  }
}

TEST(Barriers, SphereAtPaperExample2) {
  // h = ‖x − x_obs‖² − r² at x0 = (r + δ, 0), r = 0.2, δ = 0.02: h = 0.22² − 0.2².
  Eigen::Vector2d c(0.0, 0.0);
  SphereObstacle s(c, 0.2, 15.0);
  VectorXd x(2);
  x << 0.22, 0.0;
  const VectorXd h = h_at(s, x);
  EXPECT_NEAR(h(0), 0.22 * 0.22 - 0.04, 1e-15);
  // Inside the sphere h < 0, on its surface 0.
  x << 0.1, 0.0;
  EXPECT_LT(h_at(s, x)(0), 0.0);
  x << 0.0, 0.2;
  EXPECT_NEAR(h_at(s, x)(0), 0.0, 1e-15);
}

TEST(Barriers, HalfSpaceNormalizedAndScaled) {
  // n = (3, 4), d = 10: stored as n = (0.6, 0.8), d = 2; h = nᵀp − d is the signed distance.
  Eigen::Vector2d n(3.0, 4.0);
  HalfSpace w(n, 10.0, 1.0, 1, "wall");
  EXPECT_NEAR(w.normal()(0), 0.6, 1e-15);
  EXPECT_NEAR(w.normal()(1), 0.8, 1e-15);
  EXPECT_NEAR(w.d(), 2.0, 1e-15);
  EXPECT_EQ(w.offset(), 1);
  EXPECT_EQ(w.min_task_dim(), 3);
  EXPECT_STREQ(w.kind(), "half_space");
  VectorXd x(4);
  x << 100.0, 1.0, 2.0, -50.0;
  VectorXd h;
  MatrixXd G;
  evaluate_in_block(w, x, h, G);
  EXPECT_NEAR(h(0), 0.6 * 1.0 + 0.8 * 2.0 - 2.0, 1e-14);
  EXPECT_NEAR(G(0, 0), 0.0, 0.0);
  EXPECT_NEAR(G(0, 1), 0.6, 1e-15);
  EXPECT_NEAR(G(0, 2), 0.8, 1e-15);
  EXPECT_NEAR(G(0, 3), 0.0, 0.0);

  std::mt19937_64 rng(rangeguard_test::seed() + 1);
  std::uniform_int_distribution<int> dim(1, 4), off(0, 3);
  for (int c = 0; c < rangeguard_test::count(200); ++c) {
    const int k = dim(rng), offset = off(rng), m = offset + k + off(rng);
    const VectorXd normal = random_vector(rng, k, 3.0);
    const double d = random_vector(rng, 1)(0);
    HalfSpace hs(normal, d, 0.7, offset);
    const double nn = normal.norm();
    EXPECT_NEAR(hs.normal().norm(), 1.0, 1e-14);
    EXPECT_LE((hs.normal() - normal / nn).norm(), 1e-14);
    EXPECT_NEAR(hs.d(), d / nn, 1e-14 * (1.0 + std::abs(d / nn)));
    const VectorXd xx = random_vector(rng, m);
    evaluate_in_block(hs, xx, h, G);
    // The same half-space {p : normalᵀp ≥ d} with h the signed distance.
    EXPECT_NEAR(h(0), (normal.dot(xx.segment(offset, k)) - d) / nn, 1e-12);
    EXPECT_LE((G - fd_gradient(hs, xx)).cwiseAbs().maxCoeff(), 1e-7);
    EXPECT_EQ(G.leftCols(offset).norm(), 0.0);
    EXPECT_EQ(G.rightCols(m - offset - k).norm(), 0.0);
  }
}

TEST(Barriers, GeneralInequalityUsesCallback) {
  std::mt19937_64 rng(rangeguard_test::seed() + 2);
  std::uniform_int_distribution<int> dim(2, 7);
  for (int c = 0; c < rangeguard_test::count(200); ++c) {
    const int m = dim(rng);
    GeneralInequality gi(user_c, m, 3.0, "user");
    EXPECT_EQ(gi.num_rows(), 1);
    EXPECT_EQ(gi.min_task_dim(), m);
    EXPECT_STREQ(gi.kind(), "inequality");
    EXPECT_EQ(gi.name(), "user");
    const VectorXd x = random_vector(rng, m);
    VectorXd h;
    MatrixXd G;
    evaluate_in_block(gi, x, h, G);
    const double cref = std::sin(x(0)) * x(1) + 0.5 * x.squaredNorm() - 0.3 + std::pow(x(m - 1), 3);
    EXPECT_NEAR(h(0), cref, 1e-12);
    const MatrixXd Gfd = fd_gradient(gi, x);
    EXPECT_LE((G - Gfd).cwiseAbs().maxCoeff(), 1e-6 * std::max(1.0, Gfd.cwiseAbs().maxCoeff()));
  }
}

TEST(Barriers, GeneralInequalityPartialGradientIsZeroFilled) {
  // A callback that writes only some gradient entries: the rest must be zero, not stale.
  GeneralInequality gi(
      [](const Eigen::Ref<const VectorXd>& x, GradientRef g) {
        g(1) = 2.0;
        return 2.0 * x(1) + 1.0;
      },
      3, 1.0);
  VectorXd x(3);
  x << 5.0, 1.0, -2.0;
  VectorXd h;
  MatrixXd G;
  evaluate_in_block(gi, x, h, G);  // the block is prefilled with 7s
  EXPECT_EQ(h(0), 3.0);
  EXPECT_EQ(G(0, 0), 0.0);
  EXPECT_EQ(G(0, 1), 2.0);
  EXPECT_EQ(G(0, 2), 0.0);
}

TEST(Barriers, RelaxedEqualityTwoRows) {
  // h₊ = ε − c, h₋ = ε + c (paper eq. 28), gradients ∓∂c/∂x.
  std::mt19937_64 rng(rangeguard_test::seed() + 3);
  std::uniform_int_distribution<int> dim(2, 6);
  std::uniform_real_distribution<double> eps(0.0, 0.1);
  for (int c = 0; c < rangeguard_test::count(200); ++c) {
    const int m = dim(rng);
    const double e = eps(rng);
    RelaxedEquality re(user_c, m, e, 2.0, "eq");
    EXPECT_EQ(re.num_rows(), 2);
    EXPECT_EQ(re.min_task_dim(), m);
    EXPECT_EQ(re.epsilon(), e);
    EXPECT_STREQ(re.kind(), "relaxed_equality");
    const VectorXd x = random_vector(rng, m);
    VectorXd h;
    MatrixXd G;
    evaluate_in_block(re, x, h, G);
    const double cref = std::sin(x(0)) * x(1) + 0.5 * x.squaredNorm() - 0.3 + std::pow(x(m - 1), 3);
    EXPECT_NEAR(h(0), e - cref, 1e-12);
    EXPECT_NEAR(h(1), e + cref, 1e-12);
    const MatrixXd Gfd = fd_gradient(re, x);
    EXPECT_LE((G - Gfd).cwiseAbs().maxCoeff(), 1e-6 * std::max(1.0, Gfd.cwiseAbs().maxCoeff()));
    EXPECT_LE((G.row(0) + G.row(1)).norm(), 1e-15);
  }
  // ε = 0 is allowed (exact equality written as two rows).
  RelaxedEquality exact(user_c, 3, 0.0, 1.0);
  VectorXd x(3);
  x << 0.1, 0.2, 0.3;
  const VectorXd h = h_at(exact, x);
  EXPECT_NEAR(h(0), -h(1), 1e-15);
}

TEST(Barriers, EvaluateReportsNonFiniteValues) {
  VectorXd x(3);
  x << 0.1, 0.2, 0.3;
  VectorXd h(2);
  MatrixXd G(2, 3);
  GeneralInequality nan_value([](const Eigen::Ref<const VectorXd>&, GradientRef g) { g.setZero(); return kNaN; }, 3,
                              1.0);
  EXPECT_FALSE(nan_value.evaluate(x, h.head(1), G.topRows(1)));
  GeneralInequality nan_grad(
      [](const Eigen::Ref<const VectorXd>&, GradientRef g) {
        g(2) = kInf;
        return 1.0;
      },
      3, 1.0);
  EXPECT_FALSE(nan_grad.evaluate(x, h.head(1), G.topRows(1)));
  GeneralInequality throws([](const Eigen::Ref<const VectorXd>&, GradientRef) -> double { throw std::runtime_error("x"); },
                           3, 1.0);
  EXPECT_FALSE(throws.evaluate(x, h.head(1), G.topRows(1)));
  RelaxedEquality re_nan([](const Eigen::Ref<const VectorXd>&, GradientRef g) { g.setZero(); return kNaN; }, 3, 0.1,
                         1.0);
  EXPECT_FALSE(re_nan.evaluate(x, h, G));
  RelaxedEquality re_throw([](const Eigen::Ref<const VectorXd>&, GradientRef) -> double { throw 1; }, 3, 0.1, 1.0);
  EXPECT_FALSE(re_throw.evaluate(x, h, G));
  SphereObstacle s(Eigen::Vector3d::Zero(), 0.5, 1.0);
  VectorXd xn = x;
  xn(1) = kNaN;
  EXPECT_FALSE(s.evaluate(xn, h.head(1), G.topRows(1)));
  HalfSpace w(Eigen::Vector3d::UnitX(), 0.0, 1.0);
  xn = x;
  xn(0) = kInf;
  EXPECT_FALSE(w.evaluate(xn, h.head(1), G.topRows(1)));
  EXPECT_TRUE(w.evaluate(x, h.head(1), G.topRows(1)));
}

TEST(Barriers, EvaluateDoesNotAllocate) {
  const int m = 9;
  SphereObstacle s(Eigen::Vector3d(0.1, 0.2, 0.3), 0.2, 1.0, 6);
  HalfSpace w(Eigen::Vector3d(0.0, 0.0, 2.0), 0.1, 1.0, 3);
  GeneralInequality gi(user_c, m, 1.0);
  RelaxedEquality re(user_c, m, 0.01, 1.0);
  VectorXd x = VectorXd::LinSpaced(m, -1.0, 1.0);
  VectorXd h(5);
  MatrixXd G(5, m);
  long allocations = 0;
  {
    rangeguard_test::AllocationCounter counter;
    s.evaluate(x, h.segment(0, 1), G.middleRows(0, 1));
    w.evaluate(x, h.segment(1, 1), G.middleRows(1, 1));
    gi.evaluate(x, h.segment(2, 1), G.middleRows(2, 1));
    re.evaluate(x, h.segment(3, 2), G.middleRows(3, 2));
    allocations = counter.count();
  }
  EXPECT_EQ(allocations, 0);
}

TEST(Barriers, ConstructorErrorsThrowWithUsefulMessages) {
  const Eigen::Vector3d c(0.0, 0.0, 0.0);
  const auto fn = user_c;
  // κ ≤ 0, NaN, Inf (every barrier type shares the check).
  EXPECT_INVALID(SphereObstacle(c, 0.1, 0.0), "kappa");
  EXPECT_INVALID(SphereObstacle(c, 0.1, -1.0), "kappa");
  EXPECT_INVALID(SphereObstacle(c, 0.1, kNaN), "kappa");
  EXPECT_INVALID(SphereObstacle(c, 0.1, kInf), "kappa");
  EXPECT_INVALID(HalfSpace(c + Eigen::Vector3d::UnitX(), 0.0, 0.0), "kappa");
  EXPECT_INVALID(GeneralInequality(fn, 3, -2.0), "kappa");
  EXPECT_INVALID(RelaxedEquality(fn, 3, 0.1, 0.0), "kappa");
  // The name appears in the message.
  EXPECT_INVALID(SphereObstacle(c, 0.1, -1.0, 0, "table_edge"), "table_edge");
  // Sphere: radius < 0 or non-finite, center non-finite or empty, offset < 0.
  EXPECT_INVALID(SphereObstacle(c, -0.1, 1.0), "radius");
  EXPECT_INVALID(SphereObstacle(c, kNaN, 1.0), "radius");
  EXPECT_INVALID(SphereObstacle(c, kInf, 1.0), "radius");
  EXPECT_INVALID(SphereObstacle(Eigen::Vector3d(0.0, kNaN, 0.0), 0.1, 1.0), "finite");
  EXPECT_INVALID(SphereObstacle(VectorXd(0), 0.1, 1.0), "dimension");
  EXPECT_INVALID(SphereObstacle(c, 0.1, 1.0, -1), "offset");
  EXPECT_NO_THROW(SphereObstacle(c, 0.0, 1.0));  // radius 0 (a point) is allowed
  // Half-space: zero normal, non-finite normal or d, negative offset.
  EXPECT_INVALID(HalfSpace(Eigen::Vector3d::Zero(), 0.0, 1.0), "normal");
  // A tiny but nonzero normal has a direction: it is normalized without underflow (docs/robustness.md).
  EXPECT_NEAR(HalfSpace(Eigen::Vector3d(1e-300, 0.0, 0.0), 0.0, 1.0).normal()(0), 1.0, 1e-15);
  EXPECT_INVALID(HalfSpace(Eigen::Vector3d(5e-324, 0.0, 0.0), 1.0, 1.0), "overflows");
  EXPECT_INVALID(HalfSpace(Eigen::Vector3d(kInf, 0.0, 0.0), 0.0, 1.0), "finite");
  EXPECT_INVALID(HalfSpace(Eigen::Vector3d::UnitZ(), kNaN, 1.0), "d");
  EXPECT_INVALID(HalfSpace(Eigen::Vector3d::UnitZ(), 0.0, 1.0, -2), "offset");
  // Callbacks: empty function, task_dim < 1, ε < 0 or non-finite.
  EXPECT_INVALID(GeneralInequality(ConstraintFunction{}, 3, 1.0), "empty");
  EXPECT_INVALID(RelaxedEquality(ConstraintFunction{}, 3, 0.1, 1.0), "empty");
  EXPECT_INVALID(GeneralInequality(fn, 0, 1.0), "task_dim");
  EXPECT_INVALID(RelaxedEquality(fn, 0, 0.1, 1.0), "task_dim");
  EXPECT_INVALID(RelaxedEquality(fn, 3, -0.1, 1.0), "epsilon");
  EXPECT_INVALID(RelaxedEquality(fn, 3, kNaN, 1.0), "epsilon");
}

// Bad-input suite for the C++ core (docs/robustness.md): every input a user can get wrong ends in a clear
// configuration error, or in a documented safe outcome with a readable reason. Numbers are checked
// against closed forms (the problems are chosen so that the right answer is known by hand).
#include <gtest/gtest.h>

#include <Eigen/Dense>
#include <atomic>
#include <climits>
#include <cmath>
#include <limits>
#include <memory>
#include <random>
#include <set>
#include <string>
#include <thread>
#include <vector>

#include "rangeguard/barriers.hpp"
#include "rangeguard/joint_space_filter.hpp"
#include "rangeguard/qp.hpp"
#include "rangeguard/range_basis.hpp"
#include "rangeguard/safety_filter.hpp"
#include "rangeguard/se3.hpp"
#include "rangeguard/status.hpp"
#include "test_reference.hpp"
#include "test_scenario.hpp"
#include "test_support.hpp"

using Eigen::MatrixXd;
using Eigen::VectorXd;
using namespace rangeguard;
using rangeguard_test::expect_zero_fallback;

namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
constexpr double kInf = std::numeric_limits<double>::infinity();

SafetyFilterSettings filter_settings(int m, int n, FeasibilityMode mode = FeasibilityMode::RangeSpace) {
  SafetyFilterSettings s;
  s.task_dim = m;
  s.joint_dim = n;
  s.mode = mode;
  return s;
}

JointSpaceFilterSettings joint_settings(int m, int n, double regularization = 0.0) {
  JointSpaceFilterSettings s;
  s.task_dim = m;
  s.joint_dim = n;
  s.regularization = regularization;
  return s;
}

// Wall x_0 >= 0 on a 3-D task (h = x_0, gradient e_0).
BarrierPtr wall(double kappa = 1.0) {
  return std::make_shared<HalfSpace>(Eigen::Vector3d(1.0, 0.0, 0.0), 0.0, kappa);
}

void expect_all_nan(const VectorXd& v) {
  for (Eigen::Index i = 0; i < v.size(); ++i) EXPECT_TRUE(std::isnan(v(i))) << "entry " << i << " = " << v(i);
}

constexpr FeasibilityMode kModes[] = {FeasibilityMode::None, FeasibilityMode::NullspacePair,
                                      FeasibilityMode::Equality, FeasibilityMode::RangeSpace};

// ---- status and input-error lists ------------------------------------------------------------

TEST(BadInputStatus, InputErrorNamesAreUniqueAndDescribed) {
  std::set<std::string> names, texts;
  for (InputError e : kAllInputErrors) {
    const std::string name = to_string(e), text = describe(e);
    EXPECT_NE(name, "unknown");
    EXPECT_NE(text, "unknown input error");
    EXPECT_TRUE(names.insert(name).second) << name;
    EXPECT_TRUE(texts.insert(text).second) << text;
  }
  EXPECT_EQ(static_cast<int>(kAllInputErrors[0]), 0);
  for (std::size_t i = 0; i < kAllInputErrors.size(); ++i) EXPECT_EQ(static_cast<int>(kAllInputErrors[i]), static_cast<int>(i));
}

TEST(BadInputStatus, BusyAndNumericalErrorAreFailures) {
  EXPECT_FALSE(is_success(Status::Busy));
  EXPECT_FALSE(is_success(Status::NumericalError));
  EXPECT_STREQ(to_string(Status::Busy), "busy");
  EXPECT_STREQ(to_string(Status::NumericalError), "numerical_error");
}

// ---- every input check names its input and check; h is NaN, nothing is stale ------------------

struct BadCase {
  const char* what;
  MatrixXd J;
  VectorXd x, u_nom;
  InputError expected;
};

std::vector<BadCase> bad_cases() {
  const MatrixXd J = (MatrixXd(3, 4) << 1, 0, 0, 0.5, 0, 1, 0, 0, 0, 0, 1, 0).finished();
  const VectorXd x = Eigen::Vector3d(0.5, 0.0, 0.0), u = Eigen::Vector3d(-1.0, 0.2, 0.1);
  std::vector<BadCase> cases;
  cases.push_back({"transposed J", J.transpose(), x, u, InputError::JacobianShape});
  MatrixXd Jn = J;
  Jn(1, 2) = kNaN;
  cases.push_back({"NaN in J", Jn, x, u, InputError::JacobianNotFinite});
  MatrixXd Ji = J;
  Ji(0, 0) = -kInf;
  cases.push_back({"-inf in J", Ji, x, u, InputError::JacobianNotFinite});
  MatrixXd Jb = J;
  Jb(2, 3) = 1e101;
  cases.push_back({"huge J", Jb, x, u, InputError::JacobianMagnitude});
  cases.push_back({"short x", J, VectorXd::Zero(2), u, InputError::StateSize});
  cases.push_back({"NaN x", J, Eigen::Vector3d(kNaN, 0, 0), u, InputError::StateNotFinite});
  cases.push_back({"huge x", J, Eigen::Vector3d(0.5, -1e200, 0), u, InputError::StateMagnitude});
  cases.push_back({"long u_nom", J, x, VectorXd::Zero(4), InputError::NominalSize});
  cases.push_back({"NaN u_nom", J, x, Eigen::Vector3d(0, kNaN, 0), InputError::NominalNotFinite});
  cases.push_back({"huge u_nom", J, x, Eigen::Vector3d(0, 0, 1e101), InputError::NominalMagnitude});
  return cases;
}

TEST(BadInputFilter, EveryInputCheckHasItsReasonAndNaNH) {
  const MatrixXd J = bad_cases()[0].J.transpose();
  for (FeasibilityMode mode : kModes) {
    SafetyFilterSettings s = filter_settings(3, 4, mode);
    s.joint_velocity_limit = VectorXd::Constant(4, 2.0);
    SafetyFilter f(s, {wall(), wall(2.0)});
    FilterOutput out = f.make_output();
    for (const BadCase& c : bad_cases()) {
      // A good step first, so that stale values would be visible.
      ASSERT_EQ(f.filter(J, Eigen::Vector3d(0.5, 0, 0), Eigen::Vector3d(-1.0, 0.2, 0.1), out), Status::Solved);
      ASSERT_GT(out.iterations, 0);
      ASSERT_EQ(out.input_error, InputError::None);
      EXPECT_EQ(f.filter(c.J, c.x, c.u_nom, out), Status::InvalidInput) << c.what;
      EXPECT_EQ(out.input_error, c.expected) << c.what << ": " << to_string(out.input_error);
      expect_zero_fallback(out, Status::InvalidInput);
      expect_all_nan(out.h);
      EXPECT_EQ(out.iterations, 0) << c.what;
      EXPECT_EQ(out.solve_time_us, 0.0) << c.what;
      EXPECT_EQ(out.rank, -1) << c.what;
    }
  }
}

TEST(BadInputFilter, JointSpaceFilterReasonsNaNHAndNoStaleIterations) {
  const MatrixXd J = bad_cases()[0].J.transpose();
  JointSpaceFilterSettings s = joint_settings(3, 4, 1e-6);
  s.joint_velocity_limit = VectorXd::Constant(4, 2.0);
  JointSpaceFilter f(s, {wall()});
  FilterOutput out = f.make_output();
  for (const BadCase& c : bad_cases()) {
    ASSERT_EQ(f.filter(J, Eigen::Vector3d(0.5, 0, 0), Eigen::Vector3d(-1.0, 0.2, 0.1), out),
              Status::SolvedRegularized);
    ASSERT_GT(out.iterations, 0);
    EXPECT_EQ(f.filter(c.J, c.x, c.u_nom, out), Status::InvalidInput) << c.what;
    EXPECT_EQ(out.input_error, c.expected) << c.what;
    expect_zero_fallback(out, Status::InvalidInput);
    expect_all_nan(out.h);
    EXPECT_EQ(out.iterations, 0) << c.what;  // not the previous step's count
    EXPECT_EQ(out.solve_time_us, 0.0) << c.what;
  }
}

TEST(BadInputFilter, FirstCallInvalidHasNaNHNotZero) {
  SafetyFilter f(filter_settings(3, 3), {wall()});
  FilterOutput out = f.make_output();
  EXPECT_EQ(f.filter(MatrixXd::Identity(3, 3), Eigen::Vector3d(kNaN, 0, 0), VectorXd::Zero(3), out),
            Status::InvalidInput);
  expect_all_nan(out.h);
}

TEST(BadInputFilter, MisSizedOutputIsOutputSize) {
  SafetyFilter f(filter_settings(3, 3), {wall()});
  FilterOutput out;  // not from make_output()
  EXPECT_EQ(f.filter(MatrixXd::Identity(3, 3), Eigen::Vector3d(1, 0, 0), VectorXd::Zero(3), out), Status::InvalidInput);
  EXPECT_EQ(out.input_error, InputError::OutputSize);
  EXPECT_EQ(out.iterations, 0);
  JointSpaceFilter jf(joint_settings(3, 3, 1e-3), {wall()});
  FilterOutput jout;
  EXPECT_EQ(jf.filter(MatrixXd::Identity(3, 3), Eigen::Vector3d(1, 0, 0), VectorXd::Zero(3), jout),
            Status::InvalidInput);
  EXPECT_EQ(jout.input_error, InputError::OutputSize);
}

TEST(BadInputFilter, BarrierFailuresNameTheCheckAndNaNOnlyWhereNotEvaluated) {
  auto nan_fn = [](const Eigen::Ref<const VectorXd>&, GradientRef g) {
    g.setZero();
    return kNaN;
  };
  auto throwing_fn = [](const Eigen::Ref<const VectorXd>&, GradientRef) -> double {
    throw std::runtime_error("user error");
  };
  auto huge_fn = [](const Eigen::Ref<const VectorXd>&, GradientRef g) {
    g.setZero();
    g(0) = 1e150;
    return 1.0;
  };
  struct Case {
    ConstraintFunction fn;
    InputError expected;
    bool nan_h;
  };
  const Case cases[] = {{nan_fn, InputError::BarrierNotFinite, true},
                        {throwing_fn, InputError::BarrierCallbackFailed, true},
                        {huge_fn, InputError::BarrierMagnitude, false}};
  for (const Case& c : cases) {
    SafetyFilter f(filter_settings(3, 3), {wall(), std::make_shared<GeneralInequality>(c.fn, 3, 1.0)});
    FilterOutput out = f.make_output();
    EXPECT_EQ(f.filter(MatrixXd::Identity(3, 3), Eigen::Vector3d(0.25, 0, 0), VectorXd::Ones(3), out),
              Status::InvalidInput);
    EXPECT_EQ(out.input_error, c.expected) << to_string(out.input_error);
    expect_zero_fallback(out, Status::InvalidInput);
    EXPECT_DOUBLE_EQ(out.h(0), 0.25);  // the wall was evaluated: its h is real
    EXPECT_EQ(std::isnan(out.h(1)), c.nan_h);
    EXPECT_EQ(out.iterations, 0);
  }
  // Relaxed equality with a throwing function: both rows NaN, reason BarrierCallbackFailed.
  SafetyFilter f(filter_settings(3, 3), {std::make_shared<RelaxedEquality>(throwing_fn, 3, 0.1, 1.0)});
  FilterOutput out = f.make_output();
  EXPECT_EQ(f.filter(MatrixXd::Identity(3, 3), VectorXd::Zero(3), VectorXd::Ones(3), out), Status::InvalidInput);
  EXPECT_EQ(out.input_error, InputError::BarrierCallbackFailed);
  expect_all_nan(out.h);
}

TEST(BadInputFilter, InvalidStepsDoNotAllocate) {
  SafetyFilterSettings s = filter_settings(3, 4);
  s.joint_velocity_limit = VectorXd::Constant(4, 2.0);
  auto throwing_fn = [](const Eigen::Ref<const VectorXd>&, GradientRef) -> double { throw 1; };
  SafetyFilter f(s, {wall()});
  SafetyFilter fc(s, {std::make_shared<GeneralInequality>(throwing_fn, 3, 1.0)});
  JointSpaceFilterSettings js = joint_settings(3, 4, 1e-3);
  js.joint_velocity_limit = s.joint_velocity_limit;
  JointSpaceFilter jf(js, {wall()});
  FilterOutput out = f.make_output(), jout = jf.make_output(), cout_ = fc.make_output(), bad;
  const std::vector<BadCase> cases = bad_cases();
  const VectorXd lim = VectorXd::Constant(4, 1.5), wrong = VectorXd::Constant(3, 1.5);
  const MatrixXd J_good = cases[0].J.transpose();  // made here: a transpose() argument would be copied
  {
    for (const BadCase& c : cases) {
      rangeguard_test::AllocationCounter counter;
      f.filter(c.J, c.x, c.u_nom, out);
      EXPECT_EQ(counter.count(), 0) << c.what;
      jf.filter(c.J, c.x, c.u_nom, jout);
      EXPECT_EQ(counter.count(), 0) << c.what << " (joint space)";
    }
  }
  {
    rangeguard_test::AllocationCounter counter;
    f.filter(J_good, cases[0].x, cases[0].u_nom, bad);
    EXPECT_EQ(counter.count(), 0);
  }
  {
    rangeguard_test::AllocationCounter counter;
    f.set_joint_velocity_limit(lim);
    f.set_joint_velocity_limit(wrong);
    jf.set_joint_velocity_limit(lim);
    EXPECT_EQ(counter.count(), 0);
  }
  {
    // The user's `throw` allocates its exception object (the C++ runtime does); the filter adds nothing.
    auto bare_throw = [] {
      try {
        throw 1;
      } catch (...) {
      }
    };
    bare_throw();  // one-time runtime initialization
    long bare = 0;
    {
      rangeguard_test::AllocationCounter counter;
      bare_throw();
      bare = counter.count();
    }
    fc.filter(J_good, cases[0].x, cases[0].u_nom, cout_);
    rangeguard_test::AllocationCounter counter;
    fc.filter(J_good, cases[0].x, cases[0].u_nom, cout_);
    EXPECT_EQ(counter.count(), bare);
  }
  EXPECT_EQ(cout_.input_error, InputError::BarrierCallbackFailed);
}

// ---- barriers: sizes and magnitudes are validated when they are made or used -------------------

TEST(BadInputBarriers, OffsetOverflowIsRefusedAtConstruction) {
  for (int offset : {INT_MAX, INT_MAX - 1, INT_MAX - 2}) {
    EXPECT_INVALID(HalfSpace(Eigen::Vector3d(0, 0, 1), 0.0, 1.0, offset), "offset");
    EXPECT_INVALID(SphereObstacle(Eigen::Vector3d::Zero(), 0.1, 1.0, offset), "offset");
  }
  EXPECT_INVALID(HalfSpace(Eigen::Vector3d(0, 0, 1), 0.0, 1.0, -1), "offset");
  EXPECT_INVALID(SphereObstacle(Eigen::Vector3d::Zero(), 0.1, 1.0, -3), "offset");
  // The largest allowed offset gives min_task_dim = INT_MAX, which no filter accepts (clear message).
  auto b = std::make_shared<HalfSpace>(Eigen::Vector3d(0, 0, 1), 0.0, 1.0, INT_MAX - 3);
  EXPECT_EQ(b->min_task_dim(), INT_MAX);
  EXPECT_INVALID(SafetyFilter(filter_settings(6, 6), {b}), "needs a task of dimension >= 2147483647");
}

TEST(BadInputBarriers, CallbackTaskDimMustEqualFilterTaskDim) {
  auto fn = [](const Eigen::Ref<const VectorXd>&, GradientRef g) {
    g.setOnes();
    return 1.0;
  };
  auto ineq = std::make_shared<GeneralInequality>(fn, 3, 1.0);
  auto eq = std::make_shared<RelaxedEquality>(fn, 3, 0.1, 1.0);
  EXPECT_INVALID(SafetyFilter(filter_settings(6, 6), {ineq}), "task_dim = 3 but the filter has task_dim = 6");
  EXPECT_INVALID(JointSpaceFilter(joint_settings(6, 6, 1e-3), {eq}), "task_dim = 3 but the filter has task_dim = 6");
  EXPECT_NO_THROW(SafetyFilter(filter_settings(3, 3), {ineq, eq}));
  // Direct evaluate with a longer x is refused rather than read past the gradient.
  VectorXd h(1);
  MatrixXd G(1, 6);
  EXPECT_FALSE(ineq->evaluate(VectorXd::Zero(6), h, G));
  EXPECT_TRUE(std::isnan(h(0)));
}

TEST(BadInputBarriers, SphereRadiusAndCenterMustNotOverflow) {
  EXPECT_INVALID(SphereObstacle(Eigen::Vector3d::Zero(), 1e200, 1.0), "radius");
  EXPECT_INVALID(SphereObstacle(Eigen::Vector3d(1e200, 0, 0), 1.0, 1.0), "center");
  EXPECT_NO_THROW(SphereObstacle(Eigen::Vector3d::Zero(), 1e150, 1.0));
}

TEST(BadInputBarriers, HugeAndTinyHalfSpaceNormalsAreNormalized) {
  for (double scale : {1e200, 1e-200, 1e300, 1e-300}) {
    HalfSpace b(Eigen::Vector3d(scale, 0, 0), 0.5 * scale, 1.0);
    EXPECT_NEAR(b.normal()(0), 1.0, 1e-15) << scale;
    EXPECT_EQ(b.normal()(1), 0.0);
    EXPECT_NEAR(b.d(), 0.5, 1e-15) << scale;
  }
  // Enforced in a filter: wall x_0 >= 0.5 from x_0 = 1 with u_nom = -10 e_0 and kappa = 2:
  // u_0 >= -kappa (x_0 - d) = -1.
  SafetyFilter f(filter_settings(3, 3), {std::make_shared<HalfSpace>(Eigen::Vector3d(1e200, 0, 0), 0.5e200, 2.0)});
  FilterOutput out = f.make_output();
  ASSERT_EQ(f.filter(MatrixXd::Identity(3, 3), Eigen::Vector3d(1, 0, 0), Eigen::Vector3d(-10, 0, 0), out),
            Status::Solved);
  EXPECT_NEAR(out.u_exec(0), -1.0, 1e-12);
  EXPECT_INVALID(HalfSpace(Eigen::Vector3d(1e-300, 0, 0), 1e10, 1.0), "overflows");
}

// ---- joint-rate limits hold in rad/s ---------------------------------------------------------

TEST(BadInputNumerics, JointRateLimitHoldsInRadPerSecondForTinySingularValue) {
  // J = diag(1, 2e-8): the J† row of joint 2 has norm 5e7, so a per-unit-row QP tolerance of 1e-10
  // allowed 5e-3 rad/s of excess (q̇ = [0, 1.004] was reported as Solved).
  const MatrixXd J = Eigen::Vector2d(1.0, 2e-8).asDiagonal();
  for (FeasibilityMode mode : kModes) {
    SafetyFilterSettings s = filter_settings(2, 2, mode);
    s.joint_velocity_limit = Eigen::Vector2d(1.0, 1.0);
    SafetyFilter f(s);
    FilterOutput out = f.make_output();
    const Status st = f.filter(J, VectorXd::Zero(2), Eigen::Vector2d(0.0, 1.0), out);
    ASSERT_EQ(st, Status::Solved) << to_string(mode);
    // Closed form: q̇_2 = clip(1 / 2e-8, ±1) = 1 and q̇_1 = 0.
    EXPECT_LE(std::abs(out.qdot(1)), 1.0 + 1e-9) << to_string(mode);
    EXPECT_NEAR(out.qdot(1), 1.0, 1e-6) << to_string(mode);
    EXPECT_NEAR(out.qdot(0), 0.0, 1e-12);
    EXPECT_EQ(out.joint_limit_active(1), 1) << to_string(mode);
  }
}

TEST(BadInputNumerics, HugeNominalIsSolvedWithConstraintsHeldOrRefused) {
  // Reported: |u_nom| = 1e14 gave Solved with a CBF margin of -6e-3, 1e16..1e20 |q̇| up to 1.6e3 > 1.
  const MatrixXd J = (MatrixXd(3, 4) << 1, 0, 0, 0.5, 0, 1, 0, 0, 0, 0, 1, 0).finished();
  const VectorXd x = Eigen::Vector3d(0.3, 0.0, 0.0);
  int refused = 0;
  for (double scale : {1e8, 1e12, 1e14, 1e16, 1e18, 1e20, 1e50, 1e99}) {
    for (FeasibilityMode mode : kModes) {
      SafetyFilterSettings s = filter_settings(3, 4, mode);
      s.joint_velocity_limit = VectorXd::Ones(4);
      SafetyFilter f(s, {wall(1.0)});
      FilterOutput out = f.make_output();
      const VectorXd u_nom = scale * Eigen::Vector3d(-1.0, 0.7, -0.3);
      const Status st = f.filter(J, x, u_nom, out);
      if (is_success(st)) {
        for (int i = 0; i < 4; ++i) EXPECT_LE(std::abs(out.qdot(i)), 1.0 + 1e-9) << scale << " " << to_string(mode);
        if (mode != FeasibilityMode::None)
          // ḣ + κh >= 0 to the verification rule: 1e-9, plus the rounding of u relative to the
          // request (64 ε ‖u_nom‖∞ ‖∂h/∂x‖₁), which no double computation can beat.
          EXPECT_GE(out.u_exec(0) + 1.0 * 0.3, -1e-9 - 64 * 2.3e-16 * u_nom.cwiseAbs().maxCoeff())
              << scale << " " << to_string(mode);
      } else {
        ++refused;
        expect_zero_fallback(out, st);
      }
    }
  }
  SUCCEED() << refused << " refused";
}

TEST(BadInputNumerics, VerificationAllowsTheRoundingOfTheExecutedVelocity) {
  // J with σ = 1e6 and 1e-2 (2 × 2, random rotations) and a request of 1e7 along the small direction:
  // q̇ ≈ 1e9, so u_exec = J q̇ carries rounding of about ε σ_max ‖q̇‖ ≈ 0.1, far beyond τ = 1e-9. No
  // double q̇ can do better, and such steps were refused (NumericalError). They are Solved, and the
  // executed velocity (J q̇ in long double, from the returned q̇) keeps the wall to that rounding.
  std::mt19937_64 rng(11);
  std::normal_distribution<double> N(0.0, 1.0);
  const auto rotation = [&] {
    const double a = 6.283185307179586 * std::uniform_real_distribution<double>(0.0, 1.0)(rng);
    Eigen::Matrix2d R;
    R << std::cos(a), -std::sin(a), std::sin(a), std::cos(a);
    return R;
  };
  int solved = 0;
  for (int k = 0; k < 50; ++k) {
    const Eigen::Matrix2d U = rotation(), V = rotation();
    const Eigen::Matrix2d J = U * Eigen::Vector2d(1e6, 1e-2).asDiagonal() * V.transpose();
    const Eigen::Vector2d normal = Eigen::Vector2d(N(rng), N(rng)).normalized(), x(N(rng), N(rng));
    const double d = normal.dot(x) - 0.5;  // h = 0.5 > 0
    SafetyFilter f(filter_settings(2, 2), {std::make_shared<HalfSpace>(normal, d, 1.0)});
    FilterOutput out = f.make_output();
    const Eigen::Vector2d u_nom = -1e7 * (U.col(1) * (normal.dot(U.col(1)) >= 0 ? 1.0 : -1.0));  // into the wall
    const Status st = f.filter(J, x, u_nom, out);
    if (st != Status::Solved) continue;
    ++solved;
    const Eigen::Matrix<long double, 2, 1> n_l = normal.cast<long double>();
    const Eigen::Matrix<long double, 2, 1> u_true = J.cast<long double>() * out.qdot.cast<long double>();
    const long double violation = -n_l.dot(u_true) - 0.5L;  // ḣ + κh ≥ 0 with κ = 1
    const double rounding = 4.0 * 2.3e-16 * 1e6 * out.qdot.norm();
    EXPECT_LE(static_cast<double>(violation), 1e-9 * (1.0 + 1e7) + rounding) << k;
  }
  EXPECT_EQ(solved, 50);
}

TEST(BadInputNumerics, VerificationTurnsAnUnverifiedAnswerIntoNumericalError) {
  // A tolerance so tight that rounding alone fails it: the step must be refused, not Solved. Mode
  // None checks its rows with the optimizer's u; the other modes check u_exec = J q̇ and allow the
  // rounding of that product (VerificationAllowsTheRoundingOfTheExecutedVelocity).
  SafetyFilterSettings s = filter_settings(3, 3);
  s.mode = FeasibilityMode::None;
  s.verification_tolerance = 1e-300;
  s.qp.feasibility_tolerance = 1e-300;
  SafetyFilter f(s, {std::make_shared<HalfSpace>(Eigen::Vector3d(1, 1, 1), 0.1, 1.0)});
  FilterOutput out = f.make_output();
  MatrixXd J(3, 3);
  J << 0.3, 0.1, 0.7, -0.2, 0.9, 0.1, 0.4, 0.3, 0.5;
  int numerical = 0;
  for (int k = 0; k < 20; ++k) {
    const VectorXd u_nom = Eigen::Vector3d(-1.0 - 0.13 * k, -0.3 * k, 0.77);
    const Status st = f.filter(J, Eigen::Vector3d(0.2, 0.1, 0.3), u_nom, out);
    if (st == Status::NumericalError) {
      ++numerical;
      expect_zero_fallback(out, Status::NumericalError);
    } else {
      EXPECT_EQ(st, Status::Solved);
    }
  }
  EXPECT_GT(numerical, 0);
  EXPECT_INVALID([] {
    SafetyFilterSettings bad = filter_settings(3, 3);
    bad.verification_tolerance = 0.0;
    bad.validate();
  }(), "verification_tolerance");
}

// ---- QP magnitudes -----------------------------------------------------------------------------

TEST(BadInputQp, RowsOfExtremeNormAreEnforced) {
  // min ½‖x − (2, 2)‖² s.t. s·x_0 ≤ s·1 (inequality) and s·x_1 = s·(−1) (equality): x = (1, −1).
  for (double scale : {1e-300, 1e-200, 1e-162, 1e154, 1e200, 1e300}) {
    QpProblem p;
    p.H = MatrixXd::Identity(2, 2);
    p.g = Eigen::Vector2d(-2, -2);
    p.A_eq = (MatrixXd(1, 2) << 0, scale).finished();
    p.b_eq = VectorXd::Constant(1, -scale);
    p.C = (MatrixXd(1, 2) << scale, 0).finished();
    p.l = VectorXd::Constant(1, -kInf);
    p.u = VectorXd::Constant(1, scale);
    QpSolver solver(2, 1, 1);
    QpResult r = solver.make_result();
    ASSERT_EQ(solver.solve(p, r), Status::Solved) << scale;
    EXPECT_NEAR(r.x()(0), 1.0, 1e-12) << scale;
    EXPECT_NEAR(r.x()(1), -1.0, 1e-12) << scale;
    EXPECT_EQ(r.active()(0), 1);
  }
}

TEST(BadInputQp, UnrepresentableSolutionIsNumericalError) {
  QpSolver solver(1, 0, 0);
  QpResult r = solver.make_result();
  const MatrixXd H = MatrixXd::Constant(1, 1, 1e-300);
  const VectorXd g = VectorXd::Constant(1, 1e10);
  EXPECT_EQ(solver.solve(H, g, MatrixXd(0, 1), VectorXd(0), MatrixXd(0, 1), VectorXd(0), VectorXd(0), r),
            Status::NumericalError);
  EXPECT_EQ(r.x()(0), 0.0);
}

TEST(BadInputQp, DenormalRowIsInvalidInput) {
  QpSolver solver(1, 0, 1);
  QpResult r = solver.make_result();
  const MatrixXd C = MatrixXd::Constant(1, 1, 1e-320);
  EXPECT_EQ(solver.solve(MatrixXd::Identity(1, 1), VectorXd::Zero(1), MatrixXd(0, 1), VectorXd(0), C,
                         VectorXd::Constant(1, -1.0), VectorXd::Constant(1, 1.0), r),
            Status::InvalidInput);
}

TEST(BadInputQp, NoInequalityRowsWithEmptyConstraintMatrices) {
  // C and A_eq with zero rows and zero columns (allowed: "any number of columns"): no Eigen assertion.
  QpSolver solver(3, 0, 0);
  QpResult r = solver.make_result();
  const MatrixXd H = Eigen::Vector3d(1, 2, 4).asDiagonal();
  const VectorXd g = Eigen::Vector3d(1, 1, 1);
  ASSERT_EQ(solver.solve(H, g, MatrixXd(0, 0), VectorXd(0), MatrixXd(0, 0), VectorXd(0), VectorXd(0), r),
            Status::Solved);
  EXPECT_NEAR(r.x()(0), -1.0, 1e-15);
  EXPECT_NEAR(r.x()(1), -0.5, 1e-15);
  EXPECT_NEAR(r.x()(2), -0.25, 1e-15);
}

// ---- range basis ----------------------------------------------------------------------------------

TEST(BadInputRangeBasis, HugeAndTinyJacobiansHaveTheRightRank) {
  for (double scale : {1e80, 1e150, 1e250, 1e-80, 1e-150}) {
    const MatrixXd J = scale * MatrixXd::Ones(2, 2);
    RankSettings rs;
    rs.decomposition = Decomposition::Svd;  // the SVD's scaling (a rank-1 J never takes the QR path anyway)
    rs.absolute_tolerance = 0.0;
    RangeBasis b(2, 2, rs);
    ASSERT_EQ(b.compute(J), Status::Solved);
    EXPECT_EQ(b.rank(), 1) << scale;
    EXPECT_NEAR(b.singular_values()(0) / scale, 2.0, 1e-14) << scale;
    EXPECT_NEAR(std::abs(b.range()(0, 0)), std::sqrt(0.5), 1e-14);
    EXPECT_NEAR(b.range()(0, 0), b.range()(1, 0), 1e-14);
    // J† = J / (4 scale²) for J = scale·ones(2, 2).
    EXPECT_NEAR(b.pinv()(0, 0) * scale, 0.25, 1e-14) << scale;
    // Tall and wide shapes too.
    const MatrixXd T = scale * (MatrixXd(3, 2) << 1, 1, 1, 1, 0, 0).finished();
    RangeBasis bt(3, 2, rs), bw(2, 3, rs);
    ASSERT_EQ(bt.compute(T), Status::Solved);
    ASSERT_EQ(bw.compute(T.transpose()), Status::Solved);
    EXPECT_EQ(bt.rank(), 1);
    EXPECT_EQ(bw.rank(), 1);
    EXPECT_NEAR(bt.singular_values()(0) / scale, 2.0, 1e-14);
    // V_r Σ_r⁻¹ = v / σ with v = (1, 1, 0)/√2, σ = 2 scale.
    EXPECT_NEAR(std::abs(bw.range_to_joint()(0, 0)) * scale, 1.0 / (2.0 * std::sqrt(2.0)), 1e-14);
  }
}

TEST(BadInputRangeBasis, FilterWithHugeRankOneJacobianExecutesWhatItCertifies) {
  // 1e80·[[1,1],[1,1]] used to get rank 2: u = [1, −1] was certified while u_exec = 0.
  SafetyFilter f(filter_settings(2, 2));
  FilterOutput out = f.make_output();
  ASSERT_EQ(f.filter(1e80 * MatrixXd::Ones(2, 2), VectorXd::Zero(2), Eigen::Vector2d(1, -1), out), Status::Solved);
  EXPECT_EQ(out.rank, 1);
  EXPECT_NEAR(out.u.norm(), 0.0, 1e-12);
  EXPECT_NEAR((out.u - out.u_exec).norm(), 0.0, 1e-12);
}

TEST(BadInputRangeBasis, ConcurrentConstReadersOfPinvAgree) {
  // Two threads read pinv() of one basis right after compute(): both must see the formed J†.
  MatrixXd J(3, 5);
  J << 1, 2, 0, 0, 1, 0, 1, 3, 0, 0, 2, 0, 1, 1, 0;
  const MatrixXd ref = J.completeOrthogonalDecomposition().pseudoInverse();
  RangeBasis b(3, 5, RankSettings{1e-8, 1e-12, true, Decomposition::Svd});  // the SVD's lazy J†
  for (int round = 0; round < 200; ++round) {
    ASSERT_EQ(b.compute(J), Status::Solved);
    std::atomic<int> go{0};
    double e1 = 0, e2 = 0;
    auto reader = [&](double& err) {
      go.fetch_add(1);
      while (go.load() < 2) {
      }
      err = (b.pinv() - ref).cwiseAbs().maxCoeff();
    };
    std::thread t1(reader, std::ref(e1)), t2(reader, std::ref(e2));
    t1.join();
    t2.join();
    ASSERT_LT(e1, 1e-12);
    ASSERT_LT(e2, 1e-12);
  }
  // A copy of a basis has the same pinv.
  RangeBasis copy = b;
  EXPECT_LT((copy.pinv() - ref).cwiseAbs().maxCoeff(), 1e-12);
}

TEST(BadInputRangeBasis, ConcurrentConstReadersOfTheLazyComplementAgree) {
  // Tall J (m > n): U's complement columns are formed on first use. Two threads read nullspace() right
  // after compute(): both must see one orthonormal basis of null(Jᵀ), the same one.
  MatrixXd J(5, 3);
  J << 1, 2, 0, 0, 1, 3, 2, 0, 1, 1, 0, 0, 0, 1, 1;
  RangeBasis b(5, 3, RankSettings{1e-8, 1e-12, true, Decomposition::Svd});  // the SVD's lazy complement (Qr: below)
  for (int round = 0; round < 200; ++round) {
    J(0, 0) = 1.0 + 1e-3 * round;
    ASSERT_EQ(b.compute(J), Status::Solved);
    std::atomic<int> go{0};
    MatrixXd n1, n2;
    auto reader = [&](MatrixXd& N) {
      go.fetch_add(1);
      while (go.load() < 2) {
      }
      N = b.nullspace();
    };
    std::thread t1(reader, std::ref(n1)), t2(reader, std::ref(n2));
    t1.join();
    t2.join();
    ASSERT_EQ(n1.cols(), 2);
    ASSERT_EQ((n1 - n2).cwiseAbs().maxCoeff(), 0.0);
    ASSERT_LT((J.transpose() * n1).cwiseAbs().maxCoeff(), 1e-12);
    ASSERT_LT((n1.transpose() * n1 - MatrixXd::Identity(2, 2)).cwiseAbs().maxCoeff(), 1e-12);
  }
}

TEST(BadInputRangeBasis, ConcurrentConstReadersAfterTheQrPathAgree) {
  // Decomposition::Qr on a tall J: the singular values and U's complement are formed on first use. Two
  // threads read both right after compute(): both must see the SVD's singular values and one basis of
  // null(Jᵀ).
  MatrixXd J(5, 3);
  J << 1, 2, 0, 0, 1, 3, 2, 0, 1, 1, 0, 0, 0, 1, 1;
  RankSettings qs;
  qs.decomposition = rangeguard::Decomposition::Qr;
  RangeBasis b(5, 3, qs), ref(5, 3, RankSettings{1e-8, 1e-12, true, Decomposition::Svd});
  for (int round = 0; round < 200; ++round) {
    J(0, 0) = 1.0 + 1e-3 * round;
    ASSERT_EQ(b.compute(J), Status::Solved);
    ASSERT_EQ(ref.compute(J), Status::Solved);
    ASSERT_TRUE(b.used_qr());
    std::atomic<int> go{0};
    Eigen::VectorXd s1, s2;
    MatrixXd n1, n2;
    auto reader = [&](Eigen::VectorXd& s, MatrixXd& N, bool sigma_first) {
      go.fetch_add(1);
      while (go.load() < 2) {
      }
      if (sigma_first) s = b.singular_values();
      N = b.nullspace();
      if (!sigma_first) s = b.singular_values();
    };
    std::thread t1(reader, std::ref(s1), std::ref(n1), true), t2(reader, std::ref(s2), std::ref(n2), false);
    t1.join();
    t2.join();
    ASSERT_EQ((s1 - s2).cwiseAbs().maxCoeff(), 0.0);
    ASSERT_LT((s1 - ref.singular_values()).cwiseAbs().maxCoeff(), 1e-13);
    ASSERT_EQ((n1 - n2).cwiseAbs().maxCoeff(), 0.0);
    ASSERT_LT((J.transpose() * n1).cwiseAbs().maxCoeff(), 1e-12);
  }
}

TEST(BadInputRangeBasis, ConcurrentConstReadersOfTheLazyRangeAgree) {
  // Decomposition::Qr on a well-conditioned tall J leaves U_r = Q₁ unformed until first use (range(),
  // U(), pinv()). Two threads read it right after compute(), one through range() and one through
  // pinv(): both must see one orthonormal Q₁ = J R⁻¹ (to rounding), and J† = R⁻¹ Q₁ᵀ.
  MatrixXd J(5, 3);
  J << 2, 1, 0, 0, 2, 1, 1, 0, 2, 0, 1, 0, 1, 0, 1;
  RankSettings qs;
  qs.decomposition = rangeguard::Decomposition::Qr;
  RangeBasis b(5, 3, qs), ref(5, 3, RankSettings{1e-8, 1e-12, true, Decomposition::Svd});
  for (int round = 0; round < 200; ++round) {
    J(0, 0) = 2.0 + 1e-3 * round;
    ASSERT_EQ(b.compute(J), Status::Solved);
    ASSERT_EQ(ref.compute(J), Status::Solved);
    ASSERT_TRUE(b.used_qr());
    std::atomic<int> go{0};
    MatrixXd r1, r2, p2;
    auto start = [&] {
      go.fetch_add(1);
      while (go.load() < 2) {
      }
    };
    std::thread t1([&] {
      start();
      r1 = b.range();
    });
    std::thread t2([&] {
      start();
      p2 = b.pinv();
      r2 = b.range();
    });
    t1.join();
    t2.join();
    ASSERT_EQ((r1 - r2).cwiseAbs().maxCoeff(), 0.0);
    ASSERT_LT((r1.transpose() * r1 - MatrixXd::Identity(3, 3)).cwiseAbs().maxCoeff(), 1e-14);
    ASSERT_LT((J * b.range_to_joint() - r1).cwiseAbs().maxCoeff(), 1e-13);
    ASSERT_LT((p2 - ref.pinv()).cwiseAbs().maxCoeff(), 1e-13);
  }
}

// ---- joint-space regularization -----------------------------------------------------------------

TEST(BadInputJointSpace, TinyPositiveRegularizationIsSolved) {
  // J has rank 2 < n = 3: JᵀJ is singular; λ = 1e-14 > 0 must be solved (the header's promise).
  const MatrixXd J = (MatrixXd(2, 3) << 1, 0, 1, 0, 1, 0).finished();
  const VectorXd u_nom = Eigen::Vector2d(1.0, -0.5);
  for (double lambda : {1e-14, 1e-12, 1e-8}) {
    JointSpaceFilter f(joint_settings(2, 3, lambda));
    FilterOutput out = f.make_output();
    ASSERT_EQ(f.filter(J, VectorXd::Zero(2), u_nom, out), Status::SolvedRegularized) << lambda;
    // Closed form q̇ = Jᵀ(JJᵀ + λI)⁻¹ u_nom (= (0.5, −0.5, 0.5) + O(λ)). The Hessian's condition number
    // is 1/λ, so the null(J) component of q̇ carries rounding of about ε/λ; the executed u = J q̇ does not.
    const VectorXd ref = J.transpose() * (J * J.transpose() + lambda * MatrixXd::Identity(2, 2)).ldlt().solve(u_nom);
    EXPECT_NEAR((out.qdot - ref).norm(), 0.0, 1e-6 + 1e3 * 2.2e-16 / lambda) << lambda;
    EXPECT_NEAR((J * out.qdot - J * ref).norm(), 0.0, 1e-9) << lambda;
  }
  JointSpaceFilter unregularized(joint_settings(2, 3, 0.0));
  FilterOutput out = unregularized.make_output();
  EXPECT_EQ(unregularized.filter(J, VectorXd::Zero(2), u_nom, out), Status::NotPositiveDefinite);
}

// ---- online joint-limit changes --------------------------------------------------------------------

template <class F>
void check_online_limits(F& f, F& without_limits) {
  FilterOutput out = f.make_output();
  const MatrixXd J = MatrixXd::Identity(3, 3);
  const VectorXd x = Eigen::Vector3d(1, 0, 0), u_nom = Eigen::Vector3d(0, 3, -3);
  ASSERT_TRUE(is_success(f.filter(J, x, u_nom, out)));
  EXPECT_NEAR(out.qdot(1), 2.0, 1e-9);
  InputError e = InputError::None;
  EXPECT_EQ(f.set_joint_velocity_limit(Eigen::Vector3d(0.5, 0.5, 0.25), &e), Status::Solved);
  EXPECT_EQ(e, InputError::None);
  ASSERT_TRUE(is_success(f.filter(J, x, u_nom, out)));
  EXPECT_NEAR(out.qdot(1), 0.5, 1e-9);
  EXPECT_NEAR(out.qdot(2), -0.25, 1e-9);
  EXPECT_EQ(f.settings().joint_velocity_limit(2), 0.25);
  // Refused changes leave the limits as they were.
  EXPECT_EQ(f.set_joint_velocity_limit(Eigen::Vector2d(1, 1), &e), Status::InvalidInput);
  EXPECT_EQ(e, InputError::JointLimitSize);
  EXPECT_EQ(f.set_joint_velocity_limit(Eigen::Vector3d(1, -1, 1), &e), Status::InvalidInput);
  EXPECT_EQ(e, InputError::JointLimitInvalid);
  EXPECT_EQ(f.set_joint_velocity_limit(Eigen::Vector3d(1, kNaN, 1), &e), Status::InvalidInput);
  EXPECT_EQ(e, InputError::JointLimitInvalid);
  EXPECT_EQ(f.settings().joint_velocity_limit(2), 0.25);
  EXPECT_EQ(f.set_joint_velocity_limit(Eigen::Vector3d(kInf, kInf, 1.0), &e), Status::Solved);  // inf = unlimited
  ASSERT_TRUE(is_success(f.filter(J, x, u_nom, out)));
  EXPECT_NEAR(out.qdot(1), 3.0, 1e-9);
  EXPECT_NEAR(out.qdot(2), -1.0, 1e-9);
  EXPECT_EQ(without_limits.set_joint_velocity_limit(Eigen::Vector3d(1, 1, 1), &e), Status::InvalidInput);
  EXPECT_EQ(e, InputError::JointLimitsNotConfigured);
}

TEST(BadInputOnline, SetJointVelocityLimitSafetyFilter) {
  for (FeasibilityMode mode : kModes) {
    SafetyFilterSettings s = filter_settings(3, 3, mode);
    SafetyFilter without(s, {wall()});
    s.joint_velocity_limit = VectorXd::Constant(3, 2.0);
    SafetyFilter f(s, {wall()});
    check_online_limits(f, without);
  }
}

TEST(BadInputOnline, SetJointVelocityLimitJointSpaceFilter) {
  JointSpaceFilterSettings s = joint_settings(3, 3);
  JointSpaceFilter without(s, {wall()});
  s.joint_velocity_limit = VectorXd::Constant(3, 2.0);
  JointSpaceFilter f(s, {wall()});
  check_online_limits(f, without);
}

// ---- concurrent and re-entrant use ---------------------------------------------------------------

TEST(BadInputThreads, ReentrantCallIsBusyAndOuterCallIsRight) {
  // The callback calls the same filter: the inner call must be refused (Busy), the outer one must be
  // exactly what a filter without re-entrance gives.
  SafetyFilter* self = nullptr;
  std::vector<Status> inner;
  auto fn = [&](const Eigen::Ref<const VectorXd>& x, GradientRef g) {
    g.setZero();
    g(0) = 1.0;
    if (self) {
      FilterOutput o = self->make_output();  // test only: allocation inside a callback
      inner.push_back(self->filter(MatrixXd::Identity(3, 3), x, Eigen::Vector3d(5, 5, 5), o));
      EXPECT_EQ(o.qdot.norm(), 0.0);
      expect_all_nan(o.h);
    }
    return x(0);
  };
  SafetyFilter f(filter_settings(3, 3), {std::make_shared<GeneralInequality>(fn, 3, 1.0)});
  FilterOutput ref = f.make_output(), out = f.make_output();
  ASSERT_EQ(f.filter(MatrixXd::Identity(3, 3), Eigen::Vector3d(0.5, 0, 0), Eigen::Vector3d(-2, 1, 0), ref),
            Status::Solved);
  self = &f;
  ASSERT_EQ(f.filter(MatrixXd::Identity(3, 3), Eigen::Vector3d(0.5, 0, 0), Eigen::Vector3d(-2, 1, 0), out),
            Status::Solved);
  ASSERT_EQ(inner.size(), 1u);
  EXPECT_EQ(inner[0], Status::Busy);
  EXPECT_EQ((out.qdot - ref.qdot).norm(), 0.0);
  EXPECT_NEAR(out.qdot(0), -0.5, 1e-12);  // closed form: u_0 = max(−2, −κ h) = −0.5
}

TEST(BadInputThreads, ConcurrentCallsAreRightOrBusy) {
  // Eight threads share one filter. Every result is Busy (zero fallback, NaN h) or the exact result
  // of a private filter: a wrong Solved is never returned.
  const MatrixXd J = (MatrixXd(3, 4) << 1, 0, 0, 0.5, 0, 1, 0, 0, 0, 0, 1, 0).finished();
  auto fn = [](const Eigen::Ref<const VectorXd>& x, GradientRef g) {
    g.setZero();
    g(1) = -1.0;
    return 0.4 - x(1);
  };
  std::vector<BarrierPtr> barriers = {wall(), std::make_shared<GeneralInequality>(fn, 3, 2.0)};
  SafetyFilterSettings s = filter_settings(3, 4);
  s.joint_velocity_limit = VectorXd::Constant(4, 1.5);
  SafetyFilter shared(s, barriers);
  constexpr int kThreads = 8, kSteps = 400;
  std::atomic<int> wrong{0}, busy{0}, solved{0};
  std::vector<std::thread> threads;
  for (int t = 0; t < kThreads; ++t)
    threads.emplace_back([&, t] {
      SafetyFilter mine(s, barriers);
      FilterOutput a = shared.make_output(), b = mine.make_output();
      for (int k = 0; k < kSteps; ++k) {
        const VectorXd x = Eigen::Vector3d(0.1 + 0.01 * t, 0.3 - 0.001 * k, 0.0);
        const VectorXd u = Eigen::Vector3d(-1.0 - 0.1 * t, 0.5 + 0.01 * k, 0.3);
        const Status sa = shared.filter(J, x, u, a);
        mine.filter(J, x, u, b);
        if (sa == Status::Busy) {
          ++busy;
          if (a.qdot.norm() != 0.0 || !std::isnan(a.h(0))) ++wrong;
        } else {
          ++solved;
          if (sa != b.status || (a.qdot - b.qdot).norm() != 0.0 || (a.h - b.h).norm() != 0.0) ++wrong;
        }
      }
    });
  for (auto& th : threads) th.join();
  EXPECT_EQ(wrong.load(), 0);
  EXPECT_GT(solved.load(), 0);
  EXPECT_EQ(busy.load() + solved.load(), kThreads * kSteps);
}

TEST(BadInputThreads, BusyWhileRunningRefusesOnlineChanges) {
  SafetyFilterSettings s = filter_settings(3, 3);
  s.joint_velocity_limit = VectorXd::Constant(3, 1.0);
  SafetyFilter* self = nullptr;
  Status change = Status::Solved;
  auto fn = [&](const Eigen::Ref<const VectorXd>& x, GradientRef g) {
    g.setZero();
    g(0) = 1.0;
    if (self) change = self->set_joint_velocity_limit(Eigen::Vector3d(0.1, 0.1, 0.1));
    return x(0);
  };
  SafetyFilter f(s, {std::make_shared<GeneralInequality>(fn, 3, 1.0)});
  self = &f;
  FilterOutput out = f.make_output();
  ASSERT_EQ(f.filter(MatrixXd::Identity(3, 3), Eigen::Vector3d(1, 0, 0), Eigen::Vector3d(0, 0.5, 0), out),
            Status::Solved);
  EXPECT_EQ(change, Status::Busy);
  EXPECT_EQ(f.settings().joint_velocity_limit(0), 1.0);
  self = nullptr;
  ASSERT_EQ(f.filter(MatrixXd::Identity(3, 3), Eigen::Vector3d(1, 0, 0), Eigen::Vector3d(0, 0.5, 0), out),
            Status::Solved);
  EXPECT_NEAR(out.qdot(1), 0.5, 1e-12);  // the refused change did not take effect
}

// ---- SE(3) -----------------------------------------------------------------------------------------

TEST(BadInputSe3, IsRotationRejectsNonRotations) {
  EXPECT_FALSE(se3::is_rotation(Eigen::Matrix3d::Ones()));
  EXPECT_FALSE(se3::is_rotation(-Eigen::Matrix3d::Identity()));  // det = −1
  EXPECT_FALSE(se3::is_rotation(2.0 * Eigen::Matrix3d::Identity()));
  Eigen::Matrix3d nan = Eigen::Matrix3d::Identity();
  nan(0, 1) = kNaN;
  EXPECT_FALSE(se3::is_rotation(nan));
  EXPECT_TRUE(se3::is_rotation(se3::exp_so3(Eigen::Vector3d(0.3, -1.2, 2.0))));
  Eigen::Matrix4d T = se3::exp_se3((se3::Vector6d() << 1, 2, 3, 0.1, 0.2, 0.3).finished());
  EXPECT_TRUE(se3::is_rigid_transform(T));
  T(3, 0) = 0.5;
  EXPECT_FALSE(se3::is_rigid_transform(T));
}

}  // namespace

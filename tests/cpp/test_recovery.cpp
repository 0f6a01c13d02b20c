// SafetyFilter recovery (InfeasibleResponse::LeastViolation) and per-row barrier margins
// (docs/recovery.md, docs/sampled_data.md). References: closed forms of the wall and
// conflicting-wall cases, brute-force KKT enumeration of both stages (test_reference.hpp).
#include <gtest/gtest.h>

#include <Eigen/Dense>
#include <cmath>
#include <limits>
#include <memory>
#include <random>
#include <vector>

#include "rangeguard/barriers.hpp"
#include "rangeguard/configuration_barriers.hpp"
#include "rangeguard/safety_filter.hpp"
#include "test_reference.hpp"
#include "test_support.hpp"

using Eigen::MatrixXd;
using Eigen::VectorXd;
using namespace rangeguard;
using rangeguard_test::random_matrix;
using rangeguard_test::random_vector;
using rangeguard_test::reference_qp;

namespace {
constexpr FeasibilityMode kAllModes[] = {FeasibilityMode::None, FeasibilityMode::NullspacePair,
                                         FeasibilityMode::Equality, FeasibilityMode::RangeSpace};

SafetyFilterSettings recovery_settings(int m, int n, const VectorXd& limit, double dt = 0.01,
                                       FeasibilityMode mode = FeasibilityMode::RangeSpace) {
  SafetyFilterSettings s;
  s.task_dim = m;
  s.joint_dim = n;
  s.mode = mode;
  s.dt = dt;
  s.joint_velocity_limit = limit;
  s.infeasible = InfeasibleResponse::LeastViolation;
  return s;
}

double distance_to_integer(double v) { return std::abs(v - std::round(v)); }
}  // namespace

// Start 1 cm inside a wall with joint-rate limits too tight for the CBF row. With J constant the
// kinematic model is x_{k+1} = x_k + Δt J q̇ and h = nᵀx − d changes by Δt ḣ exactly. Analysis
// (docs/recovery.md, "Wall recovery"): the largest ḣ the box |q̇_i| ≤ q̇_lim,i allows is
// ḣ_max = Σ_i |(Jᵀn)_i| q̇_lim,i. Phase 1, while −κh > ḣ_max: infeasible, least violation runs at
// ḣ_max with slack −κh − ḣ_max, k₁ = ⌈(−ḣ_max/κ − h₀)/(ḣ_max Δt)⌉ steps. Phase 2, while
// −κh > ḣ_nom: the row is active, h ← (1 − κΔt) h, k₂ = ⌈ln(ḣ_nom/(κ|h|)) / ln(1 − κΔt)⌉.
// Phase 3: the nominal ḣ_nom, k₃ = ⌈|h| / (ḣ_nom Δt)⌉. h reaches ≥ 0 after k₁ + k₂ + k₃ steps.
TEST(Recovery, WallStartInsideRisesMonotonicallyInPredictedSteps) {
  const double dt = 0.01, kappa = 20.0, h0 = -0.01, d = 0.5, hdot_nom = 0.01;
  MatrixXd J(2, 2);
  J << 1.0, 0.3, 0.0, 1.0;
  const VectorXd limit = VectorXd::Constant(2, 0.05);
  const Eigen::Vector2d normal(1.0, 0.0);
  auto wall = std::make_shared<HalfSpace>(normal, d, kappa);
  const VectorXd u_nom = hdot_nom * normal;  // a slow nominal away from the wall

  // The prediction.
  const VectorXd Jtn = J.transpose() * normal;
  const double hdot_max = Jtn.cwiseAbs().dot(limit);
  const double a1 = (-hdot_max / kappa - h0) / (hdot_max * dt);
  ASSERT_GT(distance_to_integer(a1), 1e-3);  // no tie at a phase boundary
  const int k1 = static_cast<int>(std::ceil(a1));
  double h = h0 + k1 * hdot_max * dt;
  const double a2 = std::log(hdot_nom / (kappa * -h)) / std::log(1.0 - kappa * dt);
  ASSERT_GT(distance_to_integer(a2), 1e-3);
  const int k2 = static_cast<int>(std::ceil(a2));
  h *= std::pow(1.0 - kappa * dt, k2);
  const double a3 = -h / (hdot_nom * dt);
  ASSERT_GT(distance_to_integer(a3), 1e-3);
  const int predicted = k1 + k2 + static_cast<int>(std::ceil(a3));

  for (InfeasibleResponse response : {InfeasibleResponse::Stop, InfeasibleResponse::LeastViolation}) {
    SafetyFilterSettings st = recovery_settings(2, 2, limit, dt);
    st.infeasible = response;
    SafetyFilter f(st, {wall});
    FilterOutput out = f.make_output();
    VectorXd x(2);
    x << d + h0, 0.2;
    double h_prev = -1.0;
    int reached = -1;
    for (int k = 0; k < 200 && reached < 0; ++k) {
      const Status status = f.filter(J, x, u_nom, out);
      ASSERT_FALSE(std::isnan(out.h(0)));
      if (response == InfeasibleResponse::Stop) {
        // Today's behaviour: the arm stops inside the wall for good.
        EXPECT_EQ(status, Status::Infeasible);
        EXPECT_EQ(out.qdot.norm(), 0.0);
        break;
      }
      ASSERT_TRUE(is_success(status)) << k;
      EXPECT_EQ(status, k < k1 ? Status::Relaxed : Status::Solved) << k;
      if (k < k1) {
        // Least violation: the slack is exactly what the box cannot give; the joints run at their limits.
        EXPECT_NEAR(out.slack(0), -kappa * out.h(0) - hdot_max, 1e-9) << k;
        EXPECT_NEAR(out.hdot(0), hdot_max, 1e-9) << k;
        EXPECT_NEAR(out.qdot.cwiseAbs().maxCoeff(), 0.05, 1e-12);
      } else {
        EXPECT_EQ(out.slack(0), 0.0);
      }
      EXPECT_NEAR(out.hdot_certified(0), -kappa * out.h(0) - out.slack(0), 1e-15);
      EXPECT_GE(out.hdot(0), out.hdot_certified(0) - 1e-9);
      EXPECT_GT(out.h(0), h_prev) << "h must rise monotonically, step " << k;
      h_prev = out.h(0);
      x += dt * out.u_exec;
      if (normal.dot(x) - d >= 0.0) reached = k + 1;
    }
    if (response == InfeasibleResponse::LeastViolation) EXPECT_EQ(reached, predicted) << "k1 = " << k1;
  }
}

// Two walls that cannot both hold: x₁ ≥ 0.1 and x₁ ≤ −0.1 at x₁ = 0, κ = 5, so the rows ask for
// u₁ ≥ 0.5 and u₁ ≤ −0.5. The least weighted violation ½(ω₁s₁² + ω₂s₂²) with s₁ + s₂ = 1 is
// s₁ = ω₂/(ω₁ + ω₂), s₂ = ω₁/(ω₁ + ω₂), u₁ = 0.5 − s₁; with a joint-rate limit 0.1 the box clamps
// u₁ and s follows from it. The free direction keeps its nominal.
TEST(Recovery, ConflictingWallsGiveTheWeightedLeastViolation) {
  MatrixXd J = MatrixXd::Identity(2, 2);
  std::vector<BarrierPtr> walls{std::make_shared<HalfSpace>(Eigen::Vector2d(1.0, 0.0), 0.1, 5.0),
                                std::make_shared<HalfSpace>(Eigen::Vector2d(-1.0, 0.0), 0.1, 5.0)};
  const VectorXd x = VectorXd::Zero(2);
  const VectorXd u_nom = Eigen::Vector2d(0.02, 0.03);
  for (const double lim : {10.0, 0.1}) {
    for (const Eigen::Vector2d w : {Eigen::Vector2d(1.0, 1.0), Eigen::Vector2d(1.0, 3.0), Eigen::Vector2d(50.0, 0.5)}) {
      SafetyFilterSettings st = recovery_settings(2, 2, VectorXd::Constant(2, lim));
      st.relaxation_weight = w;
      SafetyFilter f(st, walls);
      FilterOutput out = f.make_output();
      ASSERT_EQ(f.filter(J, x, u_nom, out), Status::Relaxed);
      double u1 = 0.5 - w(1) / (w(0) + w(1));
      u1 = std::clamp(u1, -lim, lim);
      EXPECT_NEAR(out.u(0), u1, 1e-5) << w.transpose() << " lim " << lim;
      EXPECT_NEAR(out.slack(0), 0.5 - u1, 1e-5);
      EXPECT_NEAR(out.slack(1), 0.5 + u1, 1e-5);
      EXPECT_NEAR(out.u(1), u_nom(1), 1e-9);
      EXPECT_TRUE(out.slack.allFinite() && out.u.allFinite() && out.qdot.allFinite());
      EXPECT_LE(out.qdot.cwiseAbs().maxCoeff(), lim * (1 + 1e-9));
      // the reported violation is what the executed velocity does: ḣ = ∂h/∂x u_exec = −κh − s on both rows
      EXPECT_NEAR(out.hdot(0), out.hdot_certified(0), 1e-8);
      EXPECT_NEAR(out.hdot(1), out.hdot_certified(1), 1e-8);
    }
  }
  // Huge conflicting demands: bounded (finite) slack, never NaN.
  std::vector<BarrierPtr> far{std::make_shared<HalfSpace>(Eigen::Vector2d(1.0, 0.0), 1e80, 5.0),
                              std::make_shared<HalfSpace>(Eigen::Vector2d(-1.0, 0.0), 1e80, 5.0)};
  SafetyFilter f(recovery_settings(2, 2, VectorXd::Constant(2, 1.0)), far);
  FilterOutput out = f.make_output();
  const Status status = f.filter(J, x, u_nom, out);
  EXPECT_TRUE(status == Status::Relaxed || status == Status::NumericalError) << to_string(status);
  EXPECT_TRUE(out.slack.allFinite() && out.u.allFinite() && out.qdot.allFinite());
  if (status == Status::Relaxed) EXPECT_NEAR(out.slack(0) + out.slack(1), 1e81, 1e81 * 1e-9);
}

// Random infeasible steps in every mode: both stages against brute-force KKT. Stage 1 is
// build_relaxation_problem() (the built-in solver on it, and the filter's slack, against the
// enumeration); stage 2 is build_problem() with the bounds relaxed by that slack.
TEST(Recovery, BothStagesMatchBruteForceKkt) {
  std::mt19937_64 rng(rangeguard_test::seed() + 900);
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  const int cases = rangeguard_test::count(60);
  int infeasible = 0;
  double worst_slack = 0.0, worst_u = 0.0;
  for (int c = 0; c < cases; ++c) {
    const FeasibilityMode mode = kAllModes[c % 4];
    const int m = 3, n = c % 8 < 4 ? 3 : 2;  // n = 2: rank 2 < m (feasibility rows matter)
    const MatrixXd J = random_matrix(rng, m, n);
    const VectorXd x = random_vector(rng, m, 0.2);
    const VectorXd u_nom = random_vector(rng, m, 0.5);
    std::vector<BarrierPtr> barriers;
    const int nbarriers = 2 + c % 2;
    for (int b = 0; b < nbarriers; ++b) {
      VectorXd normal = random_vector(rng, m).normalized();
      const double h = -0.05 - 0.3 * unit(rng);
      barriers.push_back(std::make_shared<HalfSpace>(normal, normal.dot(x) - h, 1.0 + 9.0 * unit(rng)));
    }
    SafetyFilterSettings st = recovery_settings(m, n, VectorXd::Constant(n, 0.05 + 0.2 * unit(rng)), 0.01, mode);
    VectorXd w(nbarriers);
    for (int b = 0; b < nbarriers; ++b) w(b) = 0.5 + 2.0 * unit(rng);
    st.relaxation_weight = w;
    SafetyFilter f(st, barriers);
    SafetyFilterSettings stop = st;
    stop.infeasible = InfeasibleResponse::Stop;
    SafetyFilter f_stop(stop, barriers);
    FilterOutput out = f.make_output(), out_stop = f_stop.make_output();
    if (f_stop.filter(J, x, u_nom, out_stop) != Status::Infeasible) continue;
    ++infeasible;
    const Status status = f.filter(J, x, u_nom, out);
    ASSERT_EQ(status, Status::Relaxed) << c << " " << to_string(mode);

    // Stage 1 by enumeration, and the built-in solver on the same problem.
    const QpProblem p1 = f.build_relaxation_problem(J, x, u_nom);
    const auto ref1 = reference_qp(p1);
    ASSERT_TRUE(ref1.has_value()) << c;
    QpSolver solver(p1.num_variables(), p1.num_equalities(), p1.num_inequalities());
    QpResult r1 = solver.make_result();
    ASSERT_EQ(solver.solve(p1, r1), Status::Solved) << c;
    const int nv = p1.num_variables() - nbarriers;
    EXPECT_LT((r1.x() - *ref1).norm(), 1e-7 * (1.0 + ref1->norm())) << c;
    const VectorXd s_ref = ref1->tail(nbarriers);
    worst_slack = std::max(worst_slack, (out.slack - s_ref).cwiseAbs().maxCoeff() / (1.0 + s_ref.norm()));
    EXPECT_LT((out.slack - s_ref).cwiseAbs().maxCoeff(), 1e-7 * (1.0 + s_ref.norm())) << c << " " << to_string(mode);

    // Stage 2: the filter's QP with each barrier bound relaxed by the reference slack.
    QpProblem p2 = f.build_problem(J, x, u_nom);
    for (int b = 0; b < nbarriers; ++b) p2.u(b) += s_ref(b);
    const auto ref2 = reference_qp(p2);
    ASSERT_TRUE(ref2.has_value()) << c;
    VectorXd u_ref = mode == FeasibilityMode::RangeSpace ? VectorXd(f.range_basis().range() * *ref2) : *ref2;
    worst_u = std::max(worst_u, (out.u - u_ref).norm() / (1.0 + u_ref.norm()));
    EXPECT_LT((out.u - u_ref).norm(), 1e-6 * (1.0 + u_ref.norm())) << c << " " << to_string(mode);
    (void)nv;
  }
  EXPECT_GE(infeasible, cases / 4) << "too few infeasible cases to test recovery";
  std::cout << "recovery vs brute-force KKT: " << infeasible << " infeasible cases, worst slack error " << worst_slack
            << ", worst u error " << worst_u << "\n";
}

// No allocation on the per-step path, also on relaxed steps and with margins set.
TEST(Recovery, RelaxedStepsDoNotAllocate) {
  std::mt19937_64 rng(rangeguard_test::seed() + 901);
  const int m = 6, n = 7;
  const MatrixXd J = random_matrix(rng, m, n);
  const VectorXd x = 0.1 * random_vector(rng, m);
  const VectorXd u_nom = random_vector(rng, m);
  std::vector<BarrierPtr> barriers{
      std::make_shared<HalfSpace>(Eigen::Vector3d(0.0, 0.0, 1.0), x(2) + 0.5, 10.0),   // h = −0.5
      std::make_shared<HalfSpace>(Eigen::Vector3d(0.0, 0.0, -1.0), -x(2) + 0.5, 10.0),  // conflicts
      std::make_shared<SphereObstacle>(Eigen::Vector3d(x.head(3) + Eigen::Vector3d(0.3, 0.0, 0.0)), 0.2, 2.0)};
  for (FeasibilityMode mode : kAllModes) {
    SafetyFilter f(recovery_settings(m, n, VectorXd::Constant(n, 0.3), 0.01, mode), barriers);
    FilterOutput out = f.make_output();
    const VectorXd margin = VectorXd::Constant(3, 0.01), zero = VectorXd::Zero(0);
    std::vector<Status> statuses;
    statuses.reserve(8);
    long allocations = 0;
    {
      rangeguard_test::AllocationCounter counter;
      statuses.push_back(f.filter(J, x, u_nom, out));
      statuses.push_back(f.set_barrier_margin(margin, zero));
      statuses.push_back(f.filter(J, x, u_nom, out));
      statuses.push_back(f.filter(J, x, VectorXd::Zero(0), out));  // invalid input on the relaxed filter
      allocations = counter.count();
    }
    EXPECT_EQ(allocations, 0) << to_string(mode);
    EXPECT_EQ(statuses[0], Status::Relaxed) << to_string(mode);
    EXPECT_EQ(statuses[1], Status::Solved);
    EXPECT_EQ(statuses[2], Status::Relaxed) << to_string(mode);
    EXPECT_EQ(statuses[3], Status::InvalidInput);
    EXPECT_EQ(out.slack.norm(), 0.0);  // the fallback clears the slack
  }
}

// Margins: the row becomes −∂h/∂x u ≤ κh − μ; μ = 0 gives bit-identical steps.
TEST(Recovery, BarrierMarginTightensTheRow) {
  std::mt19937_64 rng(rangeguard_test::seed() + 902);
  MatrixXd J = random_matrix(rng, 3, 4);
  const VectorXd x = Eigen::Vector3d(0.0, 0.0, 0.02);
  const VectorXd u_nom = Eigen::Vector3d(0.1, 0.0, -0.5);  // into the floor
  std::vector<BarrierPtr> floor{std::make_shared<HalfSpace>(Eigen::Vector3d(0.0, 0.0, 1.0), 0.0, 10.0)};
  SafetyFilterSettings st;
  st.task_dim = 3;
  st.joint_dim = 4;
  st.dt = 0.01;
  SafetyFilter plain(st, floor), zero_margin(st, floor), tight(st, floor);
  FilterOutput a = plain.make_output(), b = zero_margin.make_output(), c = tight.make_output();
  const VectorXd none(0);
  ASSERT_EQ(zero_margin.set_barrier_margin(VectorXd::Zero(1), none), Status::Solved);
  ASSERT_EQ(tight.set_barrier_margin(VectorXd::Constant(1, 0.05), none), Status::Solved);
  ASSERT_EQ(plain.filter(J, x, u_nom, a), Status::Solved);
  ASSERT_EQ(zero_margin.filter(J, x, u_nom, b), Status::Solved);
  ASSERT_EQ(tight.filter(J, x, u_nom, c), Status::Solved);
  EXPECT_EQ((a.u - b.u).cwiseAbs().maxCoeff(), 0.0);
  EXPECT_EQ((a.qdot - b.qdot).cwiseAbs().maxCoeff(), 0.0);
  // Active floor: ḣ = u_z = −κh (plain) and −κh + μ (tight), certified as such.
  EXPECT_NEAR(a.hdot(0), -10.0 * 0.02, 1e-9);
  EXPECT_NEAR(c.hdot(0), -10.0 * 0.02 + 0.05, 1e-9);
  EXPECT_NEAR(c.hdot_certified(0), -10.0 * 0.02 + 0.05, 1e-15);
  InputError e = InputError::None;
  EXPECT_EQ(tight.set_barrier_margin(VectorXd::Zero(2), none, &e), Status::InvalidInput);
  EXPECT_EQ(e, InputError::BarrierMarginSize);
  EXPECT_EQ(tight.set_barrier_margin(VectorXd::Constant(1, -1.0), none, &e), Status::InvalidInput);
  EXPECT_EQ(e, InputError::BarrierMarginInvalid);
  EXPECT_EQ(tight.set_barrier_margin(VectorXd::Constant(1, std::nan("")), none, &e), Status::InvalidInput);
  EXPECT_EQ(tight.barrier_margin()(0), 0.05);  // unchanged on failure
}

TEST(Recovery, SettingsAreValidated) {
  std::vector<BarrierPtr> walls{std::make_shared<HalfSpace>(Eigen::Vector2d(1.0, 0.0), 0.1, 5.0)};
  SafetyFilterSettings st = recovery_settings(2, 2, VectorXd::Constant(2, 1.0));
  st.relaxation_weight = VectorXd::Ones(2);
  EXPECT_INVALID(SafetyFilter(st, walls), "relaxation_weight has 2 entries");
  st.relaxation_weight = VectorXd::Constant(1, 0.0);
  EXPECT_INVALID(SafetyFilter(st, walls), "relaxation_weight[0]");
  st.relaxation_weight = VectorXd::Constant(1, std::numeric_limits<double>::infinity());
  EXPECT_INVALID(SafetyFilter(st, walls), "finite and > 0");
  st.relaxation_weight.resize(0);
  st.infeasible = static_cast<InfeasibleResponse>(7);
  EXPECT_INVALID(SafetyFilter(st, walls), "allowed: stop, least_violation");
  st.infeasible = InfeasibleResponse::Stop;
  SafetyFilter stop(st, walls);
  EXPECT_INVALID(stop.build_relaxation_problem(MatrixXd::Identity(2, 2), VectorXd::Zero(2), VectorXd::Zero(2)),
                 "least_violation");
  EXPECT_EQ(infeasible_response_from_string("least_violation"), InfeasibleResponse::LeastViolation);
  EXPECT_INVALID(infeasible_response_from_string("soft"), "allowed: stop, least_violation");
}

// Configuration rows are soft too: joint 0 starts 5 cm beyond its upper position limit, whose row
// asks for q̇₀ ≤ κc = −0.25 rad/s against a rate limit of 0.1 rad/s: the least violation runs the
// joint back at the limit with slack 0.15; the slack also matches brute-force KKT of stage 1.
TEST(Recovery, ConfigurationRowsAreRelaxed) {
  const int n = 2;
  std::vector<ConfigurationBarrierPtr> cb{
      std::make_shared<JointPositionLimits>(Eigen::Vector2d(-1.0, -1.0), Eigen::Vector2d(1.0, 1.0), 0.0, 5.0)};
  auto set = std::make_shared<ConfigurationBarrierSet>(cb, n, 0);
  SafetyFilter f(recovery_settings(2, n, VectorXd::Constant(n, 0.1)), {}, set);
  FilterOutput out = f.make_output();
  const MatrixXd J = MatrixXd::Identity(2, 2);
  const Eigen::Vector2d q(1.05, 0.0);
  const Eigen::Matrix3Xd points(3, 0);
  const MatrixXd pj(0, n);
  const VectorXd u_nom = Eigen::Vector2d(0.05, 0.02);
  ASSERT_EQ(f.filter(J, q, u_nom, q, points, pj, out), Status::Relaxed);
  int relaxed_rows = 0;
  for (int i = 0; i < out.configuration_slack.size(); ++i)
    if (out.configuration_slack(i) > 0.0) {
      ++relaxed_rows;
      EXPECT_NEAR(out.configuration_slack(i), 0.25 - 0.1, 1e-9);
      EXPECT_NEAR(out.configuration_hdot(i), out.configuration_hdot_certified(i), 1e-9);
    }
  EXPECT_EQ(relaxed_rows, 1);
  EXPECT_NEAR(out.qdot(0), -0.1, 1e-12);
  EXPECT_NEAR(out.qdot(1), 0.02, 1e-9);
  const QpProblem p1 = f.build_relaxation_problem(J, q, u_nom, q, points, pj);
  const auto ref = reference_qp(p1);
  ASSERT_TRUE(ref.has_value());
  const VectorXd s_ref = ref->tail(out.configuration_slack.size());
  EXPECT_LT((s_ref - out.configuration_slack).cwiseAbs().maxCoeff(), 1e-9);
}

// A zero Jacobian (rank 0: no variable in range_space) inside a wall: nothing can move, the least
// violation is the whole demand s = −κh, the step is Relaxed with q̇ = 0, in every mode.
TEST(Recovery, ZeroJacobianRelaxesTheWholeDemand) {
  std::vector<BarrierPtr> wall{std::make_shared<HalfSpace>(Eigen::Vector2d(1.0, 0.0), 0.1, 5.0)};
  for (FeasibilityMode mode : kAllModes) {
    SafetyFilter f(recovery_settings(2, 3, VectorXd::Constant(3, 1.0), 0.01, mode), wall);
    FilterOutput out = f.make_output();
    const Status status = f.filter(MatrixXd::Zero(2, 3), VectorXd::Zero(2), Eigen::Vector2d(0.3, 0.1), out);
    if (mode == FeasibilityMode::None) {
      // mode None solves in u without feasibility rows: u₁ ≥ 0.5 is reachable in u, so it is not infeasible
      EXPECT_EQ(status, Status::Solved);
      continue;
    }
    ASSERT_EQ(status, Status::Relaxed) << to_string(mode);
    EXPECT_NEAR(out.slack(0), 0.5, 1e-9) << to_string(mode);
    EXPECT_EQ(out.qdot.norm(), 0.0);
  }
}

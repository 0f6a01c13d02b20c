// Singularity robustness of SafetyFilter (docs/singularity.md): damped execution against an
// independent reference, the diagnostics and warnings, validation, and no allocation per call.
//
// Reference: Eigen's JacobiSVD of J (not the library's one-sided Jacobi) gives V_r, the rank by the
// same threshold rule, and the QP of damped execution written in the joint velocity itself,
//     q̇ = V_r c:  minimize ½‖J V_r c − u_nom‖²_W + ½λ²‖c‖²
//                 subject to −∂h/∂x J V_r c ≤ κh,  −q̇_lim ≤ V_r c ≤ q̇_lim,
// solved by brute-force KKT enumeration (test_reference.hpp). Nothing of the filter's variable
// (y, the maps U_r diag(a), V_r diag(a) Σ⁻¹) appears in it.
#include <gtest/gtest.h>

#include <Eigen/Dense>
#include <Eigen/SVD>
#include <cmath>
#include <limits>
#include <random>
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

namespace {

constexpr double kInf = std::numeric_limits<double>::infinity();

MatrixXd random_orthogonal(std::mt19937_64& rng, int k) {
  Eigen::HouseholderQR<MatrixXd> qr(random_matrix(rng, k, k));
  return qr.householderQ() * MatrixXd::Identity(k, k);
}

// J = U diag(σ) Vᵀ with chosen singular values: O(1), near-singular (1e-5 .. 1e-2) or exactly 0.
MatrixXd near_singular_jacobian(std::mt19937_64& rng, int m, int n, VectorXd& sigma) {
  const int p = std::min(m, n);
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  sigma.resize(p);
  for (int i = 0; i < p; ++i) {
    const double kind = unit(rng);
    sigma(i) = kind < 0.5 ? 0.3 + unit(rng) : (kind < 0.85 ? std::pow(10.0, -5.0 + 3.0 * unit(rng)) : 0.0);
  }
  sigma(0) = 0.5 + unit(rng);  // at least one O(1) direction
  MatrixXd S = MatrixXd::Zero(m, n);
  for (int i = 0; i < p; ++i) S(i, i) = sigma(i);
  return random_orthogonal(rng, m) * S * random_orthogonal(rng, n).transpose();
}

Scenario damped_scenario(std::mt19937_64& rng, bool weighted, bool limits) {
  std::uniform_int_distribution<int> dim(1, 5);
  Scenario s;
  s.m = dim(rng);
  s.n = dim(rng);
  VectorXd sigma;
  s.J = near_singular_jacobian(rng, s.m, s.n, sigma);
  s.x = random_vector(rng, s.m);
  s.u_nom = random_vector(rng, s.m, 2.0);
  if (weighted) {
    const MatrixXd A = random_matrix(rng, s.m, s.m);
    s.W = A * A.transpose() + 0.5 * MatrixXd::Identity(s.m, s.m);
  }
  if (limits) {
    s.qlim.resize(s.n);
    std::uniform_real_distribution<double> unit(0.0, 1.0);
    for (int i = 0; i < s.n; ++i) s.qlim(i) = 0.2 + 1.3 * unit(rng);
  }
  s.G.resize(0, s.m);
  const int nb = std::uniform_int_distribution<int>(0, 3)(rng);
  for (int i = 0; i < nb; ++i) rangeguard_test::add_random_barrier(s, rng);
  return s;
}

SafetyFilterSettings damped_settings(const Scenario& s, double lambda) {
  SafetyFilterSettings st;
  st.task_dim = s.m;
  st.joint_dim = s.n;
  st.weight = s.W;
  st.joint_velocity_limit = s.qlim;
  st.singularity.damping = lambda;
  return st;
}

// V_r of J from Eigen's JacobiSVD, rank by the filter's documented rule (RankSettings defaults);
// sigma_r: the r singular values.
MatrixXd reference_row_basis(const MatrixXd& J, VectorXd* sigma_r = nullptr) {
  Eigen::JacobiSVD<MatrixXd> svd(J, Eigen::ComputeFullV);
  const VectorXd& sv = svd.singularValues();
  const double threshold = std::max(1e-12, 1e-8 * (sv.size() ? sv(0) : 0.0));
  int r = 0;
  while (r < sv.size() && sv(r) > threshold) ++r;
  if (sigma_r) *sigma_r = sv.head(r);
  return svd.matrixV().leftCols(r);
}

// The reference joint velocity of damped execution (see the file comment), with the damping of
// direction i: λ_i² = λ² in every direction (region 0), else λ² (1 − (σ_i/ε)²) where σ_i < ε.
std::optional<VectorXd> reference_damped_qdot(const Scenario& s, double lambda, double region = 0.0) {
  VectorXd sigma;
  const MatrixXd Vr = reference_row_basis(s.J, &sigma);
  const int r = static_cast<int>(Vr.cols());
  VectorXd lambda2(r);
  for (int i = 0; i < r; ++i)
    lambda2(i) = region == 0.0 ? lambda * lambda
                               : lambda * lambda * std::max(0.0, 1.0 - (sigma(i) / region) * (sigma(i) / region));
  const MatrixXd W = s.weight();
  const MatrixXd JV = s.J * Vr;
  const int nb = static_cast<int>(s.h.size()), nl = static_cast<int>(s.qlim.size());
  QpProblem p;
  p.H = JV.transpose() * W * JV;
  p.H.diagonal() += lambda2;
  p.g = -JV.transpose() * W * s.u_nom;
  p.A_eq.resize(0, r);
  p.b_eq.resize(0);
  p.C.resize(nb + nl, r);
  p.l.resize(nb + nl);
  p.u.resize(nb + nl);
  if (nb > 0) {
    p.C.topRows(nb) = -s.G * JV;
    p.l.head(nb).setConstant(-kInf);
    p.u.head(nb) = s.kappa.cwiseProduct(s.h);
  }
  if (nl > 0) {
    p.C.bottomRows(nl) = Vr;
    p.l.tail(nl) = -s.qlim;
    p.u.tail(nl) = s.qlim;
  }
  const auto c = reference_qp(p, 1e-10);
  if (!c) return std::nullopt;
  return VectorXd(Vr * *c);
}

TEST(Singularity, DampedExecutionMatchesBruteForceReference) {
  std::mt19937_64 rng(rangeguard_test::seed() + 1200);
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  const int cases = rangeguard_test::count(300);
  int compared = 0, with_active_rows = 0;
  for (int c = 0; c < cases; ++c) {
    const Scenario s = damped_scenario(rng, c % 3 == 1, c % 2 == 0);
    const double lambda = std::pow(10.0, -3.0 + 2.5 * unit(rng));  // 1e-3 .. 0.3
    const double region = c % 4 < 2 ? 0.0 : std::pow(10.0, -3.0 + 3.0 * unit(rng));  // 0, or 1e-3 .. 1
    SafetyFilterSettings st = damped_settings(s, lambda);
    st.singularity.damping_region = region;
    SafetyFilter f(st, s.barriers);
    FilterOutput out = f.make_output();
    const Status status = f.filter(s.J, s.x, s.u_nom, out);
    const auto ref = reference_damped_qdot(s, lambda, region);
    ASSERT_TRUE(ref.has_value()) << "case " << c;  // q̇ = 0 is feasible (h ≥ 0): never infeasible
    ASSERT_EQ(status, Status::Solved) << "case " << c;
    const double scale = 1.0 + ref->norm();
    EXPECT_LE((out.qdot - *ref).norm(), 1e-6 * scale) << "case " << c << " lambda " << lambda;
    // What the robot executes is J q̇; the certificate holds for it (not for the request).
    const VectorXd u_exec = s.J * out.qdot;
    EXPECT_LE((out.u_exec - u_exec).norm(), 1e-12 * (1.0 + u_exec.norm())) << "case " << c;
    for (int i = 0; i < s.h.size(); ++i)
      EXPECT_LE(-s.G.row(i).dot(u_exec), s.kappa(i) * s.h(i) + 1e-8 * (1.0 + u_exec.norm())) << "case " << c;
    for (int i = 0; i < s.qlim.size(); ++i) EXPECT_LE(std::abs(out.qdot(i)), s.qlim(i) * (1.0 + 1e-9)) << "case " << c;
    // With u = 0 feasible, the optimum's cost is at most ½‖u_nom‖²_W, so ½λ²‖q̇‖² ≤ ½‖u_nom‖²_W.
    const double unom_w = std::sqrt(s.u_nom.dot(s.weight() * s.u_nom));
    if (region == 0.0) EXPECT_LE(out.qdot.norm(), unom_w / lambda * (1.0 + 1e-9)) << "case " << c;
    ++compared;
    if (out.num_active > 0) ++with_active_rows;
  }
  EXPECT_EQ(compared, cases);
  EXPECT_GT(with_active_rows, cases / 10);  // the comparison covers constrained optima, not only DLS
}

TEST(Singularity, DampedWithoutActiveRowsIsDampedLeastSquares) {
  std::mt19937_64 rng(rangeguard_test::seed() + 1201);
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  for (int c = 0; c < rangeguard_test::count(100); ++c) {
    const int m = 1 + c % 6, n = 1 + (c / 6) % 7;
    VectorXd sigma;
    const MatrixXd J = near_singular_jacobian(rng, m, n, sigma);
    const double lambda = std::pow(10.0, -3.0 + 2.5 * unit(rng));
    SafetyFilterSettings st;
    st.task_dim = m;
    st.joint_dim = n;
    st.singularity.damping = lambda;
    SafetyFilter f(st);
    FilterOutput out = f.make_output();
    const VectorXd u_nom = random_vector(rng, m);
    ASSERT_EQ(f.filter(J, VectorXd::Zero(m), u_nom, out), Status::Solved);
    // (JᵀJ + λ²I)⁻¹ Jᵀ u_nom, the closed form of damped least squares (exact zero σ add nothing).
    const VectorXd dls = (J.transpose() * J + lambda * lambda * MatrixXd::Identity(n, n)).ldlt().solve(J.transpose() * u_nom);
    EXPECT_LE((out.qdot - dls).norm(), 1e-8 * (1.0 + dls.norm())) << "case " << c;
    EXPECT_LE(out.qdot.norm(), u_nom.norm() / (2.0 * lambda) * (1.0 + 1e-9));  // max σ/(σ²+λ²) = 1/(2λ)
  }
}

TEST(Singularity, DampingRegionLeavesWellConditionedStepsUndamped) {
  // σ_r ≥ ε: every λ_i = 0, a_i = 1 and effort_i = 0 exactly, so the step equals the undamped one
  // bit for bit; below ε it differs.
  std::mt19937_64 rng(rangeguard_test::seed() + 1204);
  int differ = 0;
  for (int c = 0; c < rangeguard_test::count(60); ++c) {
    const Scenario s = damped_scenario(rng, c % 2 == 1, c % 3 == 0);
    SafetyFilterSettings st = damped_settings(s, 0.1);
    Eigen::JacobiSVD<MatrixXd> svd(s.J);
    const double sigma_r = reference_row_basis(s.J).cols() ? svd.singularValues()(reference_row_basis(s.J).cols() - 1) : 0.0;
    st.singularity.damping_region = c % 2 == 0 ? 0.5 * sigma_r : 2.0 * sigma_r;
    SafetyFilter damped(st, s.barriers);
    SafetyFilter plain(damped_settings(s, 0.0), s.barriers);
    FilterOutput a = damped.make_output(), b = plain.make_output();
    ASSERT_EQ(damped.filter(s.J, s.x, s.u_nom, a), Status::Solved);
    ASSERT_EQ(plain.filter(s.J, s.x, s.u_nom, b), Status::Solved);
    if (c % 2 == 0) {
      EXPECT_EQ(a.qdot, b.qdot) << "case " << c;
      EXPECT_EQ(a.u_exec, b.u_exec) << "case " << c;
    } else {
      differ += (a.qdot - b.qdot).norm() > 1e-12;
    }
  }
  EXPECT_GT(differ, 0);
}

TEST(Singularity, DiagnosticsMatchReferenceSvd) {
  std::mt19937_64 rng(rangeguard_test::seed() + 1202);
  for (int c = 0; c < rangeguard_test::count(60); ++c) {
    const Scenario s = damped_scenario(rng, false, c % 2 == 0);
    SafetyFilterSettings st = damped_settings(s, c % 3 == 0 ? 0.0 : 0.05);
    st.singularity.warning_sigma = 0.0;  // warnings tested below
    st.rank.decomposition = Decomposition::Svd;  // exact diagnostics at every step
    SafetyFilterSettings sq = st;
    sq.rank.decomposition = Decomposition::Qr;  // the default: certified bounds on its QR steps
    SafetyFilter f(st, s.barriers), fq(sq, s.barriers);
    FilterOutput out = f.make_output(), oq = fq.make_output();
    ASSERT_EQ(f.filter(s.J, s.x, s.u_nom, out), Status::Solved);
    ASSERT_EQ(fq.filter(s.J, s.x, s.u_nom, oq), Status::Solved);
    Eigen::JacobiSVD<MatrixXd> svd(s.J);
    const VectorXd& sv = svd.singularValues();
    const int r = static_cast<int>(reference_row_basis(s.J).cols());
    EXPECT_EQ(out.rank, r);
    EXPECT_TRUE(out.sigma_exact);
    EXPECT_NEAR(out.sigma_max, sv(0), 1e-12 * sv(0));
    EXPECT_NEAR(out.sigma_range_min, sv(r - 1), 1e-9 * sv(0));
    EXPECT_EQ(out.max_abs_qdot, out.qdot.cwiseAbs().maxCoeff());
    EXPECT_EQ(out.warnings, 0u);
    EXPECT_EQ(oq.rank, r);
    EXPECT_EQ(oq.sigma_exact, !fq.range_basis().used_qr());
    if (oq.sigma_exact) {
      EXPECT_NEAR(oq.sigma_max, sv(0), 1e-12 * sv(0));
      EXPECT_NEAR(oq.sigma_range_min, sv(r - 1), 1e-9 * sv(0));
    } else {  // 1/‖R⁻¹‖_F ≤ σ_min ≤ √p/‖R⁻¹‖_F, σ_max ≤ ‖J‖_F ≤ √p σ_max
      const double rp = std::sqrt(double(std::min(s.m, s.n))), e = 1e-12;
      EXPECT_LE(oq.sigma_range_min, sv(r - 1) * (1 + e));
      EXPECT_LE(sv(r - 1), rp * oq.sigma_range_min * (1 + e));
      EXPECT_LE(sv(0), oq.sigma_max * (1 + e));
      EXPECT_LE(oq.sigma_max, rp * sv(0) * (1 + e));
    }
  }
}

TEST(Singularity, WarningsFireAtTheirLevels) {
  // J = diag(1, σ2) on two joints: σ_r = σ2, q̇ = J† u_nom = (u1, u2/σ2) undamped.
  // With the SVD, σ_r is exact. With the default Qr (below), steps with σ_min ≥ warning_sigma
  // certified take the QR path and report the bound 1/‖R⁻¹‖_F = (1 + 1/σ2²)^(-1/2) instead.
  for (Decomposition d : {Decomposition::Svd, Decomposition::Qr}) {
  SCOPED_TRACE(to_string(d));
  SafetyFilterSettings st;
  st.task_dim = 2;
  st.joint_dim = 2;
  st.rank.decomposition = d;
  st.singularity.warning_sigma = 1e-3;
  st.singularity.warning_joint_rate = VectorXd::Constant(2, 10.0);
  SafetyFilter f(st);
  FilterOutput out = f.make_output();
  const VectorXd x = VectorXd::Zero(2);
  struct Case {
    double sigma2, u2;
    bool near_singular, extreme;
  };
  for (const Case& c : {Case{0.5, 1.0, false, false}, Case{2e-3, 1e-2, false, false}, Case{5e-4, 1e-3, true, false},
                        Case{0.5, 6.0, false, true}, Case{5e-4, 1.0, true, true}, Case{0.1, 0.999, false, false}}) {
    MatrixXd J = MatrixXd::Identity(2, 2);
    J(1, 1) = c.sigma2;
    const VectorXd u_nom = (VectorXd(2) << 0.5, c.u2).finished();
    ASSERT_EQ(f.filter(J, x, u_nom, out), Status::Solved);
    const double bound = 1.0 / std::sqrt(1.0 + 1.0 / (c.sigma2 * c.sigma2));
    EXPECT_EQ(out.sigma_exact, !f.range_basis().used_qr());
    EXPECT_EQ(f.range_basis().used_qr(), d == Decomposition::Qr && bound >= 1e-3) << c.sigma2;  // the floor: warning_sigma
    EXPECT_NEAR(out.sigma_range_min, out.sigma_exact ? c.sigma2 : bound, 1e-15);
    EXPECT_NEAR(out.max_abs_qdot, std::max(0.5, c.u2 / c.sigma2), 1e-9 * (c.u2 / c.sigma2));
    EXPECT_EQ(has_warning(out.warnings, FilterWarning::NearSingular), c.near_singular) << c.sigma2;
    EXPECT_EQ(has_warning(out.warnings, FilterWarning::JointRateExtreme), c.extreme) << c.sigma2 << " " << c.u2;
  }
  // Without warning_joint_rate the limits are the level: an active limit row is not a warning.
  SafetyFilterSettings lim = st;
  lim.singularity.warning_joint_rate.resize(0);
  lim.joint_velocity_limit = VectorXd::Constant(2, 1.0);
  SafetyFilter g(lim);
  FilterOutput go = g.make_output();
  MatrixXd J = MatrixXd::Identity(2, 2);
  J(1, 1) = 0.01;
  ASSERT_EQ(g.filter(J, x, (VectorXd(2) << 0.5, 1.0).finished(), go), Status::Solved);
  EXPECT_NEAR(go.max_abs_qdot, 1.0, 1e-9);  // the limit row is active
  EXPECT_EQ(go.joint_limit_active(1), 1);
  EXPECT_FALSE(has_warning(go.warnings, FilterWarning::JointRateExtreme));
  // A failed step: q̇ = 0, so no JointRateExtreme, but σ_r is still reported.
  J(1, 1) = 1e-4;
  ASSERT_EQ(g.filter(J, x, (VectorXd(2) << std::nan(""), 1.0).finished(), go), Status::InvalidInput);
  EXPECT_EQ(go.max_abs_qdot, 0.0);
  EXPECT_EQ(go.warnings, 0u);  // inputs rejected before J was decomposed
  }
}

TEST(Singularity, SettingsAreValidated) {
  SafetyFilterSettings st;
  st.task_dim = 3;
  st.joint_dim = 2;
  st.singularity.damping = -1.0;
  EXPECT_INVALID(SafetyFilter{st}, "singularity.damping");
  st.singularity.damping = std::nan("");
  EXPECT_INVALID(SafetyFilter{st}, "singularity.damping");
  st.singularity.damping = kInf;
  EXPECT_INVALID(SafetyFilter{st}, "singularity.damping");
  st.singularity.damping = 0.1;
  st.mode = FeasibilityMode::Equality;
  EXPECT_INVALID(SafetyFilter{st}, "needs mode = range_space");
  st.mode = FeasibilityMode::RangeSpace;
  EXPECT_NO_THROW(SafetyFilter{st});
  st.singularity.damping_region = -0.1;
  EXPECT_INVALID(SafetyFilter{st}, "singularity.damping_region");
  st.singularity.damping_region = kInf;
  EXPECT_INVALID(SafetyFilter{st}, "singularity.damping_region");
  st.singularity.damping_region = 0.1;
  EXPECT_NO_THROW(SafetyFilter{st});
  st.singularity.warning_sigma = -1e-3;
  EXPECT_INVALID(SafetyFilter{st}, "singularity.warning_sigma");
  st.singularity.warning_sigma = 1e-3;
  st.singularity.warning_joint_rate = VectorXd::Constant(3, 1.0);
  EXPECT_INVALID(SafetyFilter{st}, "warning_joint_rate has 3 entries");
  st.singularity.warning_joint_rate = (VectorXd(2) << 1.0, 0.0).finished();
  EXPECT_INVALID(SafetyFilter{st}, "warning_joint_rate[1]");
  st.singularity.warning_joint_rate = (VectorXd(2) << 1.0, kInf).finished();
  EXPECT_NO_THROW(SafetyFilter{st});
}

// RankSettings::decomposition = Qr against Svd, on the same calls: every mode, weighted or not, with
// joint-rate limits and barriers, damping off, in a region or everywhere, and three warning levels.
// The step (status, rank, u, q̇, u_exec, warnings) is the same to rounding. A QR-path call reports the
// certified bounds (sigma_exact = false), which bracket the SVD's values; any other call the exact values.
TEST(Singularity, QrDecompositionGivesTheSvdStep) {
  std::mt19937_64 rng(rangeguard_test::seed() + 1205);
  int qr_calls = 0, svd_calls = 0;
  for (int c = 0; c < rangeguard_test::count(240); ++c) {
    Scenario s = damped_scenario(rng, c % 2 == 1, c % 3 == 0);
    if (c % 4 == 0) {  // well-conditioned J as well, where the QR path is the rule
      VectorXd sv = VectorXd::Zero(std::min(s.m, s.n));
      for (int i = 0; i < sv.size(); ++i) sv(i) = 0.3 + 0.5 * i;
      MatrixXd S = MatrixXd::Zero(s.m, s.n);
      for (int i = 0; i < sv.size(); ++i) S(i, i) = sv(i);
      s.J = random_orthogonal(rng, s.m) * S * random_orthogonal(rng, s.n).transpose();
    }
    const double damping = c % 3 == 0 ? 0.0 : 0.05;
    SafetyFilterSettings st = damped_settings(s, damping);
    st.rank.decomposition = Decomposition::Svd;
    st.mode = static_cast<FeasibilityMode>(c % 4);
    if (st.mode != FeasibilityMode::RangeSpace) st.singularity.damping = 0.0;
    st.singularity.damping_region = c % 5 == 0 ? 0.0 : 0.1;
    st.singularity.warning_sigma = c % 7 == 0 ? 0.0 : (c % 7 == 1 ? 0.5 : 1e-3);
    SafetyFilterSettings sq = st;
    sq.rank.decomposition = Decomposition::Qr;
    SafetyFilter fs(st, s.barriers), fq(sq, s.barriers);
    FilterOutput a = fs.make_output(), b = fq.make_output();
    const MatrixXd dJ = 0.01 * random_matrix(rng, s.m, s.n);
    for (int k = 0; k < 3; ++k) {  // a short path: the QR path and the SVD's warm start in turn
      const MatrixXd J = s.J + k * dJ;
      SCOPED_TRACE("case " + std::to_string(c) + " step " + std::to_string(k) + " " + std::to_string(s.m) + " x " +
                   std::to_string(s.n) + " mode " + to_string(st.mode));
      const Status ss = fs.filter(J, s.x, s.u_nom, a), sb = fq.filter(J, s.x, s.u_nom, b);
      ASSERT_EQ(ss, sb);
      ASSERT_EQ(a.rank, b.rank);
      const double scale = 1.0 + a.qdot.cwiseAbs().maxCoeff() + a.u.cwiseAbs().maxCoeff();
      EXPECT_LE((a.u - b.u).cwiseAbs().maxCoeff(), 1e-9 * scale);
      EXPECT_LE((a.qdot - b.qdot).cwiseAbs().maxCoeff(), 1e-9 * scale);
      EXPECT_LE((a.u_exec - b.u_exec).cwiseAbs().maxCoeff(), 1e-9 * scale);
      EXPECT_EQ(a.warnings, b.warnings);
      EXPECT_TRUE(a.sigma_exact);
      const bool qr = fq.range_basis().used_qr();
      EXPECT_EQ(b.sigma_exact, !qr);
      (qr ? qr_calls : svd_calls) += 1;
      const double p = std::min(s.m, s.n), e = 1e-12 * (1.0 + a.sigma_max);
      if (qr) {
        EXPECT_LE(b.sigma_min, a.sigma_min + e);
        EXPECT_LE(a.sigma_min, std::sqrt(p) * b.sigma_min + e);
        EXPECT_LE(a.sigma_max, b.sigma_max + e);
        EXPECT_LE(b.sigma_max, std::sqrt(p) * a.sigma_max + e);
        EXPECT_EQ(b.sigma_range_min, b.sigma_min);
        // Taken only where the singularity settings cannot act.
        EXPECT_GE(b.sigma_min, st.singularity.warning_sigma);
        if (damping > 0.0 && st.mode == FeasibilityMode::RangeSpace) {
          EXPECT_GT(st.singularity.damping_region, 0.0);
          EXPECT_GE(b.sigma_min, st.singularity.damping_region);
        }
        EXPECT_NEAR(fq.range_basis().sigma_min(), a.sigma_min, e);  // exact on demand
      } else if (is_success(ss) || ss == Status::InvalidInput) {
        EXPECT_NEAR(b.sigma_min, a.sigma_min, e);
        EXPECT_NEAR(b.sigma_max, a.sigma_max, e);
        EXPECT_NEAR(b.sigma_range_min, a.sigma_range_min, e);
      }
    }
    if (::testing::Test::HasFailure()) return;
  }
  EXPECT_GT(qr_calls, 0);
  EXPECT_GT(svd_calls, 0);
}

TEST(Singularity, DampedFilterDoesNotAllocate) {
  std::mt19937_64 rng(rangeguard_test::seed() + 1203);
  const int m = 6, n = 7;
  std::vector<MatrixXd> Js;
  VectorXd sigma;
  for (int i = 0; i < 4; ++i) Js.push_back(near_singular_jacobian(rng, m, n, sigma));
  Js.push_back(MatrixXd::Zero(m, n));
  const VectorXd x = 0.1 * random_vector(rng, m);
  const VectorXd u_nom = random_vector(rng, m);
  std::vector<BarrierPtr> barriers{
      std::make_shared<HalfSpace>(Eigen::Vector3d(1.0, 0.0, 0.0), x(0) - 0.01, 5.0, 0),
      std::make_shared<SphereObstacle>(Eigen::Vector3d(x.head(3) + Eigen::Vector3d(0.0, 0.2, 0.0)), 0.15, 2.0)};
  const MatrixXd A = random_matrix(rng, m, m);
  for (Decomposition d : {Decomposition::Svd, Decomposition::Qr})
  for (bool weighted : {false, true}) {
    SafetyFilterSettings st;
    st.task_dim = m;
    st.joint_dim = n;
    st.rank.decomposition = d;
    st.singularity.damping = 0.05;
    st.joint_velocity_limit = VectorXd::Constant(n, 2.0);
    if (weighted) st.weight = A * A.transpose() + MatrixXd::Identity(m, m);
    SafetyFilter f(st, barriers);
    FilterOutput out = f.make_output();
    int solved = 0;
    long allocations = 0;
    {
      rangeguard_test::AllocationCounter counter;
      for (int rep = 0; rep < 2; ++rep)
        for (const MatrixXd& J : Js) solved += f.filter(J, x, u_nom, out) == Status::Solved;
      allocations = counter.count();
    }
    EXPECT_EQ(allocations, 0) << (weighted ? "weighted" : "identity") << " " << to_string(d);
    EXPECT_EQ(solved, 2 * static_cast<int>(Js.size()));
  }
}

}  // namespace

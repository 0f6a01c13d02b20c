// Tests of RangeBasis (paper IV-A, eqs. 19-22) against independent references:
// Jacobians built with known singular values (J = A diag(s) Bᵀ with random orthogonal A, B),
// the four Penrose conditions, a pseudoinverse from a column-pivoting QR and the eigenvalues
// of JᵀJ.
#include <gtest/gtest.h>

#include <Eigen/Dense>
#include <Eigen/QR>
#include <algorithm>
#include <cmath>
#include <limits>
#include <random>
#include <stdexcept>
#include <vector>

#include "rangeguard/range_basis.hpp"
#include "test_reference.hpp"
#include "test_support.hpp"

using Eigen::MatrixXd;
using Eigen::VectorXd;
using rangeguard::Decomposition;
using rangeguard::RangeBasis;
using rangeguard::RankSettings;
using rangeguard::Status;
using rangeguard_test::random_matrix;

namespace {

/// Most tests here are of the SVD, which is not the default decomposition: s with decomposition = Svd.
RankSettings svd_settings(RankSettings s = {}) {
  s.decomposition = Decomposition::Svd;
  return s;
}

/// Pseudoinverse from a column-pivoting QR (no SVD): J = B R with B an orthonormal basis of
/// range(J) and R = Bᵀ J of full row rank, so J† = Rᵀ (R Rᵀ)⁻¹ Bᵀ.
MatrixXd qr_pinv(const MatrixXd& J, double threshold, int* rank = nullptr) {
  Eigen::ColPivHouseholderQR<MatrixXd> qr(J);
  qr.setThreshold(threshold);
  const int r = static_cast<int>(qr.rank());
  if (rank) *rank = r;
  const MatrixXd B = (qr.householderQ() * MatrixXd::Identity(J.rows(), J.rows())).leftCols(r);
  const MatrixXd R = B.transpose() * J;
  return R.transpose() * (R * R.transpose()).ldlt().solve(B.transpose());
}

MatrixXd random_orthogonal(std::mt19937_64& rng, int k) {
  Eigen::HouseholderQR<MatrixXd> qr(random_matrix(rng, k, k));
  return qr.householderQ() * MatrixXd::Identity(k, k);
}

/// J = A diag(s) Bᵀ (m x n) with the given singular values (size min(m, n), any order).
MatrixXd with_singular_values(std::mt19937_64& rng, int m, int n, const VectorXd& s) {
  MatrixXd S = MatrixXd::Zero(m, n);
  for (int i = 0; i < s.size(); ++i) S(i, i) = s(i);
  return random_orthogonal(rng, m) * S * random_orthogonal(rng, n).transpose();
}

/// Checks every documented property of a RangeBasis computed from J with the expected rank.
void check_basis(const RangeBasis& rb, const MatrixXd& J, int expected_rank, double tol) {
  const int m = static_cast<int>(J.rows()), n = static_cast<int>(J.cols());
  const double scale = std::max(1.0, J.norm());
  ASSERT_EQ(rb.rank(), expected_rank);
  const int r = rb.rank();
  const MatrixXd Ur = rb.range();
  const MatrixXd N = rb.nullspace();
  const MatrixXd P = rb.pinv();
  ASSERT_EQ(Ur.rows(), m);
  ASSERT_EQ(Ur.cols(), r);
  ASSERT_EQ(N.rows(), m);
  ASSERT_EQ(N.cols(), m - r);
  ASSERT_EQ(P.rows(), n);
  ASSERT_EQ(P.cols(), m);
  ASSERT_EQ(rb.U().rows(), m);
  ASSERT_EQ(rb.U().cols(), m);

  // U = [U_r N] orthogonal.
  EXPECT_LE((rb.U().transpose() * rb.U() - MatrixXd::Identity(m, m)).norm(), tol);
  EXPECT_LE((Ur.transpose() * Ur - MatrixXd::Identity(r, r)).norm(), tol);
  EXPECT_LE((N.transpose() * N - MatrixXd::Identity(m - r, m - r)).norm(), tol);
  // N spans null(Jᵀ): JᵀN = 0 and dim = m − r; U_r spans range(J): (I − U_r U_rᵀ) J = 0.
  EXPECT_LE((J.transpose() * N).norm(), tol * scale);
  EXPECT_LE(((MatrixXd::Identity(m, m) - Ur * Ur.transpose()) * J).norm(), tol * scale);

  // Four Penrose conditions.
  const double pscale = std::max(1.0, P.norm());
  EXPECT_LE((J * P * J - J).norm(), tol * scale * scale * pscale) << "J J+ J = J";
  EXPECT_LE((P * J * P - P).norm(), tol * pscale * pscale * scale) << "J+ J J+ = J+";
  EXPECT_LE(((J * P).transpose() - J * P).norm(), tol * scale * pscale) << "(J J+)' = J J+";
  EXPECT_LE(((P * J).transpose() - P * J).norm(), tol * scale * pscale) << "(J+ J)' = J+ J";
  // J J+ is the orthogonal projector onto range(J) = U_r U_rᵀ.
  EXPECT_LE((J * P - Ur * Ur.transpose()).norm(), tol * scale * pscale);

  // range_to_joint = V_r Σ_r⁻¹: J V_r Σ_r⁻¹ = U_r, and (V_r Σ_r⁻¹) U_rᵀ = J+.
  const MatrixXd R2J = rb.range_to_joint();
  ASSERT_EQ(R2J.rows(), n);
  ASSERT_EQ(R2J.cols(), r);
  EXPECT_LE((J * R2J - Ur).norm(), tol * scale * pscale);
  EXPECT_LE((R2J * Ur.transpose() - P).norm(), tol * pscale);
}

}  // namespace

TEST(RangeBasis, RandomFullRankMatchesIndependentPinvAndSingularValues) {
  std::mt19937_64 rng(rangeguard_test::seed());
  std::uniform_int_distribution<int> dim(1, 8);
  const int cases = rangeguard_test::count(300);
  for (int c = 0; c < cases; ++c) {
    const int m = dim(rng), n = dim(rng);
    const MatrixXd J = random_matrix(rng, m, n);
    RangeBasis rb(m, n, svd_settings());
    ASSERT_EQ(rb.compute(J), Status::Solved);
    SCOPED_TRACE("case " + std::to_string(c) + " m=" + std::to_string(m) + " n=" + std::to_string(n));
    check_basis(rb, J, std::min(m, n), 1e-10);

    // Independent pseudoinverse (column-pivoting QR, not an SVD).
    const MatrixXd Pref = qr_pinv(J, 1e-12);
    EXPECT_LE((rb.pinv() - Pref).norm(), 1e-9 * std::max(1.0, Pref.norm()) * std::max(1.0, rb.cond()));

    // Singular values from the eigenvalues of JᵀJ or JJᵀ (whichever is min(m, n) square).
    const MatrixXd G = m <= n ? MatrixXd(J * J.transpose()) : MatrixXd(J.transpose() * J);
    Eigen::SelfAdjointEigenSolver<MatrixXd> es(G);
    VectorXd sref = es.eigenvalues().cwiseMax(0.0).cwiseSqrt().reverse();  // descending
    ASSERT_EQ(rb.singular_values().size(), std::min(m, n));
    EXPECT_LE((rb.singular_values() - sref).norm(), 1e-9 * std::max(1.0, sref(0)));
    EXPECT_NEAR(rb.sigma_max(), sref(0), 1e-9 * std::max(1.0, sref(0)));
    EXPECT_NEAR(rb.sigma_min(), sref(sref.size() - 1), 1e-9 * std::max(1.0, sref(0)));
    EXPECT_NEAR(rb.cond(), rb.sigma_max() / rb.sigma_min(), 1e-12 * rb.cond());
    EXPECT_EQ(rb.task_dim(), m);
    EXPECT_EQ(rb.joint_dim(), n);
  }
}

// Every fixed-size Jacobi kernel (tall 9 x 7 and 6 x 5, wide 6 x 7, square 6 x 6 and 7 x 7) and the
// run-time-sized one (the other shapes), cold and warm-started along a smooth sequence, full rank and
// rank-deficient: singular values against the known ones and every property of check_basis.
TEST(RangeBasis, FixedSizeKernelsAndFallbackKnownSingularValues) {
  std::mt19937_64 rng(rangeguard_test::seed() + 40);
  std::uniform_real_distribution<double> sv(0.05, 3.0);
  const std::vector<std::pair<int, int>> shapes = {{9, 7}, {6, 5}, {6, 7}, {6, 6}, {7, 7},  // fixed-size kernels
                                                   {8, 7}, {5, 9}, {12, 9}, {7, 3}, {3, 3}};  // run-time-sized
  const int cases = rangeguard_test::count(40);
  for (const auto& [m, n] : shapes) {
    for (int c = 0; c < cases; ++c) {
      const int p = std::min(m, n);
      const int rank = c % 3 == 0 ? std::max(1, p - 1 - c % 2) : p;  // every third J rank-deficient
      VectorXd s = VectorXd::Zero(p);
      for (int i = 0; i < rank; ++i) s(i) = sv(rng);
      const MatrixXd J0 = with_singular_values(rng, m, n, s), J1 = with_singular_values(rng, m, n, s);
      RangeBasis warm(m, n, svd_settings()), cold(m, n, svd_settings(RankSettings{1e-8, 1e-12, false}));
      std::vector<double> sorted(s.data(), s.data() + p);
      std::sort(sorted.rbegin(), sorted.rend());
      for (int k = 0; k < 8; ++k) {  // J(θ) = cos θ J0 + sin θ J1: a smooth path, warm starts
        const double th = 0.01 * k;
        const MatrixXd J = std::cos(th) * J0 + std::sin(th) * J1;
        SCOPED_TRACE(std::to_string(m) + " x " + std::to_string(n) + " case " + std::to_string(c) + " step " +
                     std::to_string(k));
        for (RangeBasis* rb : {&warm, &cold}) {
          ASSERT_EQ(rb->compute(J), Status::Solved);
          const int expected = Eigen::FullPivLU<MatrixXd>(J).setThreshold(1e-10).rank();
          check_basis(*rb, J, expected, 1e-10);
          if (k == 0)
            for (int i = 0; i < p; ++i) EXPECT_NEAR(rb->singular_values()(i), sorted[i], 1e-12 * sorted[0]);
        }
        EXPECT_LE((warm.singular_values() - cold.singular_values()).norm(), 1e-12 * warm.sigma_max());
      }
    }
  }
}

TEST(RangeBasis, UnderactuatedKnownSingularValues) {
  // m > n: task dimension larger than joints, rank n, left nullspace of dimension m - n.
  std::mt19937_64 rng(rangeguard_test::seed() + 1);
  std::uniform_int_distribution<int> dim(1, 6);
  std::uniform_real_distribution<double> sv(0.05, 3.0);
  const int cases = rangeguard_test::count(200);
  for (int c = 0; c < cases; ++c) {
    const int n = dim(rng), m = n + dim(rng);
    VectorXd s(n);
    for (int i = 0; i < n; ++i) s(i) = sv(rng);
    const MatrixXd J = with_singular_values(rng, m, n, s);
    RangeBasis rb(m, n, svd_settings());
    ASSERT_EQ(rb.compute(J), Status::Solved);
    SCOPED_TRACE("case " + std::to_string(c));
    check_basis(rb, J, n, 1e-10);
    std::vector<double> sorted(s.data(), s.data() + n);
    std::sort(sorted.begin(), sorted.end());
    EXPECT_NEAR(rb.sigma_min(), sorted.front(), 1e-12);
    EXPECT_NEAR(rb.sigma_max(), sorted.back(), 1e-12);
    EXPECT_NEAR(rb.cond(), sorted.back() / sorted.front(), 1e-9 * sorted.back() / sorted.front());
    // pinv of a full-column-rank J: (JᵀJ)⁻¹Jᵀ.
    const MatrixXd Pref = (J.transpose() * J).ldlt().solve(J.transpose());
    EXPECT_LE((rb.pinv() - Pref).norm(), 1e-9);
    // Nᵀu = 0 iff u ∈ range(J): J q has zero left-nullspace component, a random u generally not.
    const VectorXd q = random_matrix(rng, n, 1);
    EXPECT_LE((rb.nullspace().transpose() * (J * q)).norm(), 1e-12 * std::max(1.0, (J * q).norm()));
  }
}

TEST(RangeBasis, PaperExample1) {
  // J = (−1, 1)ᵀ: J+ = ½ (−1, 1), N ∝ (1, 1)/√2 (paper eq. 15).
  MatrixXd J(2, 1);
  J << -1.0, 1.0;
  RangeBasis rb(2, 1, svd_settings());
  ASSERT_EQ(rb.compute(J), Status::Solved);
  check_basis(rb, J, 1, 1e-14);
  EXPECT_NEAR(rb.pinv()(0, 0), -0.5, 1e-15);
  EXPECT_NEAR(rb.pinv()(0, 1), 0.5, 1e-15);
  EXPECT_NEAR(std::abs(rb.nullspace()(0, 0)), std::sqrt(0.5), 1e-15);
  EXPECT_NEAR(rb.nullspace()(0, 0), rb.nullspace()(1, 0), 1e-15);
  EXPECT_NEAR(rb.sigma_min(), std::sqrt(2.0), 1e-15);
  EXPECT_NEAR(rb.cond(), 1.0, 1e-15);
}

TEST(RangeBasis, RankDeficientRepeatedColumns) {
  // Exactly repeated columns: rank = number of distinct (generic) columns, even when n ≥ m.
  std::mt19937_64 rng(rangeguard_test::seed() + 2);
  std::uniform_int_distribution<int> dim(1, 5);
  const int cases = rangeguard_test::count(200);
  for (int c = 0; c < cases; ++c) {
    const int k = dim(rng);           // distinct columns
    const int m = k + dim(rng);       // m > k so the rank is k and N is nontrivial
    const int n = k + dim(rng) - 1;   // n ≥ k, some columns repeated
    const MatrixXd base = random_matrix(rng, m, k);
    MatrixXd J(m, n);
    std::uniform_int_distribution<int> pick(0, k - 1);
    for (int j = 0; j < n; ++j) J.col(j) = j < k ? base.col(j) : base.col(pick(rng));
    // Shuffle the columns so the repeated ones are not all at the end.
    std::vector<int> perm(n);
    for (int j = 0; j < n; ++j) perm[j] = j;
    std::shuffle(perm.begin(), perm.end(), rng);
    MatrixXd Js(m, n);
    for (int j = 0; j < n; ++j) Js.col(j) = J.col(perm[j]);
    RangeBasis rb(m, n, svd_settings());
    ASSERT_EQ(rb.compute(Js), Status::Solved);
    SCOPED_TRACE("case " + std::to_string(c) + " m=" + std::to_string(m) + " n=" + std::to_string(n) +
                 " k=" + std::to_string(k));
    check_basis(rb, Js, k, 1e-10);
    int qr_rank = -1;
    const MatrixXd Pref = qr_pinv(Js, 1e-10, &qr_rank);
    ASSERT_EQ(qr_rank, k);
    EXPECT_LE((rb.pinv() - Pref).norm(), 1e-8 * std::max(1.0, Pref.norm()));
    if (std::min(m, n) > k) {
      EXPECT_LE(rb.sigma_min(), 1e-12);
      // cond is σ_max / σ_min of all min(m, n) values: huge or infinite for a rank-deficient J.
      EXPECT_GT(rb.cond(), 1e10);
    }
  }
}

TEST(RangeBasis, ZeroJacobian) {
  for (auto [m, n] : {std::pair{3, 2}, std::pair{2, 3}, std::pair{4, 4}, std::pair{1, 1}}) {
    RangeBasis rb(m, n, svd_settings());
    const MatrixXd J = MatrixXd::Zero(m, n);
    ASSERT_EQ(rb.compute(J), Status::Solved);
    check_basis(rb, J, 0, 1e-14);
    EXPECT_EQ(rb.pinv().norm(), 0.0);
    EXPECT_EQ(rb.sigma_min(), 0.0);
    EXPECT_EQ(rb.sigma_max(), 0.0);
    EXPECT_TRUE(std::isinf(rb.cond()));
    EXPECT_EQ(rb.nullspace().cols(), m);
  }
}

TEST(RangeBasis, RankThresholdRelativeAndAbsolute) {
  // σ_i counts iff σ_i > max(absolute_tolerance, relative_tolerance * σ_max).
  std::mt19937_64 rng(rangeguard_test::seed() + 3);
  const int m = 5, n = 3;
  RankSettings rs = svd_settings();
  rs.relative_tolerance = 1e-6;
  rs.absolute_tolerance = 1e-9;
  RangeBasis rb(m, n, rs);
  EXPECT_EQ(rb.settings().relative_tolerance, 1e-6);
  EXPECT_EQ(rb.settings().absolute_tolerance, 1e-9);
  auto rank_of = [&](double s0, double s1, double s2) {
    VectorXd s(3);
    s << s0, s1, s2;
    const MatrixXd J = with_singular_values(rng, m, n, s);
    EXPECT_EQ(rb.compute(J), Status::Solved);
    return rb.rank();
  };
  // Relative threshold dominant: σ_max = 10 -> threshold 1e-5.
  EXPECT_EQ(rank_of(10.0, 1.0, 1.01e-5), 3);
  EXPECT_EQ(rank_of(10.0, 1.0, 0.99e-5), 2);
  EXPECT_EQ(rank_of(10.0, 0.99e-5, 0.5e-5), 1);
  // Absolute threshold dominant: σ_max = 1e-4 -> relative gives 1e-10 < absolute 1e-9.
  EXPECT_EQ(rank_of(1e-4, 1.01e-9, 1e-10), 2);
  EXPECT_EQ(rank_of(1e-4, 0.99e-9, 1e-10), 1);
  EXPECT_EQ(rank_of(0.99e-9, 0.5e-9, 0.1e-9), 0);  // everything below the absolute threshold
  EXPECT_EQ(rb.nullspace().cols(), m);
  EXPECT_EQ(rb.pinv().norm(), 0.0);
  // The pseudoinverse uses only the kept singular values.
  rank_of(10.0, 1.0, 0.99e-5);
  ASSERT_EQ(rb.rank(), 2);
  EXPECT_LE(rb.pinv().norm(), std::sqrt(1.0 / 100.0 + 1.0) + 1e-9);

  // Default settings are the documented ones.
  RankSettings def;
  EXPECT_EQ(def.relative_tolerance, 1e-8);
  EXPECT_EQ(def.absolute_tolerance, 1e-12);
  EXPECT_EQ(def.decomposition, Decomposition::Qr);
  RangeBasis rd(m, n);  // both rank-deficient: the default's QR does not certify them, so the SVD decides
  VectorXd s(3);
  s << 2.0, 2.0 * 1.5e-8, 2.0 * 0.5e-8;
  ASSERT_EQ(rd.compute(with_singular_values(rng, m, n, s)), Status::Solved);
  EXPECT_EQ(rd.rank(), 2);
  s << 1e-11, 2e-12, 0.5e-12;
  ASSERT_EQ(rd.compute(with_singular_values(rng, m, n, s)), Status::Solved);
  EXPECT_EQ(rd.rank(), 2);
}

TEST(RangeBasis, ReuseAcrossRankChanges) {
  // One object, alternating full-rank and rank-deficient J: nothing stale from the previous call.
  std::mt19937_64 rng(rangeguard_test::seed() + 4);
  const int m = 6, n = 4;
  RangeBasis rb(m, n, svd_settings());
  for (int c = 0; c < rangeguard_test::count(50); ++c) {
    MatrixXd J = random_matrix(rng, m, n);
    const int kind = c % 3;
    int expected = n;
    if (kind == 1) {
      J.col(3) = J.col(0);
      J.col(2) = J.col(1);
      expected = 2;
    } else if (kind == 2) {
      J.setZero();
      expected = 0;
    }
    ASSERT_EQ(rb.compute(J), Status::Solved);
    check_basis(rb, J, expected, 1e-10);
  }
}

TEST(RangeBasis, LongSmoothSequenceMatchesFreshDecomposition) {
  // A control loop calls compute() thousands of times on slowly varying Jacobians, passing
  // through rank changes (a column that becomes a copy of another, then separates again).
  // Results must not depend on the call history: compare with a fresh object at every step.
  // Both decompositions: with Decomposition::Qr the calls alternate between the QR path (full rank)
  // and the SVD (the rank-deficient phase), whose warm start is then an older factor.
  std::mt19937_64 rng(rangeguard_test::seed() + 7);
  const int m = 9, n = 7;
  const MatrixXd J0 = random_matrix(rng, m, n), J1 = random_matrix(rng, m, n);
  for (Decomposition d : {Decomposition::Svd, Decomposition::Qr}) {
    RankSettings settings;
    settings.decomposition = d;
    RangeBasis rb(m, n, settings);
    const int steps = rangeguard_test::count(600);
    for (int k = 0; k < steps; ++k) {
      const double t = 0.01 * k;
      MatrixXd J = std::cos(t) * J0 + std::sin(t) * J1;
      const int phase = (k / 100) % 3;
      int expected = n;
      if (phase == 1) {
        J.col(6) = J.col(2);  // rank drops to 6 for 100 steps
        expected = n - 1;
      }
      ASSERT_EQ(rb.compute(J), Status::Solved);
      RangeBasis fresh(m, n, svd_settings());
      ASSERT_EQ(fresh.compute(J), Status::Solved);
      SCOPED_TRACE("step " + std::to_string(k));
      check_basis(rb, J, expected, 1e-10);
      ASSERT_EQ(rb.rank(), fresh.rank());
      EXPECT_LE((rb.pinv() - fresh.pinv()).norm(), 1e-9 * std::max(1.0, fresh.pinv().norm()));
      EXPECT_LE((rb.singular_values() - fresh.singular_values()).norm(), 1e-12 * fresh.sigma_max());
      const MatrixXd P = rb.range() * rb.range().transpose();
      const MatrixXd Pf = fresh.range() * fresh.range().transpose();
      EXPECT_LE((P - Pf).norm(), 1e-9);
      if (d == Decomposition::Qr) EXPECT_EQ(rb.used_qr(), expected == n);
      if (::testing::Test::HasFailure()) return;
    }
  }
}

TEST(RangeBasis, InvalidInput) {
  const int m = 4, n = 3;
  std::mt19937_64 rng(rangeguard_test::seed() + 5);
  RangeBasis rb(m, n, svd_settings());
  const MatrixXd good = random_matrix(rng, m, n);
  ASSERT_EQ(rb.compute(good), Status::Solved);
  ASSERT_EQ(rb.rank(), 3);

  auto expect_invalid = [&](const MatrixXd& J, const char* what) {
    ASSERT_EQ(rb.compute(good), Status::Solved);
    EXPECT_EQ(rb.compute(J), Status::InvalidInput) << what;
    EXPECT_EQ(rb.rank(), 0) << what;
    EXPECT_EQ(rb.range().cols(), 0) << what;
    EXPECT_EQ(rb.pinv().rows(), n) << what;
    EXPECT_EQ(rb.pinv().cols(), m) << what;
    EXPECT_EQ(rb.pinv().norm(), 0.0) << what;
    EXPECT_EQ(rb.range_to_joint().cols(), 0) << what;
  };
  MatrixXd J = good;
  J(1, 2) = std::numeric_limits<double>::quiet_NaN();
  expect_invalid(J, "NaN");
  J = good;
  J(0, 0) = std::numeric_limits<double>::infinity();
  expect_invalid(J, "+Inf");
  J = good;
  J(3, 1) = -std::numeric_limits<double>::infinity();
  expect_invalid(J, "-Inf");
  expect_invalid(random_matrix(rng, m + 1, n), "too many rows");
  expect_invalid(random_matrix(rng, m, n - 1), "too few columns");
  expect_invalid(random_matrix(rng, n, m), "transposed");
  expect_invalid(MatrixXd(0, 0), "empty");
  // Recovers on the next valid call.
  ASSERT_EQ(rb.compute(good), Status::Solved);
  check_basis(rb, good, 3, 1e-10);
}

TEST(RangeBasis, NumericalErrorLeavesNoStaleBasis) {
  // σ_max beyond the double range: NumericalError, and nothing of the previous call survives (J† was
  // cached from it before; for m > n the complement is formed lazily from the last completed U).
  for (auto [m, n] : {std::pair{4, 3}, std::pair{3, 4}}) {
    std::mt19937_64 rng(rangeguard_test::seed() + 11);
    RangeBasis rb(m, n, svd_settings());
    const MatrixXd good = random_matrix(rng, m, n);
    ASSERT_EQ(rb.compute(good), Status::Solved);
    ASSERT_GT(rb.pinv().norm(), 0.0);  // J† formed (and cached) for the good J
    const MatrixXd huge = MatrixXd::Constant(m, n, 0.9 * std::numeric_limits<double>::max());
    ASSERT_EQ(rb.compute(huge), Status::NumericalError) << m << " x " << n;
    EXPECT_EQ(rb.rank(), 0);
    EXPECT_EQ(rb.range().cols(), 0);
    EXPECT_EQ(rb.range_to_joint().cols(), 0);
    EXPECT_EQ(rb.pinv().norm(), 0.0);
    EXPECT_EQ((rb.U() - MatrixXd::Identity(m, m)).norm(), 0.0);
    EXPECT_EQ(rb.nullspace().cols(), m);
    ASSERT_EQ(rb.compute(good), Status::Solved);
    check_basis(rb, good, std::min(m, n), 1e-10);
  }
}

TEST(RangeBasis, ConstructorAndSettingsErrors) {
  EXPECT_THROW(RangeBasis(0, 3), std::invalid_argument);
  EXPECT_THROW(RangeBasis(3, 0), std::invalid_argument);
  EXPECT_THROW(RangeBasis(-1, 2), std::invalid_argument);
  RankSettings bad;
  bad.relative_tolerance = -1e-3;
  EXPECT_THROW(bad.validate(), std::invalid_argument);
  EXPECT_THROW(RangeBasis(3, 2, bad), std::invalid_argument);
  bad = RankSettings{};
  bad.relative_tolerance = std::numeric_limits<double>::quiet_NaN();
  EXPECT_THROW(RangeBasis(3, 2, bad), std::invalid_argument);
  bad = RankSettings{};
  bad.relative_tolerance = 1.0;
  EXPECT_THROW(RangeBasis(3, 2, bad), std::invalid_argument);
  bad = RankSettings{};
  bad.absolute_tolerance = -1.0;
  EXPECT_THROW(RangeBasis(3, 2, bad), std::invalid_argument);
  bad = RankSettings{};
  bad.absolute_tolerance = std::numeric_limits<double>::infinity();
  EXPECT_THROW(RangeBasis(3, 2, bad), std::invalid_argument);
  try {
    bad = RankSettings{};
    bad.relative_tolerance = -2.0;
    bad.validate();
    FAIL() << "expected std::invalid_argument";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("relative_tolerance"), std::string::npos) << e.what();
  }
  EXPECT_NO_THROW(RankSettings{}.validate());
  bad = RankSettings{};
  bad.decomposition = static_cast<Decomposition>(7);
  EXPECT_THROW(RangeBasis(3, 2, bad), std::invalid_argument);
  for (double floor : {-1.0, std::numeric_limits<double>::quiet_NaN(), -std::numeric_limits<double>::infinity()}) {
    bad = RankSettings{};
    bad.qr_sigma_floor = floor;
    EXPECT_THROW(RangeBasis(3, 2, bad), std::invalid_argument) << floor;
  }
  // qr_sigma_floor = +∞ is allowed and means the SVD at every call.
  RankSettings never;
  never.decomposition = Decomposition::Qr;
  never.qr_sigma_floor = std::numeric_limits<double>::infinity();
  RangeBasis b(3, 2, never);
  ASSERT_EQ(b.compute((MatrixXd(3, 2) << 1, 0, 0, 1, 1, 1).finished()), Status::Solved);
  EXPECT_FALSE(b.used_qr());
  EXPECT_GT(b.sweeps(), 0);
  EXPECT_EQ(b.rank(), 2);
  EXPECT_EQ(rangeguard::decomposition_from_string("svd"), Decomposition::Svd);
  EXPECT_EQ(rangeguard::decomposition_from_string("qr"), Decomposition::Qr);
  EXPECT_STREQ(rangeguard::to_string(Decomposition::Qr), "qr");
  try {
    (void)rangeguard::decomposition_from_string("QR");
    FAIL() << "expected std::invalid_argument";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("'svd', 'qr'"), std::string::npos) << e.what();
  }
}

TEST(RangeBasis, LazyComplementIsRightWheneverItIsRead) {
  // Tall J: the complement columns of U are formed on first use after compute(), starting from the
  // last completed basis. Reading them only now and then (here every 1st, 3rd or 7th call, through
  // a rank change) must give the same subspace null(Jᵀ) as reading them at every call, and the
  // range, J† and σ must not depend on whether they were read at all.
  std::mt19937_64 rng(rangeguard_test::seed() + 9);
  const int m = 9, n = 7;
  const MatrixXd J0 = random_matrix(rng, m, n), J1 = random_matrix(rng, m, n);
  for (int every : {1, 3, 7}) {
    RangeBasis lazy(m, n, svd_settings()), eager(m, n, svd_settings());
    for (int k = 0; k < rangeguard_test::count(300); ++k) {
      MatrixXd J = std::cos(0.01 * k) * J0 + std::sin(0.01 * k) * J1;
      if ((k / 50) % 2 == 1) J.col(6) = J.col(2);  // rank 6 for 50 calls
      ASSERT_EQ(lazy.compute(J), Status::Solved);
      ASSERT_EQ(eager.compute(J), Status::Solved);
      const MatrixXd Ne = eager.nullspace();
      ASSERT_EQ(lazy.rank(), eager.rank());
      EXPECT_EQ((lazy.range() - eager.range()).cwiseAbs().maxCoeff(), 0.0);
      EXPECT_EQ((lazy.range_to_joint() - eager.range_to_joint()).cwiseAbs().maxCoeff(), 0.0);
      EXPECT_EQ((lazy.singular_values() - eager.singular_values()).cwiseAbs().maxCoeff(), 0.0);
      if (k % every != 0) continue;
      SCOPED_TRACE("every " + std::to_string(every) + ", call " + std::to_string(k));
      check_basis(lazy, J, eager.rank(), 1e-10);
      const MatrixXd Nl = lazy.nullspace();
      EXPECT_LE((Nl * Nl.transpose() - Ne * Ne.transpose()).norm(), 1e-10);
      if (every == 1) EXPECT_EQ((Nl - Ne).cwiseAbs().maxCoeff(), 0.0);  // read every call: the same columns
      if (::testing::Test::HasFailure()) return;
    }
  }
}

TEST(RangeBasis, ComputeDoesNotAllocate) {
  std::mt19937_64 rng(rangeguard_test::seed() + 6);
  for (Decomposition d : {Decomposition::Svd, Decomposition::Qr})
  for (auto [m, n] : {std::pair{6, 5}, std::pair{9, 7}, std::pair{6, 7}, std::pair{6, 6}, std::pair{2, 1},
                      std::pair{1, 3}, std::pair{20, 12}}) {
    RankSettings settings;
    settings.decomposition = d;
    RangeBasis rb(m, n, settings);
    std::vector<MatrixXd> Js;
    Js.push_back(random_matrix(rng, m, n));
    MatrixXd D = random_matrix(rng, m, n);
    D.col(n - 1) = D.col(0);
    Js.push_back(D);
    Js.push_back(MatrixXd::Zero(m, n));
    MatrixXd bad = Js[0];
    bad(0, 0) = std::numeric_limits<double>::quiet_NaN();
    Js.push_back(bad);
    // A J that is a block of a larger matrix (Ref with an outer stride, no copy expected).
    MatrixXd big = random_matrix(rng, m + 2, n + 1);
    long allocations = 0;
    {
      rangeguard_test::AllocationCounter counter;
      for (const MatrixXd& J : Js) {
        rb.compute(J);
        (void)rb.singular_values();  // formed on first use after the QR path
      }
      rb.compute(big.block(1, 1, m, n));
      (void)rb.nullspace();  // forms U's complement (m > n) on first use: no allocation either
      (void)rb.pinv();
      (void)rb.sigma_min();  // the singular values after the QR path
      allocations = counter.count();
    }
    EXPECT_EQ(allocations, 0) << m << " x " << n << " " << rangeguard::to_string(d);
    EXPECT_EQ(rb.rank(), std::min(m, n));
    EXPECT_EQ(rb.used_qr(), d == Decomposition::Qr);
  }
}

// Decomposition::Qr on every fixed-size shape of the QR kernel (9 x 7, 6 x 5, 6 x 7, 6 x 6, 7 x 7) and
// run-time-sized ones, cold and along a smooth path: the QR path is taken for well-conditioned J, every
// property of check_basis holds, J† and range(J) equal the SVD's, the bounds bracket the known
// singular values, and singular_values() (formed on demand) equals them.
TEST(RangeBasis, QrPathMatchesSvdAndBoundsBracketKnownSingularValues) {
  std::mt19937_64 rng(rangeguard_test::seed() + 41);
  std::uniform_real_distribution<double> sv(0.05, 3.0);
  const std::vector<std::pair<int, int>> shapes = {{9, 7}, {6, 5}, {6, 7}, {6, 6}, {7, 7}, {12, 7},
                                                   {5, 3}, {3, 5}, {1, 1}, {1, 4}, {4, 1}, {2, 2}};
  // absolute_tolerance = 0: the tiny cases keep their full rank.
  RankSettings qs, ss = svd_settings();
  qs.decomposition = Decomposition::Qr;
  qs.absolute_tolerance = ss.absolute_tolerance = 0.0;
  const int cases = rangeguard_test::count(30);
  for (const auto& [m, n] : shapes) {
    for (int c = 0; c < cases; ++c) {
      const int p = std::min(m, n);
      VectorXd s(p);
      for (int i = 0; i < p; ++i) s(i) = sv(rng);
      // Every fifth case far from 1 in magnitude: the power-of-two input scaling of compute().
      const double mag = c % 5 == 1 ? 1e70 : c % 5 == 3 ? 1e-65 : 1.0;
      const MatrixXd J0 = mag * with_singular_values(rng, m, n, s), J1 = mag * with_singular_values(rng, m, n, s);
      RangeBasis qr(m, n, qs), svd(m, n, ss);
      for (int k = 0; k < 6; ++k) {
        const double th = 0.01 * k;
        const MatrixXd J = std::cos(th) * J0 + std::sin(th) * J1;
        SCOPED_TRACE(std::to_string(m) + " x " + std::to_string(n) + " case " + std::to_string(c) + " step " +
                     std::to_string(k));
        ASSERT_EQ(qr.compute(J), Status::Solved);
        ASSERT_EQ(svd.compute(J), Status::Solved);
        // Lower bound first: reading singular_values() must not change it.
        const double lower = qr.sigma_min_lower_bound(), upper = qr.sigma_max_upper_bound();
        const double smin = svd.sigma_min(), smax = svd.sigma_max();
        const double e = 1e-12;
        EXPECT_TRUE(qr.used_qr());
        EXPECT_EQ(qr.sweeps(), 0);
        EXPECT_LE(lower, smin * (1 + e));
        EXPECT_LE(smin, std::sqrt(double(p)) * lower * (1 + e));
        EXPECT_LE(smax, upper * (1 + e));
        EXPECT_LE(upper, std::sqrt(double(p)) * smax * (1 + e));
        EXPECT_FALSE(svd.used_qr());
        EXPECT_EQ(svd.sigma_min_lower_bound(), smin);
        EXPECT_EQ(svd.sigma_max_upper_bound(), smax);
        check_basis(qr, J, p, 1e-10);
        if (::testing::Test::HasFailure()) return;
        ASSERT_EQ(qr.singular_values().size(), p);
        EXPECT_LE((qr.singular_values() - svd.singular_values()).norm(), 1e-12 * smax);
        EXPECT_NEAR(qr.cond(), svd.cond(), 1e-10 * svd.cond());
        EXPECT_LE((qr.pinv() - svd.pinv()).norm(), 1e-10 * svd.pinv().norm());
        const MatrixXd P = qr.range() * qr.range().transpose(), Ps = svd.range() * svd.range().transpose();
        EXPECT_LE((P - Ps).norm(), 1e-10);
        EXPECT_LE((qr.range_to_joint() * qr.range().transpose() - svd.pinv()).norm(), 1e-10 * svd.pinv().norm());
      }
    }
  }
}

// On the QR path range() is the reflectors' Q₁ (orthonormal to rounding, whatever κ), formed on first
// use where ‖J‖_F ‖R⁻¹‖_F ≤ 1e3 (the filter then works with J R⁻¹, to about κ(J) ε) and by compute()
// above that: orthonormal to 1e-13 and the SVD's range, also at κ(J) = 1e6, where J R⁻¹ would be off
// by about 1e-10.
TEST(RangeBasis, QrPathBasisIsOrthonormalAtEveryCertifiedCondition) {
  std::mt19937_64 rng(rangeguard_test::seed() + 43);
  RankSettings qs;
  qs.decomposition = Decomposition::Qr;
  for (const auto& [m, n] : std::vector<std::pair<int, int>>{{9, 7}, {6, 5}, {7, 7}, {12, 7}}) {
    for (const double kappa : {1.0, 30.0, 1e3, 1e4, 1e6}) {
      VectorXd s(n);
      for (int i = 0; i < n; ++i) s(i) = std::pow(kappa, -double(i) / std::max(1, n - 1));
      const MatrixXd J = with_singular_values(rng, m, n, s);
      RangeBasis qr(m, n, qs), svd(m, n, svd_settings());
      ASSERT_EQ(qr.compute(J), Status::Solved);
      ASSERT_EQ(svd.compute(J), Status::Solved);
      SCOPED_TRACE(std::to_string(m) + " x " + std::to_string(n) + ", kappa " + std::to_string(kappa));
      ASSERT_TRUE(qr.used_qr());
      const MatrixXd Ur = qr.range();
      EXPECT_LE((Ur.transpose() * Ur - MatrixXd::Identity(n, n)).norm(), 1e-13);
      EXPECT_LE((qr.U().transpose() * qr.U() - MatrixXd::Identity(m, m)).norm(), 1e-13);
      EXPECT_LE((Ur * Ur.transpose() - svd.range() * svd.range().transpose()).norm(), 1e-13 * std::max(1.0, kappa / 1e3));
      EXPECT_LE((J * qr.range_to_joint() - Ur).norm(), 1e-15 * kappa * std::sqrt(double(m * n)));
      EXPECT_TRUE(qr.range_to_joint_upper_triangular());
      EXPECT_FALSE(svd.range_to_joint_upper_triangular());
    }
  }
  RangeBasis wide(5, 7, qs);
  ASSERT_EQ(wide.compute(with_singular_values(rng, 5, 7, VectorXd::LinSpaced(5, 1.0, 0.5))), Status::Solved);
  EXPECT_TRUE(wide.used_qr());
  EXPECT_FALSE(wide.range_to_joint_upper_triangular());  // J†, not R⁻¹
}

// Where the QR cannot certify full rank, Decomposition::Qr runs the SVD: rank-deficient J, σ_min
// below the threshold, and σ_min above it but too close for the bound (1/‖R⁻¹‖_F ≥ σ_min/√p) to
// show it. Rank, singular values and J† are then the SVD's, as with Decomposition::Svd.
TEST(RangeBasis, QrFallsBackToTheSvdWhereFullRankIsNotCertified) {
  std::mt19937_64 rng(rangeguard_test::seed() + 42);
  RankSettings qs;
  qs.decomposition = Decomposition::Qr;
  struct Case {
    int m, n;
    double smallest;  // σ_min / σ_max (σ_max = 2)
    bool qr;          // the QR path is expected
    int rank_drop;
  };
  const std::vector<Case> cases = {
      {9, 7, 0.0, false, 1},     // exactly rank-deficient
      {6, 7, 5e-9, false, 1},    // below relative_tolerance = 1e-8
      {6, 5, 1.5e-8, false, 0},  // above it, but 1/‖R⁻¹‖_F ≤ σ_min < 2 × threshold (≥ 1e-8 ‖J‖_F)
      {7, 7, 2e-8, false, 0},    // the same at 7 x 7: σ_min = 4e-8 < 2 × 1e-8 ‖J‖_F = 6e-8
      {9, 7, 1e-4, true, 0},     // well above: certified
  };
  for (const Case& cs : cases) {
    const int p = std::min(cs.m, cs.n);
    VectorXd s = VectorXd::Constant(p, 1.0);
    s(0) = 2.0;
    s(p - 1) = 2.0 * cs.smallest;
    const MatrixXd J = with_singular_values(rng, cs.m, cs.n, s);
    RangeBasis qr(cs.m, cs.n, qs), svd(cs.m, cs.n, svd_settings());
    SCOPED_TRACE(std::to_string(cs.m) + " x " + std::to_string(cs.n) + " sigma_min/sigma_max " +
                 std::to_string(cs.smallest));
    ASSERT_EQ(qr.compute(J), Status::Solved);
    ASSERT_EQ(svd.compute(J), Status::Solved);
    EXPECT_EQ(qr.used_qr(), cs.qr);
    EXPECT_EQ(qr.rank(), p - cs.rank_drop);
    EXPECT_EQ(qr.rank(), svd.rank());
    if (!cs.qr) {
      EXPECT_GT(qr.sweeps(), 0);
      EXPECT_EQ(qr.singular_values(), svd.singular_values());  // the same SVD, cold in both
      EXPECT_EQ(qr.pinv(), svd.pinv());
    }
    // (check_basis measures the dropped σ = 1e-8 of the second case as a residual: not there.)
    if (cs.smallest == 0.0 || cs.qr) check_basis(qr, J, p - cs.rank_drop, 1e-9);
  }
  // A zero column fails the QR at its pivot.
  MatrixXd Z = random_matrix(rng, 9, 7);
  Z.col(3).setZero();
  RangeBasis qr(9, 7, qs);
  ASSERT_EQ(qr.compute(Z), Status::Solved);
  EXPECT_FALSE(qr.used_qr());
  EXPECT_EQ(qr.rank(), 6);
}

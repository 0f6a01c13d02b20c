// Tests for rangeguard/se3.hpp: exp/log round trips (including θ = 0, 1e-10, 1e-6, π − 1e-9,
// π), closed forms against matrix exponentials and power series, Jacobians against central
// finite differences, inverse Jacobians, the log rate of eq. (42) along T0 exp(t𝒱), adjoint
// identities, and the no-allocation claim. Random cases: --count=N (default per test), --seed=S.
#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <unsupported/Eigen/MatrixFunctions>
#include <cmath>
#include <random>
#include <vector>

#include "rangeguard/se3.hpp"
#include "test_support.hpp"

namespace {

using Eigen::Matrix3d;
using Eigen::Matrix4d;
using Eigen::Vector3d;
using rangeguard::se3::Matrix6d;
using rangeguard::se3::Vector6d;
namespace se3 = rangeguard::se3;

constexpr double kPi = 3.14159265358979323846;
constexpr double kClosedTol = 1e-12;  // closed form vs closed form / series
constexpr double kFdTol = 1e-7;       // vs central finite differences
constexpr double kFdStep = 1e-5;

class Rng {
 public:
  explicit Rng(std::uint64_t salt) : gen_(rangeguard_test::seed() ^ (salt * 0x9E3779B97F4A7C15ull)) {}
  double normal() { return normal_(gen_); }
  double uniform(double lo, double hi) { return std::uniform_real_distribution<double>(lo, hi)(gen_); }
  Vector3d axis() {
    Vector3d v(normal(), normal(), normal());
    while (v.norm() < 1e-3) v = Vector3d(normal(), normal(), normal());
    return v.normalized();
  }
  Vector3d vec3(double scale) { return scale * Vector3d(normal(), normal(), normal()); }
  Matrix3d rotation() {
    Eigen::Quaterniond q(normal(), normal(), normal(), normal());
    q.normalize();
    return q.toRotationMatrix();
  }
  Vector6d twist(double theta, double rho_scale = 1.0) {
    Vector6d xi;
    xi.head<3>() = vec3(rho_scale);
    xi.tail<3>() = theta * axis();
    return xi;
  }

 private:
  std::mt19937_64 gen_;
  std::normal_distribution<double> normal_{0.0, 1.0};
};

// Angles every deterministic sweep covers: exact zero, tiny, around the series switch, generic,
// and up to / at π.
std::vector<double> special_angles() {
  const double s = se3::kTaylorAngle;
  return {0.0,  1e-14, 1e-10, 1e-8,        1e-6,         1e-4,     1e-2,          s * (1 - 1e-9),
          s,    s * (1 + 1e-9), 1.0,       2.0,          kPi - se3::kNearPiAngle, 3.0,  kPi - 1e-3,
          kPi - 1e-6, kPi - 1e-9, kPi - 1e-12, kPi};
}

// Angles for the Jacobians, which are defined beyond π (not at 2π for the inverses).
std::vector<double> jacobian_angles() {
  std::vector<double> a = special_angles();
  a.insert(a.end(), {kPi + 0.3, 4.5, 5.5});
  return a;
}

Matrix4d inverse_se3(const Matrix4d& T) {
  Matrix4d Ti = Matrix4d::Identity();
  Ti.topLeftCorner<3, 3>() = T.topLeftCorner<3, 3>().transpose();
  Ti.topRightCorner<3, 1>() = -T.topLeftCorner<3, 3>().transpose() * T.topRightCorner<3, 1>();
  return Ti;
}

Matrix4d hat6(const Vector6d& xi) {
  Matrix4d X = Matrix4d::Zero();
  X.topLeftCorner<3, 3>() = se3::hat(xi.tail<3>());
  X.topRightCorner<3, 1>() = xi.head<3>();
  return X;
}

// ad_ξ in (v, ω) ordering: [φ^ ρ^; 0 φ^].
Matrix6d ad(const Vector6d& xi) {
  Matrix6d A = Matrix6d::Zero();
  A.topLeftCorner<3, 3>() = se3::hat(xi.tail<3>());
  A.topRightCorner<3, 3>() = se3::hat(xi.head<3>());
  A.bottomRightCorner<3, 3>() = se3::hat(xi.tail<3>());
  return A;
}

// Σ_k X^k / (k+1)! — the left Jacobian for X = ad_ξ (or φ^ on SO(3)).
template <typename M>
M phi1_series(const M& X) {
  M term = M::Identity(), sum = M::Identity();
  for (int k = 1; k < 60; ++k) {
    term = term * X / double(k + 1);
    sum += term;
  }
  return sum;
}

Matrix4d random_pose(Rng& rng, double max_angle = kPi) {
  return se3::exp_se3(rng.twist(rng.uniform(0.0, max_angle), 1.0));
}

double max_abs(const Eigen::MatrixXd& M) { return M.cwiseAbs().maxCoeff(); }

// ------------------------------------------------------------------------------------------

TEST(Se3, HatVee) {
  Rng rng(1);
  for (int i = 0; i < rangeguard_test::count(200); ++i) {
    const Vector3d w = rng.vec3(2.0), v = rng.vec3(2.0);
    EXPECT_LE((se3::hat(w) * v - w.cross(v)).norm(), 1e-14);
    EXPECT_LE((se3::vee(se3::hat(w)) - w).norm(), 0.0);
    EXPECT_LE(max_abs(se3::hat(w) + se3::hat(w).transpose()), 0.0);
  }
}

TEST(Se3, ExpMatchesMatrixExponential) {
  Rng rng(2);
  std::vector<double> angles = special_angles();
  for (int i = 0; i < rangeguard_test::count(200); ++i) angles.push_back(rng.uniform(0.0, 6.0));
  for (double theta : angles) {
    const Vector6d xi = rng.twist(theta, 1.0);
    const Matrix3d R_ref = se3::hat(xi.tail<3>()).exp();
    EXPECT_LE(max_abs(se3::exp_so3(xi.tail<3>()) - R_ref), kClosedTol) << "theta=" << theta;
    const Matrix4d T_ref = hat6(xi).exp();
    EXPECT_LE(max_abs(se3::exp_se3(xi) - T_ref), kClosedTol) << "theta=" << theta;
    const Matrix3d R = se3::exp_so3(xi.tail<3>());
    EXPECT_LE(max_abs(R.transpose() * R - Matrix3d::Identity()), 1e-14);
    EXPECT_NEAR(R.determinant(), 1.0, 1e-14);
  }
}

TEST(Se3, So3RoundTripSpecialAngles) {
  Rng rng(3);
  for (int rep = 0; rep < rangeguard_test::count(50); ++rep) {
    for (double theta : special_angles()) {
      const Vector3d phi = theta * rng.axis();
      const Matrix3d R = se3::exp_so3(phi);
      const Vector3d back = se3::log_so3(R);
      EXPECT_LE(back.norm(), kPi + 1e-15);
      EXPECT_LE(max_abs(se3::exp_so3(back) - R), 1e-14) << "theta=" << theta;
      if (theta == kPi) {
        // Both ±π n are logarithms of the same R.
        EXPECT_LE(std::min((back - phi).norm(), (back + phi).norm()), 1e-12) << "theta=pi";
      } else {
        EXPECT_LE((back - phi).norm(), 1e-12) << "theta=" << theta;
        // Small angles are recovered to relative accuracy.
        if (theta > 0) {
          EXPECT_LE((back - phi).norm() / theta, 1e-12) << "theta=" << theta;
        }
      }
    }
  }
}

TEST(Se3, So3LogExactHalfTurnAndIdentity) {
  EXPECT_EQ(se3::log_so3(Matrix3d::Identity()), Vector3d::Zero());
  Rng rng(4);
  for (int i = 0; i < rangeguard_test::count(100); ++i) {
    const Vector3d n = rng.axis();
    const Matrix3d R = 2.0 * n * n.transpose() - Matrix3d::Identity();  // rotation by π about n
    const Vector3d phi = se3::log_so3(R);
    EXPECT_NEAR(phi.norm(), kPi, 1e-14);
    EXPECT_LE(std::min((phi - kPi * n).norm(), (phi + kPi * n).norm()), 1e-13);
    EXPECT_LE(max_abs(se3::exp_so3(phi) - R), 1e-14);
  }
  // Axis-aligned half turns (one nonzero diagonal entry of n nᵀ).
  for (int k = 0; k < 3; ++k) {
    const Vector3d n = Vector3d::Unit(k);
    const Matrix3d R = 2.0 * n * n.transpose() - Matrix3d::Identity();
    const Vector3d phi = se3::log_so3(R);
    EXPECT_LE(std::min((phi - kPi * n).norm(), (phi + kPi * n).norm()), 1e-15);
  }
}

TEST(Se3, So3RoundTripRandomRotations) {
  Rng rng(5);
  for (int i = 0; i < rangeguard_test::count(1000); ++i) {
    const Matrix3d R = rng.rotation();
    const Vector3d phi = se3::log_so3(R);
    EXPECT_LE(phi.norm(), kPi + 1e-15);
    EXPECT_LE(max_abs(se3::exp_so3(phi) - R), 1e-13);
  }
}

TEST(Se3, Se3RoundTrip) {
  Rng rng(6);
  std::vector<double> angles = special_angles();
  for (int i = 0; i < rangeguard_test::count(200); ++i) angles.push_back(rng.uniform(0.0, kPi));
  for (double theta : angles) {
    const Vector6d xi = rng.twist(theta, 2.0);
    const Matrix4d T = se3::exp_se3(xi);
    const Vector6d back = se3::log_se3(T);
    EXPECT_LE(max_abs(se3::exp_se3(back) - T), 1e-13) << "theta=" << theta;
    if (theta == kPi) {
      EXPECT_NEAR(back.tail<3>().norm(), kPi, 1e-14);
    } else {
      EXPECT_LE((back - xi).norm(), 1e-11) << "theta=" << theta;
    }
  }
  // Pure translation and identity.
  EXPECT_EQ(se3::log_se3(Matrix4d::Identity()), Vector6d::Zero());
  Matrix4d T = Matrix4d::Identity();
  T.topRightCorner<3, 1>() = Vector3d(0.3, -2.0, 5.0);
  EXPECT_LE((se3::log_se3(T).head<3>() - Vector3d(0.3, -2.0, 5.0)).norm(), 0.0);
  // Random poses (angle uniform on the group).
  for (int i = 0; i < rangeguard_test::count(500); ++i) {
    Matrix4d P = Matrix4d::Identity();
    P.topLeftCorner<3, 3>() = rng.rotation();
    P.topRightCorner<3, 1>() = rng.vec3(1.0);
    EXPECT_LE(max_abs(se3::exp_se3(se3::log_se3(P)) - P), 1e-13);
  }
}

// The series and the closed forms meet at kTaylorAngle without a visible jump.
TEST(Se3, SeriesSwitchIsContinuous) {
  Rng rng(7);
  for (int i = 0; i < rangeguard_test::count(50); ++i) {
    const Vector6d u = rng.twist(1.0, 1.0);
    const Vector6d lo = u * (se3::kTaylorAngle * (1 - 1e-13)), hi = u * (se3::kTaylorAngle * (1 + 1e-13));
    EXPECT_LE(max_abs(se3::left_jacobian_se3(lo) - se3::left_jacobian_se3(hi)), 1e-12);
    EXPECT_LE(max_abs(se3::left_jacobian_inverse_se3(lo) - se3::left_jacobian_inverse_se3(hi)), 1e-12);
    EXPECT_LE(max_abs(se3::exp_se3(lo) - se3::exp_se3(hi)), 1e-12);
  }
}

// Closed forms against the power series J_l(ξ) = Σ ad_ξ^k / (k+1)!.
TEST(Se3, JacobiansMatchPowerSeries) {
  Rng rng(8);
  std::vector<double> angles = special_angles();
  for (int i = 0; i < rangeguard_test::count(200); ++i) angles.push_back(rng.uniform(0.0, kPi));
  for (double theta : angles) {
    const Vector6d xi = rng.twist(theta, 1.0);
    const Vector3d phi = xi.tail<3>();
    EXPECT_LE(max_abs(se3::left_jacobian_so3(phi) - phi1_series<Matrix3d>(se3::hat(phi))), kClosedTol);
    EXPECT_LE(max_abs(se3::right_jacobian_so3(phi) - phi1_series<Matrix3d>(-se3::hat(phi))), kClosedTol);
    EXPECT_LE(max_abs(se3::left_jacobian_se3(xi) - phi1_series<Matrix6d>(ad(xi))), kClosedTol)
        << "theta=" << theta;
    EXPECT_LE(max_abs(se3::right_jacobian_se3(xi) - phi1_series<Matrix6d>(-ad(xi))), kClosedTol)
        << "theta=" << theta;
  }
}

TEST(Se3, InverseJacobians) {
  Rng rng(9);
  std::vector<double> angles = jacobian_angles();
  for (int i = 0; i < rangeguard_test::count(200); ++i) angles.push_back(rng.uniform(0.0, 5.5));
  for (double theta : angles) {
    const Vector6d xi = rng.twist(theta, 1.0);
    const Vector3d phi = xi.tail<3>();
    // The inverse norm grows like 1/|2π − θ|; scale the tolerance accordingly.
    const double tol = kClosedTol * std::max(1.0, 1.0 / std::abs(2 * kPi - theta));
    EXPECT_LE(max_abs(se3::left_jacobian_inverse_so3(phi) * se3::left_jacobian_so3(phi) - Matrix3d::Identity()), tol);
    EXPECT_LE(max_abs(se3::right_jacobian_inverse_so3(phi) * se3::right_jacobian_so3(phi) - Matrix3d::Identity()), tol);
    EXPECT_LE(max_abs(se3::left_jacobian_inverse_se3(xi) * se3::left_jacobian_se3(xi) - Matrix6d::Identity()), tol)
        << "theta=" << theta;
    EXPECT_LE(max_abs(se3::right_jacobian_inverse_se3(xi) * se3::right_jacobian_se3(xi) - Matrix6d::Identity()), tol)
        << "theta=" << theta;
    EXPECT_LE(max_abs(se3::left_jacobian_se3(xi) * se3::left_jacobian_inverse_se3(xi) - Matrix6d::Identity()), tol);
    // Relations between the conventions.
    EXPECT_LE(max_abs(se3::right_jacobian_so3(phi) - se3::left_jacobian_so3(phi).transpose()), kClosedTol);
    EXPECT_LE(max_abs(se3::left_jacobian_se3(xi) -
                      se3::adjoint(se3::exp_se3(xi)) * se3::right_jacobian_se3(xi)),
              kClosedTol);
    EXPECT_EQ(se3::dexp_inv(xi), se3::left_jacobian_inverse_se3(xi));
    EXPECT_EQ(se3::log_rate_from_body_twist(xi), se3::right_jacobian_inverse_se3(xi));
  }
  EXPECT_EQ(se3::left_jacobian_se3(Vector6d::Zero()), Matrix6d::Identity());
  EXPECT_EQ(se3::left_jacobian_inverse_se3(Vector6d::Zero()), Matrix6d::Identity());
}

// Left: exp(ξ + δ) ≈ exp(J_l δ) exp(ξ); right: exp(ξ + δ) ≈ exp(ξ) exp(J_r δ).
TEST(Se3, JacobiansMatchFiniteDifferences) {
  Rng rng(10);
  std::vector<double> angles = jacobian_angles();
  for (int i = 0; i < rangeguard_test::count(100); ++i) angles.push_back(rng.uniform(0.0, 5.5));
  for (double theta : angles) {
    const Vector6d xi = rng.twist(theta, 1.0);
    const Matrix4d T = se3::exp_se3(xi), Tinv = inverse_se3(T);
    Matrix6d Jl_fd, Jr_fd;
    for (int k = 0; k < 6; ++k) {
      const Vector6d d = kFdStep * Vector6d::Unit(k);
      const Matrix4d Tp = se3::exp_se3(xi + d), Tm = se3::exp_se3(xi - d);
      Jl_fd.col(k) = (se3::log_se3(Tp * Tinv) - se3::log_se3(Tm * Tinv)) / (2 * kFdStep);
      Jr_fd.col(k) = (se3::log_se3(Tinv * Tp) - se3::log_se3(Tinv * Tm)) / (2 * kFdStep);
    }
    EXPECT_LE(max_abs(se3::left_jacobian_se3(xi) - Jl_fd), kFdTol) << "theta=" << theta;
    EXPECT_LE(max_abs(se3::right_jacobian_se3(xi) - Jr_fd), kFdTol) << "theta=" << theta;

    const Vector3d phi = xi.tail<3>();
    const Matrix3d R = se3::exp_so3(phi);
    Matrix3d jl_fd, jr_fd;
    for (int k = 0; k < 3; ++k) {
      const Vector3d d = kFdStep * Vector3d::Unit(k);
      const Matrix3d Rp = se3::exp_so3(phi + d), Rm = se3::exp_so3(phi - d);
      jl_fd.col(k) = (se3::log_so3(Rp * R.transpose()) - se3::log_so3(Rm * R.transpose())) / (2 * kFdStep);
      jr_fd.col(k) = (se3::log_so3(R.transpose() * Rp) - se3::log_so3(R.transpose() * Rm)) / (2 * kFdStep);
    }
    EXPECT_LE(max_abs(se3::left_jacobian_so3(phi) - jl_fd), kFdTol) << "theta=" << theta;
    EXPECT_LE(max_abs(se3::right_jacobian_so3(phi) - jr_fd), kFdTol) << "theta=" << theta;
  }
}

// Eq. (42): for T(t) = T0 exp(t 𝒱), d/dt log T(t) = log_rate_from_body_twist(log T) 𝒱.
TEST(Se3, LogRateAlongTrajectory) {
  Rng rng(11);
  std::vector<double> angles = {0.0, 1e-10, 1e-6, 0.3, 1.0, 2.0, 3.0, kPi - 0.05};
  for (int i = 0; i < rangeguard_test::count(200); ++i) angles.push_back(rng.uniform(0.0, kPi - 0.05));
  for (double theta : angles) {
    const Matrix4d T0 = se3::exp_se3(rng.twist(theta, 1.0));
    Vector6d V;
    V << rng.vec3(1.0), rng.vec3(1.0);
    // Sample a few times along the trajectory, staying clear of the log's cut at θ = π.
    for (double t : {0.0, 0.01, 0.02}) {
      const Matrix4d T = T0 * se3::exp_se3(t * V);
      const Vector6d x = se3::log_se3(T);
      if (x.tail<3>().norm() > kPi - 0.02) continue;
      const Vector6d x_plus = se3::log_se3(T0 * se3::exp_se3((t + kFdStep) * V));
      const Vector6d x_minus = se3::log_se3(T0 * se3::exp_se3((t - kFdStep) * V));
      const Vector6d rate_fd = (x_plus - x_minus) / (2 * kFdStep);
      const Vector6d rate = se3::log_rate_from_body_twist(x) * V;
      EXPECT_LE((rate - rate_fd).norm(), kFdTol * std::max(1.0, rate.norm())) << "theta=" << theta << " t=" << t;
      // Same thing written as in the paper: dexp⁻¹_{−x} 𝒱.
      EXPECT_LE((se3::dexp_inv(-x) * V - rate).norm(), 0.0);
    }
  }
}

TEST(Se3, AdjointIdentities) {
  Rng rng(12);
  for (int i = 0; i < rangeguard_test::count(200); ++i) {
    const Matrix4d T1 = random_pose(rng), T2 = random_pose(rng);
    const Vector6d xi = rng.twist(rng.uniform(0.0, 2.0), 1.0);
    // T exp(ξ) T⁻¹ = exp(Ad_T ξ)
    EXPECT_LE(max_abs(T1 * se3::exp_se3(xi) * inverse_se3(T1) - se3::exp_se3(se3::adjoint(T1) * xi)), 1e-12);
    // T hat(ξ) T⁻¹ = hat(Ad_T ξ)
    EXPECT_LE(max_abs(T1 * hat6(xi) * inverse_se3(T1) - hat6(se3::adjoint(T1) * xi)), 1e-13);
    // Homomorphism and inverse.
    EXPECT_LE(max_abs(se3::adjoint(T1 * T2) - se3::adjoint(T1) * se3::adjoint(T2)), 1e-13);
    EXPECT_LE(max_abs(se3::adjoint(inverse_se3(T1)) * se3::adjoint(T1) - Matrix6d::Identity()), 1e-13);
    // Ad_{exp ξ} = exp(ad_ξ)
    EXPECT_LE(max_abs(se3::adjoint(se3::exp_se3(xi)) - ad(xi).exp()), 1e-11);
  }
  EXPECT_EQ(se3::adjoint(Matrix4d::Identity()), Matrix6d::Identity());
}

TEST(Se3, NoAllocation) {
  Rng rng(13);
  const Vector6d xi = rng.twist(1.3, 1.0);
  const Vector6d small = rng.twist(1e-7, 1.0);
  const Matrix4d T = se3::exp_se3(xi);
  Matrix6d acc = Matrix6d::Zero();
  Vector6d vacc = Vector6d::Zero();
  long allocations = 0;
  {
    rangeguard_test::AllocationCounter counter;
    for (const Vector6d& x : {xi, small}) {
      const Vector3d phi = x.tail<3>();
      const Matrix3d R = se3::exp_so3(phi);
      vacc.tail<3>() += se3::log_so3(R) + se3::vee(se3::hat(phi));
      acc.topLeftCorner<3, 3>() += se3::left_jacobian_so3(phi) + se3::left_jacobian_inverse_so3(phi) +
                                   se3::right_jacobian_so3(phi) + se3::right_jacobian_inverse_so3(phi);
      vacc += se3::log_se3(se3::exp_se3(x));
      acc += se3::left_jacobian_se3(x) + se3::left_jacobian_inverse_se3(x) + se3::right_jacobian_se3(x) +
             se3::right_jacobian_inverse_se3(x) + se3::dexp_inv(x) + se3::log_rate_from_body_twist(x) +
             se3::adjoint(T);
    }
    vacc.tail<3>() += se3::log_so3(2.0 * Vector3d::UnitX() * Vector3d::UnitX().transpose() - Matrix3d::Identity());
    allocations = counter.count();
  }
  EXPECT_EQ(allocations, 0);
  EXPECT_TRUE(acc.allFinite());
  // Positive control: the counter does see a dynamic Eigen allocation.
  long control = 0;
  double control_sum = 0.0;
  {
    rangeguard_test::AllocationCounter counter;
    Eigen::VectorXd dynamic = Eigen::VectorXd::Constant(64, 1.0);
    control_sum = dynamic.sum();
    control = counter.count();
  }
  EXPECT_GT(control, 0);
  EXPECT_EQ(control_sum, 64.0);
  EXPECT_TRUE(vacc.allFinite());
}

}  // namespace

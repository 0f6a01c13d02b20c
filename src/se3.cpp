#include "rangeguard/se3.hpp"

#include <Eigen/LU>
#include <cmath>

namespace rangeguard::se3 {
namespace {

using Eigen::Matrix3d;
using Eigen::Vector3d;

constexpr double kPi = 3.14159265358979323846;
constexpr int kTerms = 8;  // Taylor terms in θ²: through θ¹⁴

constexpr double factorial(int n) {
  double f = 1.0;
  for (int i = 2; i <= n; ++i) f *= i;
  return f;
}

// Horner evaluation of Σ_k c[k] t^k, t = θ².
double horner(const double (&c)[kTerms], double t) {
  double r = c[kTerms - 1];
  for (int k = kTerms - 2; k >= 0; --k) r = r * t + c[k];
  return r;
}

struct Series {
  double s[kTerms];   // sinθ/θ          = Σ (−1)^k θ^{2k} / (2k+1)!
  double a[kTerms];   // (1−cosθ)/θ²     = Σ (−1)^k θ^{2k} / (2k+2)!
  double b[kTerms];   // (θ−sinθ)/θ³     = Σ (−1)^k θ^{2k} / (2k+3)!
  double q2[kTerms];  // (θ²+2cosθ−2)/(2θ⁴)        = Σ (−1)^k θ^{2k} / (2k+4)!
  double q3[kTerms];  // (2θ−3sinθ+θcosθ)/(2θ⁵)    = Σ (−1)^k (k+1) θ^{2k} / (2k+5)!
  double c[kTerms];   // 1/θ² − (1+cosθ)/(2θsinθ)  = Σ_{n≥1} (−1)^{n+1} B_{2n} θ^{2n−2} / (2n)!
};

constexpr Series make_series() {
  Series S{};
  // Bernoulli numbers B_2 .. B_16.
  const double bern[kTerms] = {1.0 / 6.0,   -1.0 / 30.0,     1.0 / 42.0,  -1.0 / 30.0,
                               5.0 / 66.0,  -691.0 / 2730.0, 7.0 / 6.0,   -3617.0 / 510.0};
  for (int k = 0; k < kTerms; ++k) {
    const double sign = (k % 2 == 0) ? 1.0 : -1.0;
    S.s[k] = sign / factorial(2 * k + 1);
    S.a[k] = sign / factorial(2 * k + 2);
    S.b[k] = sign / factorial(2 * k + 3);
    S.q2[k] = sign / factorial(2 * k + 4);
    S.q3[k] = sign * (k + 1) / factorial(2 * k + 5);
    const int n = k + 1;
    S.c[k] = ((n % 2 == 1) ? 1.0 : -1.0) * bern[k] / factorial(2 * n);
  }
  return S;
}

constexpr Series kSeries = make_series();

// Coefficient functions of θ, Taylor below kTaylorAngle, closed form above.
struct Coefficients {
  double s, a, b;  // sinθ/θ, (1−cosθ)/θ², (θ−sinθ)/θ³
};

Coefficients so3_coefficients(double theta) {
  Coefficients k;
  if (theta < kTaylorAngle) {
    const double t = theta * theta;
    k.s = horner(kSeries.s, t);
    k.a = horner(kSeries.a, t);
    k.b = horner(kSeries.b, t);
  } else {
    const double sn = std::sin(theta), half = std::sin(0.5 * theta);
    k.s = sn / theta;
    k.a = 2.0 * half * half / (theta * theta);
    k.b = (theta - sn) / (theta * theta * theta);
  }
  return k;
}

// 1/θ² − (1+cosθ)/(2θ sinθ) = 1/θ² − cot(θ/2)/(2θ); singular at θ = 2π.
double inverse_coefficient(double theta) {
  if (theta < kTaylorAngle) return horner(kSeries.c, theta * theta);
  const double h = 0.5 * theta;
  return 1.0 / (theta * theta) - std::cos(h) / (2.0 * theta * std::sin(h));
}

// Barfoot's Q(ρ, φ), the upper-right block of the SE(3) left Jacobian.
Matrix3d q_block(const Vector3d& rho, const Vector3d& phi) {
  const double theta = phi.norm();
  double b, q2, q3;
  if (theta < kTaylorAngle) {
    const double t = theta * theta;
    b = horner(kSeries.b, t);
    q2 = horner(kSeries.q2, t);
    q3 = horner(kSeries.q3, t);
  } else {
    const double t = theta * theta;
    const double sn = std::sin(theta), cs = std::cos(theta), half = std::sin(0.5 * theta);
    b = (theta - sn) / (t * theta);
    q2 = (t - 4.0 * half * half) / (2.0 * t * t);
    q3 = (2.0 * theta - 3.0 * sn + theta * cs) / (2.0 * t * t * theta);
  }
  const Matrix3d P = hat(phi), Rh = hat(rho);
  const Matrix3d PR = P * Rh, RP = Rh * P, PP = P * P;
  const Matrix3d PRP = PR * P;
  return 0.5 * Rh + b * (PR + RP + PRP) + q2 * (PP * Rh + Rh * PP - 3.0 * PRP) +
         q3 * (PRP * P + P * PRP);
}

}  // namespace

Matrix3d hat(const Vector3d& w) noexcept {
  Matrix3d W;
  W << 0.0, -w.z(), w.y(),  //
      w.z(), 0.0, -w.x(),   //
      -w.y(), w.x(), 0.0;
  return W;
}

Vector3d vee(const Matrix3d& W) noexcept {
  return 0.5 * Vector3d(W(2, 1) - W(1, 2), W(0, 2) - W(2, 0), W(1, 0) - W(0, 1));
}

Matrix3d exp_so3(const Vector3d& phi) noexcept {
  const Coefficients k = so3_coefficients(phi.norm());
  const Matrix3d P = hat(phi);
  return Matrix3d::Identity() + k.s * P + k.a * (P * P);
}

bool is_rotation(const Matrix3d& R, double tolerance) noexcept {
  if (!R.allFinite()) return false;
  const double orth = (R.transpose() * R - Matrix3d::Identity()).cwiseAbs().maxCoeff();
  return orth <= tolerance && std::abs(R.determinant() - 1.0) <= tolerance;
}

bool is_rigid_transform(const Eigen::Matrix4d& T, double tolerance) noexcept {
  if (!T.allFinite() || !is_rotation(T.topLeftCorner<3, 3>(), tolerance)) return false;
  const Eigen::RowVector4d bottom(0.0, 0.0, 0.0, 1.0);
  return (T.row(3) - bottom).cwiseAbs().maxCoeff() <= tolerance;
}

Vector3d log_so3(const Matrix3d& R) noexcept {
  const Vector3d w = vee(R);  // sinθ · n
  const double cos_theta = 0.5 * (R.trace() - 1.0);
  const double theta = std::atan2(w.norm(), cos_theta);  // ∈ [0, π]
  if (theta <= kPi - kNearPiAngle) {
    return w / so3_coefficients(theta).s;
  }
  // Near π: (R + Rᵀ)/2 − cosθ I = (1 − cosθ) n nᵀ, with 1 − cosθ ≥ 1 − cos(π − kNearPiAngle).
  const Matrix3d B = (0.5 * (R + R.transpose()) - cos_theta * Matrix3d::Identity()) / (1.0 - cos_theta);
  int i = 0;
  if (B(1, 1) > B(i, i)) i = 1;
  if (B(2, 2) > B(i, i)) i = 2;
  Vector3d n = B.col(i) / std::sqrt(B(i, i));
  n.normalize();
  if (n.dot(w) < 0.0) n = -n;
  return theta * n;
}

Matrix3d left_jacobian_so3(const Vector3d& phi) noexcept {
  const Coefficients k = so3_coefficients(phi.norm());
  const Matrix3d P = hat(phi);
  return Matrix3d::Identity() + k.a * P + k.b * (P * P);
}

Matrix3d left_jacobian_inverse_so3(const Vector3d& phi) noexcept {
  const double c = inverse_coefficient(phi.norm());
  const Matrix3d P = hat(phi);
  return Matrix3d::Identity() - 0.5 * P + c * (P * P);
}

Matrix3d right_jacobian_so3(const Vector3d& phi) noexcept { return left_jacobian_so3(-phi); }

Matrix3d right_jacobian_inverse_so3(const Vector3d& phi) noexcept {
  return left_jacobian_inverse_so3(-phi);
}

Eigen::Matrix4d exp_se3(const Vector6d& xi) noexcept {
  const Vector3d rho = xi.head<3>(), phi = xi.tail<3>();
  const Coefficients k = so3_coefficients(phi.norm());
  const Matrix3d P = hat(phi), PP = P * P;
  Eigen::Matrix4d T = Eigen::Matrix4d::Identity();
  T.topLeftCorner<3, 3>() = Matrix3d::Identity() + k.s * P + k.a * PP;
  T.topRightCorner<3, 1>() = (Matrix3d::Identity() + k.a * P + k.b * PP) * rho;
  return T;
}

Vector6d log_se3(const Eigen::Matrix4d& T) noexcept {
  const Vector3d phi = log_so3(T.topLeftCorner<3, 3>());
  Vector6d xi;
  xi.head<3>() = left_jacobian_inverse_so3(phi) * T.topRightCorner<3, 1>();
  xi.tail<3>() = phi;
  return xi;
}

namespace {
// [[D, U], [0, D]]: the block shape of the SE(3) left Jacobian and of its inverse.
Matrix6d block_upper_triangular(const Matrix3d& D, const Matrix3d& U) noexcept {
  Matrix6d J;
  J.topLeftCorner<3, 3>() = D;
  J.topRightCorner<3, 3>() = U;
  J.bottomLeftCorner<3, 3>().setZero();
  J.bottomRightCorner<3, 3>() = D;
  return J;
}
}  // namespace

Matrix6d left_jacobian_se3(const Vector6d& xi) noexcept {
  const Vector3d rho = xi.head<3>(), phi = xi.tail<3>();
  return block_upper_triangular(left_jacobian_so3(phi), q_block(rho, phi));
}

Matrix6d left_jacobian_inverse_se3(const Vector6d& xi) noexcept {
  const Vector3d rho = xi.head<3>(), phi = xi.tail<3>();
  const Matrix3d Jinv = left_jacobian_inverse_so3(phi);
  return block_upper_triangular(Jinv, -Jinv * q_block(rho, phi) * Jinv);
}

Matrix6d right_jacobian_se3(const Vector6d& xi) noexcept { return left_jacobian_se3(-xi); }

Matrix6d right_jacobian_inverse_se3(const Vector6d& xi) noexcept {
  return left_jacobian_inverse_se3(-xi);
}

Matrix6d dexp_inv(const Vector6d& xi) noexcept { return left_jacobian_inverse_se3(xi); }

Matrix6d log_rate_from_body_twist(const Vector6d& x) noexcept { return dexp_inv(-x); }

Matrix6d adjoint(const Eigen::Matrix4d& T) noexcept {
  const Matrix3d R = T.topLeftCorner<3, 3>();
  const Vector3d t = T.topRightCorner<3, 1>();
  Matrix6d A;
  A.topLeftCorner<3, 3>() = R;
  A.topRightCorner<3, 3>() = hat(t) * R;
  A.bottomLeftCorner<3, 3>().setZero();
  A.bottomRightCorner<3, 3>() = R;
  return A;
}

}  // namespace rangeguard::se3

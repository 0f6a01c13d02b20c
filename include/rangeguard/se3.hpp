#pragma once
/// \file se3.hpp
/// Exponential coordinates on SO(3) and SE(3): exp, log, left/right Jacobians and their
/// inverses, adjoint (paper IV-G, eqs. 42-43). Derivations and tests: docs/se3.md.
///
/// Conventions
/// -----------
/// * A twist / exponential coordinate is ξ = (ρ, φ) ∈ R⁶, **linear first, angular second**
///   (Pinocchio's Motion and log6 ordering; Barfoot's ordering). θ = ‖φ‖.
/// * hat(ξ) = [φ^ ρ; 0 0] ∈ se(3), exp_se3(ξ) = [exp_so3(φ)  J_l(φ) ρ; 0 1].
/// * Left Jacobian:  exp(ξ + δ) ≈ exp(J_l(ξ) δ) · exp(ξ)   (perturbation on the left),
///   right Jacobian: exp(ξ + δ) ≈ exp(ξ) · exp(J_r(ξ) δ)   (perturbation on the right),
///   J_r(ξ) = J_l(−ξ), and J_l(ξ) = Ad_{exp(ξ)} J_r(ξ). Same definitions on SO(3).
/// * dexp_ξ in the paper is the left-trivialized differential of exp, which equals J_l(ξ).
///   For a pose T = exp(x) moving with body twist 𝒱 (Ṫ = T hat(𝒱)), eq. (42) reads
///   ẋ = dexp⁻¹_{−x} 𝒱 = J_l⁻¹(−x) 𝒱 = J_r⁻¹(x) 𝒱, which log_rate_from_body_twist(x) returns.
/// * adjoint(T) = [R  t^R; 0  R] maps body twists to spatial twists in (v, ω) ordering.
///
/// Numerics
/// --------
/// * Every function works on fixed-size Eigen types, allocates nothing and is noexcept.
///   Inputs are not validated: non-finite inputs give non-finite outputs.
/// * Small angles: every coefficient function of θ (sinθ/θ, (1−cosθ)/θ², (θ−sinθ)/θ³, the
///   J_l⁻¹ coefficient 1/θ² − (1+cosθ)/(2θ sinθ), and the Q(ρ, φ) coefficients) is evaluated
///   by its Taylor series in θ² (through θ¹⁴) when θ < kTaylorAngle, and by the closed form
///   otherwise. At θ = kTaylorAngle both agree to ≲1e-13 relative (truncation < 1e-16), so
///   results are continuous to rounding across the switch and exact at θ = 0.
/// * Near π: log_so3 takes θ = atan2(‖w‖, (tr R − 1)/2) with w = vee(R − Rᵀ)/2 (accurate over
///   [0, π]); for θ > π − kNearPiAngle the axis n is taken from the symmetric part
///   ((R + Rᵀ)/2 − cosθ I)/(1 − cosθ) = n nᵀ (largest diagonal column), its sign from w.
///   At exactly θ = π both ±π n are valid logarithms; the one returned is deterministic.
/// * log returns θ ∈ [0, π]. The inverse Jacobians are singular at θ = 2π, 4π, …; they are
///   exact for every θ the logarithm can return.
/// * log_so3 / log_se3 assume a proper rotation (RᵀR = I, det R = 1 up to rounding);
///   the bottom row of T is ignored. For a matrix that is not a rotation the result is some
///   finite or non-finite vector with no meaning (e.g. [0, 0, 0] for a matrix of ones): these
///   real-time functions do not check. Check with is_rotation() / is_rigid_transform() where the
///   input is not known to be a rotation. The Python bindings check and raise ValueError.

#include <Eigen/Core>

namespace rangeguard::se3 {

using Vector6d = Eigen::Matrix<double, 6, 1>;
using Matrix6d = Eigen::Matrix<double, 6, 6>;

/// Below this angle θ [rad] the coefficient functions use their Taylor series.
inline constexpr double kTaylorAngle = 0.5;
/// log_so3 uses the symmetric-part axis extraction when θ > π − kNearPiAngle [rad].
inline constexpr double kNearPiAngle = 0.5;

/// Tolerance of is_rotation: max |RᵀR − I|_ij and |det R − 1|.
inline constexpr double kRotationTolerance = 1e-6;

/// True if R is finite, max_ij |(RᵀR − I)_ij| ≤ tolerance and |det R − 1| ≤ tolerance.
bool is_rotation(const Eigen::Matrix3d& R, double tolerance = kRotationTolerance) noexcept;
/// True if the top-left block is_rotation, the translation is finite and the bottom row is [0 0 0 1]
/// (within tolerance).
bool is_rigid_transform(const Eigen::Matrix4d& T, double tolerance = kRotationTolerance) noexcept;

/// Skew-symmetric matrix w^ with (w^) v = w × v.
Eigen::Matrix3d hat(const Eigen::Vector3d& w) noexcept;
/// Inverse of hat: the vector of the skew-symmetric part of W, i.e. vee((W − Wᵀ)/2)
/// (equal to (W₂₁, W₀₂, W₁₀) for skew W).
Eigen::Vector3d vee(const Eigen::Matrix3d& W) noexcept;

/// Rodrigues: exp(φ^) = I + (sinθ/θ) φ^ + ((1−cosθ)/θ²) φ^².
Eigen::Matrix3d exp_so3(const Eigen::Vector3d& phi) noexcept;
/// Rotation vector φ with exp_so3(φ) = R and θ = ‖φ‖ ∈ [0, π]; robust near 0 and π.
Eigen::Vector3d log_so3(const Eigen::Matrix3d& R) noexcept;

/// J_l(φ) = I + ((1−cosθ)/θ²) φ^ + ((θ−sinθ)/θ³) φ^².
Eigen::Matrix3d left_jacobian_so3(const Eigen::Vector3d& phi) noexcept;
/// J_l⁻¹(φ) = I − ½ φ^ + (1/θ² − (1+cosθ)/(2θ sinθ)) φ^².
Eigen::Matrix3d left_jacobian_inverse_so3(const Eigen::Vector3d& phi) noexcept;
/// J_r(φ) = J_l(−φ) = J_l(φ)ᵀ.
Eigen::Matrix3d right_jacobian_so3(const Eigen::Vector3d& phi) noexcept;
/// J_r⁻¹(φ) = J_l⁻¹(−φ) = J_l⁻¹(φ)ᵀ.
Eigen::Matrix3d right_jacobian_inverse_so3(const Eigen::Vector3d& phi) noexcept;

/// exp of ξ = (ρ, φ): [exp_so3(φ)  J_l(φ) ρ; 0 1].
Eigen::Matrix4d exp_se3(const Vector6d& xi) noexcept;
/// ξ = (J_l⁻¹(φ) t, φ) with φ = log_so3(R) for T = [R t; 0 1]; ‖φ‖ ∈ [0, π].
Vector6d log_se3(const Eigen::Matrix4d& T) noexcept;

/// 𝒥_l(ξ) = [J_l(φ)  Q(ρ, φ); 0  J_l(φ)] with Barfoot's Q (docs/se3.md).
Matrix6d left_jacobian_se3(const Vector6d& xi) noexcept;
/// 𝒥_l⁻¹(ξ) = [J_l⁻¹  −J_l⁻¹ Q J_l⁻¹; 0  J_l⁻¹].
Matrix6d left_jacobian_inverse_se3(const Vector6d& xi) noexcept;
/// 𝒥_r(ξ) = 𝒥_l(−ξ).
Matrix6d right_jacobian_se3(const Vector6d& xi) noexcept;
/// 𝒥_r⁻¹(ξ) = 𝒥_l⁻¹(−ξ).
Matrix6d right_jacobian_inverse_se3(const Vector6d& xi) noexcept;

/// The paper's dexp⁻¹_ξ (inverse of the left-trivialized differential of exp), equal to
/// left_jacobian_inverse_se3(ξ). For x = log(T) and body twist 𝒱, eq. (42) is
/// ẋ = dexp_inv(−x) 𝒱 = right_jacobian_inverse_se3(x) 𝒱.
Matrix6d dexp_inv(const Vector6d& xi) noexcept;
/// The matrix the task model multiplies body twists (and body Jacobians) by to get the rate
/// of x = log(T): returns dexp_inv(−x), so ẋ = log_rate_from_body_twist(x) 𝒱.
Matrix6d log_rate_from_body_twist(const Vector6d& x) noexcept;

/// Ad_T = [R  t^R; 0  R] for T = [R t; 0 1], (v, ω) ordering: T exp(ξ) T⁻¹ = exp(Ad_T ξ).
Matrix6d adjoint(const Eigen::Matrix4d& T) noexcept;

}  // namespace rangeguard::se3

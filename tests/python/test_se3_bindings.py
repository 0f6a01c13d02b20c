"""rangeguard.se3 (the C++ core's SO(3)/SE(3) maps, docs/se3.md) against Pinocchio and a series reference.

Correspondence (twists ordered (v, ω) in both libraries):

    exp_so3 = pin.exp3        log_so3 = pin.log3        right_jacobian_so3 = pin.Jexp3
    right_jacobian_inverse_so3(φ) = pin.Jlog3(exp3 φ)   left_*_so3(φ) = right_*_so3(−φ)
    exp_se3 = pin.exp6(ξ).homogeneous                   log_se3 = pin.log6(T).vector
    right_jacobian_se3 = pin.Jexp6                      right_jacobian_inverse_se3(ξ) = pin.Jlog6(exp6 ξ)
    log_rate_from_body_twist(ξ) = pin.Jlog6(exp6 ξ)     dexp_inv(ξ) = left_jacobian_inverse_se3(ξ) = pin.Jlog6(exp6(−ξ))
    adjoint(T) = pin.SE3(T).action                      hat = pin.skew, vee = pin.unSkew

Pinocchio (4.1) is itself less accurate in two bands (measured against the series reference
below): near its Taylor switch, 1e-4 < θ < 0.1, Jexp6/Jlog6 are off by up to ~4e-5 and Jlog3 by
~2e-9; for 3 < θ < π − 1e-3, log3/log6/Jlog3/Jlog6 by up to ~1e-11. Inside those bands the
comparison with Pinocchio uses a looser tolerance, and rangeguard.se3 is held to 1e-12 against
the series reference instead (it is within a few 1e-15 of it at every angle tested).
"""

import numpy as np
import pinocchio as pin
import pytest

from rangeguard import se3

# Angles θ = ‖φ‖: zero, tiny, both sides of the core's Taylor switch (0.5) and of its
# near-π switch (π − 0.5), generic, and close to π.
SMALL = [0.0, 1e-15, 1e-12, 1e-9, 1e-7, 1e-5, 1e-4, 3e-4, 1e-3, 1e-2, 0.1, 0.5 - 1e-10, 0.5, 0.5 + 1e-10]
GENERIC = [0.7, 1.0, 1.5, 2.0, 2.5, 3.0]
NEAR_PI = [np.pi - 0.5 - 1e-10, np.pi - 0.5 + 1e-10, np.pi - 1e-2, np.pi - 1e-4, np.pi - 1e-6, np.pi - 1e-8, np.pi - 1e-10]
ANGLES = SMALL + GENERIC + NEAR_PI
N_PER_ANGLE = 25
TIGHT = 1e-12


# ---------------------------------------------------------------------- reference
def _skew(w):
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


def _ad(xi):
    A = np.zeros((6, 6))
    A[:3, :3] = _skew(xi[3:])
    A[:3, 3:] = _skew(xi[:3])
    A[3:, 3:] = _skew(xi[3:])
    return A


def _series(A, shift, terms=60):
    """Σ_k A^k / (k + shift)!  (exp for shift 0, the Jacobian series for shift 1)."""
    out = np.zeros_like(A)
    term = np.eye(A.shape[0]) / float(np.prod(np.arange(1, shift + 1)))
    for k in range(terms):
        out = out + term
        term = term @ A / (k + 1 + shift)
    return out


def ref_exp_se3(xi):
    X = np.zeros((4, 4))
    X[:3, :3] = _skew(xi[3:])
    X[:3, 3] = xi[:3]
    return _series(X, 0)


def ref_right_jacobian_se3(xi):
    return _series(-_ad(xi), 1)


def ref_right_jacobian_so3(phi):
    return _series(-_skew(phi), 1)


# ---------------------------------------------------------------------- inputs
def _samples(seed):
    """(θ, φ, ξ) with ‖φ‖ = θ for every angle in ANGLES, random axes and translations."""
    rng = np.random.default_rng(seed)
    out = []
    for th in ANGLES:
        for _ in range(N_PER_ANGLE):
            axis = rng.normal(size=3)
            axis /= np.linalg.norm(axis)
            phi = th * axis
            rho = rng.normal(size=3) * rng.uniform(0.0, 2.0)
            out.append((th, phi, np.concatenate([rho, phi])))
    return out


# Pinocchio's own accuracy bands (see module docstring): outside them it agrees with the
# core to TIGHT; inside, the given tolerance applies (per unit of 1 + ‖ξ‖).
PIN_SMALL_BAND = (1e-4, 0.1)
PIN_NEAR_PI_BAND = (3.0, np.pi - 1e-3)


def _pin_tol(th, small=TIGHT, near_pi=TIGHT):
    if PIN_SMALL_BAND[0] < th < PIN_SMALL_BAND[1]:
        return small
    if PIN_NEAR_PI_BAND[0] < th < PIN_NEAR_PI_BAND[1]:
        return near_pi
    return TIGHT


def _close(a, b, atol, what, th):
    err = float(np.max(np.abs(np.asarray(a) - np.asarray(b))))
    assert err <= atol, f"{what} at theta={th!r}: max error {err:.3e} > {atol:.1e}"


# ---------------------------------------------------------------------- tests
def test_hat_vee_match_pinocchio(seed):
    rng = np.random.default_rng(seed)
    for _ in range(50):
        w = rng.normal(size=3)
        np.testing.assert_array_equal(se3.hat(w), pin.skew(w))
        np.testing.assert_array_equal(se3.vee(se3.hat(w)), w)
        np.testing.assert_allclose(se3.vee(pin.skew(w)), pin.unSkew(pin.skew(w)), rtol=0, atol=0)
        W = rng.normal(size=(3, 3))  # vee takes the skew-symmetric part
        np.testing.assert_allclose(se3.vee(W), pin.unSkew(0.5 * (W - W.T)), atol=1e-15)


def test_so3_matches_pinocchio(seed):
    for th, phi, _ in _samples(seed):
        scale = 1.0 + th
        R = se3.exp_so3(phi)
        _close(R, pin.exp3(phi), TIGHT, "exp_so3", th)
        _close(se3.log_so3(R), pin.log3(R), _pin_tol(th, near_pi=1e-10) * scale, "log_so3", th)
        _close(se3.log_so3(R), phi, TIGHT * scale, "log_so3(exp_so3(phi)) - phi", th)
        _close(se3.right_jacobian_so3(phi), pin.Jexp3(phi), TIGHT, "right_jacobian_so3", th)
        _close(se3.left_jacobian_so3(phi), pin.Jexp3(-phi), TIGHT, "left_jacobian_so3", th)
        tl = _pin_tol(th, small=1e-8, near_pi=1e-10) * scale
        _close(se3.right_jacobian_inverse_so3(phi), pin.Jlog3(R), tl, "right_jacobian_inverse_so3", th)
        _close(se3.left_jacobian_inverse_so3(phi), pin.Jlog3(pin.exp3(-phi)), tl, "left_jacobian_inverse_so3", th)
        # against the series reference, also where Pinocchio is weaker
        Jr = ref_right_jacobian_so3(phi)
        _close(se3.right_jacobian_so3(phi), Jr, TIGHT, "right_jacobian_so3 vs series", th)
        _close(se3.right_jacobian_inverse_so3(phi) @ Jr, np.eye(3), TIGHT * scale**2, "J_r^-1 J_r", th)


def test_se3_matches_pinocchio(seed):
    for th, phi, xi in _samples(seed + 1):
        scale = 1.0 + np.linalg.norm(xi)
        T = se3.exp_se3(xi)
        M = pin.exp6(xi)
        _close(T, M.homogeneous, TIGHT * scale, "exp_se3", th)
        _close(se3.log_se3(T), pin.log6(T).vector, _pin_tol(th, near_pi=1e-10) * scale, "log_se3", th)
        _close(se3.log_se3(T), xi, TIGHT * scale, "log_se3(exp_se3(xi)) - xi", th)
        tj = _pin_tol(th, small=1e-4) * scale
        _close(se3.right_jacobian_se3(xi), pin.Jexp6(xi), tj, "right_jacobian_se3", th)
        _close(se3.left_jacobian_se3(xi), pin.Jexp6(-xi), tj, "left_jacobian_se3", th)
        tl = _pin_tol(th, small=1e-4, near_pi=1e-10) * scale
        Jlog = pin.Jlog6(M)
        _close(se3.right_jacobian_inverse_se3(xi), Jlog, tl, "right_jacobian_inverse_se3", th)
        _close(se3.log_rate_from_body_twist(xi), Jlog, tl, "log_rate_from_body_twist", th)
        Jlog_minus = pin.Jlog6(pin.exp6(-xi))
        _close(se3.left_jacobian_inverse_se3(xi), Jlog_minus, tl, "left_jacobian_inverse_se3", th)
        _close(se3.dexp_inv(xi), Jlog_minus, tl, "dexp_inv", th)
        _close(se3.adjoint(T), pin.SE3(T).action, TIGHT * scale, "adjoint", th)
        # against the series reference, also where Pinocchio is weaker
        _close(T, ref_exp_se3(xi), TIGHT * scale, "exp_se3 vs series", th)
        Jr = ref_right_jacobian_se3(xi)
        _close(se3.right_jacobian_se3(xi), Jr, TIGHT * scale, "right_jacobian_se3 vs series", th)
        _close(se3.right_jacobian_inverse_se3(xi) @ Jr, np.eye(6), TIGHT * scale**2, "J_r^-1 J_r (SE3)", th)


def test_perturbation_definitions(seed):
    """exp(φ + δ) ≈ exp(φ) exp(J_r δ) ≈ exp(J_l δ) exp(φ) (first order), on SO(3) and SE(3)."""
    rng = np.random.default_rng(seed + 2)
    for th in [0.0, 1e-6, 0.3, 0.5, 1.7, 3.0, np.pi - 1e-3]:
        for _ in range(10):
            axis = rng.normal(size=3)
            phi = th * axis / np.linalg.norm(axis)
            d = 1e-6 * rng.normal(size=3)
            R = se3.exp_so3(phi)
            _close(se3.exp_so3(phi + d), R @ se3.exp_so3(se3.right_jacobian_so3(phi) @ d), 1e-11, "right perturbation", th)
            _close(se3.exp_so3(phi + d), se3.exp_so3(se3.left_jacobian_so3(phi) @ d) @ R, 1e-11, "left perturbation", th)
            xi = np.concatenate([rng.normal(size=3), phi])
            D = 1e-6 * rng.normal(size=6)
            T = se3.exp_se3(xi)
            _close(se3.exp_se3(xi + D), T @ se3.exp_se3(se3.right_jacobian_se3(xi) @ D), 1e-10, "right perturbation SE3", th)
            _close(se3.exp_se3(xi + D), se3.exp_se3(se3.left_jacobian_se3(xi) @ D) @ T, 1e-10, "left perturbation SE3", th)


def test_log_at_exactly_pi():
    """At θ = π both ±π n are logarithms: the result has norm π, reproduces R, and is deterministic."""
    for n in (np.array([1.0, 0.0, 0.0]), np.array([0.0, 0.0, -1.0]), np.array([1.0, -2.0, 2.0]) / 3.0):
        R = pin.exp3(np.pi * n)
        phi = se3.log_so3(R)
        assert abs(np.linalg.norm(phi) - np.pi) < 1e-12
        np.testing.assert_allclose(np.abs(phi), np.pi * np.abs(n), atol=1e-7)
        np.testing.assert_allclose(se3.exp_so3(phi), R, atol=1e-14)
        np.testing.assert_array_equal(se3.log_so3(R), phi)
        pin_phi = pin.log3(R)
        assert np.allclose(phi, pin_phi, atol=1e-7) or np.allclose(phi, -pin_phi, atol=1e-7)


@pytest.mark.parametrize("th", [1e-8, 0.5, 2.0, np.pi - 1e-6])
def test_pose_task_rate_uses_core_right_jacobian_inverse(th):
    """PoseTask's orientation rows are J_r⁻¹(φ) Rᵀ ω with the core's J_r⁻¹ (= Pinocchio's Jlog3)."""
    from rangeguard.tasks import PoseTask

    phi = th * np.array([0.48, -0.6, 0.64])
    t = PoseTask("any")
    x = np.concatenate([[0.1, 0.2, 0.3], phi])
    omega = np.array([0.3, -0.1, 0.7])
    R = se3.exp_so3(phi)
    expected = pin.Jlog3(R) @ (R.T @ omega)
    np.testing.assert_allclose(t.twist_to_rate(x, np.zeros(3), omega)[3:], expected, atol=1e-11)
    np.testing.assert_allclose(t.rotation(x), R, atol=0)
    np.testing.assert_allclose(t.coordinates(x[:3], R), x, atol=1e-12)

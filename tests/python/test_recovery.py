"""Least-violation recovery (docs/recovery.md) against the PyPI reference solvers.

The stage-1 QP of random infeasible steps (SafetyFilter.build_relaxation_problem) is solved by
quadprog (exact active set) and ProxQP; the filter's reported slack must be their least violation,
and its velocity the optimum of the filter's QP relaxed by that slack.
"""

import numpy as np
import pytest

import rangeguard as rg
from rangeguard.reference_solvers import solve_proxqp, solve_quadprog

MODES = [rg.FeasibilityMode.None_, rg.FeasibilityMode.NullspacePair, rg.FeasibilityMode.Equality,
         rg.FeasibilityMode.RangeSpace]


def _case(rng, mode):
    m, n = 3, int(rng.choice([2, 3, 4]))
    J = rng.normal(size=(m, n))
    x = 0.2 * rng.normal(size=m)
    u_nom = 0.5 * rng.normal(size=m)
    barriers = []
    for _ in range(int(rng.integers(2, 4))):
        normal = rng.normal(size=m)
        normal /= np.linalg.norm(normal)
        h = -0.05 - 0.3 * rng.random()
        barriers.append(rg.HalfSpace(normal, float(normal @ x - h), float(1.0 + 9.0 * rng.random())))
    weight = 0.5 + 2.0 * rng.random(len(barriers))
    settings = rg.SafetyFilterSettings(m, n, mode=mode, joint_velocity_limit=np.full(n, 0.05 + 0.2 * rng.random()),
                                       dt=0.01, infeasible=rg.InfeasibleResponse.LeastViolation,
                                       relaxation_weight=weight)
    return J, x, u_nom, barriers, settings


def test_relaxed_steps_match_reference_solvers(seed):
    rng = np.random.default_rng(seed + 9)
    relaxed = 0
    for case in range(80):
        mode = MODES[case % 4]
        J, x, u_nom, barriers, settings = _case(rng, mode)
        stop = rg.SafetyFilterSettings(settings.task_dim, settings.joint_dim, mode=mode,
                                       joint_velocity_limit=settings.joint_velocity_limit, dt=0.01)
        if rg.SafetyFilter(stop, barriers).filter(J, x, u_nom).status != rg.Status.Infeasible:
            continue
        f = rg.SafetyFilter(settings, barriers)
        out = f.filter(J, x, u_nom)
        assert out.status == rg.Status.Relaxed and out.ok, (case, out)
        relaxed += 1
        nb = len(barriers)
        p1 = f.build_relaxation_problem(J, x, u_nom)
        ref = solve_quadprog(p1)
        if not ref.solved:  # quadprog occasionally refuses a feasible problem; ProxQP is the reference then
            ref = solve_proxqp(p1, eps_abs=1e-11)
        assert ref.solved, case
        s_ref = ref.x[-nb:]
        assert np.all(s_ref > -1e-9)
        np.testing.assert_allclose(out.slack, np.maximum(s_ref, 0.0), atol=1e-7 * (1 + np.abs(s_ref).max()))
        assert np.all(out.slack >= 0) and np.all(np.isfinite(out.slack))
        # stage 2: the filter's own QP with the barrier bounds raised by the reference slack
        p2 = f.build_problem(J, x, u_nom)
        upper = np.array(p2.u)
        upper[:nb] += s_ref
        p2.u = upper
        ref2 = solve_quadprog(p2)
        if not ref2.solved:
            ref2 = solve_proxqp(p2, eps_abs=1e-11)
        assert ref2.solved, case
        u_ref = f.range_basis.range @ ref2.x if mode == rg.FeasibilityMode.RangeSpace else ref2.x
        np.testing.assert_allclose(out.u, u_ref, atol=1e-6 * (1 + np.linalg.norm(u_ref)))
        # the certified rate is what the relaxed row promises, and the executed rate keeps it (mode None_
        # executes J J^+ u_hat, which may break rows by design: its rows hold for u_hat)
        hdot = out.hdot if mode != rg.FeasibilityMode.None_ else np.array([b.normal @ out.u for b in barriers])
        assert np.all(hdot >= out.hdot_certified - 1e-8), (case, mode)
    assert relaxed >= 20, relaxed


def test_stop_is_the_default_and_unchanged():
    s = rg.SafetyFilterSettings(2, 2)
    assert s.infeasible == rg.InfeasibleResponse.Stop
    assert rg.infeasible_response("least_violation") == rg.InfeasibleResponse.LeastViolation
    assert rg.infeasible_response_name(rg.InfeasibleResponse.Stop) == "stop"
    with pytest.raises(ValueError, match="allowed: stop, least_violation"):
        rg.infeasible_response("soft")
    walls = [rg.HalfSpace(np.array([1.0, 0.0]), 0.1, 5.0), rg.HalfSpace(np.array([-1.0, 0.0]), 0.1, 5.0)]
    out = rg.SafetyFilter(s, walls).filter(np.eye(2), np.zeros(2), np.zeros(2))
    assert out.status == rg.Status.Infeasible and np.all(out.qdot == 0) and np.all(out.slack == 0)
    with pytest.raises(ValueError, match="least_violation"):
        rg.SafetyFilter(s, walls).build_relaxation_problem(np.eye(2), np.zeros(2), np.zeros(2))
    with pytest.raises(ValueError, match="relaxation_weight has 3 entries"):
        rg.SafetyFilter(rg.SafetyFilterSettings(2, 2, infeasible=rg.InfeasibleResponse.LeastViolation,
                                                relaxation_weight=np.ones(3)), walls)


def test_barrier_margin_from_python():
    floor = [rg.HalfSpace(np.array([0.0, 1.0]), 0.0, 10.0)]
    f = rg.SafetyFilter(rg.SafetyFilterSettings(2, 2, dt=0.01), floor)
    x, u_nom = np.array([0.0, 0.02]), np.array([0.0, -1.0])
    plain = f.filter(np.eye(2), x, u_nom)
    f.set_barrier_margin(np.array([0.05]))
    tight = f.filter(np.eye(2), x, u_nom)
    assert plain.hdot[0] == pytest.approx(-0.2, abs=1e-9)
    assert tight.hdot[0] == pytest.approx(-0.2 + 0.05, abs=1e-9)
    assert tight.hdot_certified[0] == pytest.approx(-0.15, abs=1e-15)
    with pytest.raises(ValueError, match="barrier_margin_invalid"):
        f.set_barrier_margin(np.array([-1.0]))
    with pytest.raises(ValueError, match="barrier_margin_size"):
        f.set_barrier_margin(np.zeros(2))

"""Bad input on the Python API (docs/robustness.md): memory safety, callbacks, values that lie.

Every case ends in a clear Python exception or a documented safe outcome with a readable reason.
"""

import os
import signal
import subprocess
import sys
import textwrap
import threading
import time

import numpy as np
import pytest

import rangeguard as rg

J34 = np.array([[1.0, 0.0, 0.0, 0.5], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0]])
X0 = np.array([0.5, 0.0, 0.0])
U0 = np.array([-1.0, 0.2, 0.1])
MODES = list(rg.FeasibilityMode.__members__.values())


def wall(kappa=1.0):
    return rg.HalfSpace(np.array([1.0, 0.0, 0.0]), 0.0, kappa)


def make_filter(mode=rg.FeasibilityMode.RangeSpace, barriers=None, qlim=None, m=3, n=4, **kw):
    s = rg.SafetyFilterSettings(task_dim=m, joint_dim=n, mode=mode, joint_velocity_limit=qlim, **kw)
    return rg.SafetyFilter(s, [wall()] if barriers is None else barriers)


# ---- lists and the status idiom --------------------------------------------------------------


def test_input_error_lists_match_cpp():
    cpp = list(rg.all_input_errors())  # kAllInputErrors from the C++ header
    bound = list(rg.InputError.__members__.values())
    assert cpp == bound
    names = [rg.input_error_to_string(e) for e in cpp]
    assert len(set(names)) == len(names) and "unknown" not in names
    assert int(rg.InputError.None_) == 0
    assert all(rg.describe_input_error(e) for e in cpp)


def test_new_statuses_are_bound_and_failures():
    assert rg.status_to_string(rg.Status.Busy) == "busy"
    assert rg.status_to_string(rg.Status.NumericalError) == "numerical_error"
    assert not rg.is_success(rg.Status.Busy) and not rg.is_success(rg.Status.NumericalError)


def test_truth_value_of_status_raises_and_ok_reads_right():
    for status in rg.Status.__members__.values():
        with pytest.raises(TypeError, match="is_success"):
            bool(status)
    f = make_filter()
    out = f.filter(J34, X0, U0)
    with pytest.raises(TypeError, match="out.ok"):
        if out.status:  # the backwards idiom is impossible
            pass
    assert out.ok and rg.is_success(out.status)
    bad = f.filter(J34.T, X0, U0)
    assert not bad.ok
    # Comparisons and int() still work.
    assert out.status == rg.Status.Solved and int(bad.status) < 0


# ---- readable reasons, NaN h, nothing stale ---------------------------------------------------

BAD_INPUTS = [
    ("transposed J", J34.T, X0, U0, rg.InputError.JacobianShape),
    ("NaN J", np.where(np.eye(3, 4) > 0, np.nan, J34), X0, U0, rg.InputError.JacobianNotFinite),
    ("huge J", J34 * 1e101, X0, U0, rg.InputError.JacobianMagnitude),
    ("short x", J34, X0[:2], U0, rg.InputError.StateSize),
    ("inf x", J34, np.array([np.inf, 0, 0]), U0, rg.InputError.StateNotFinite),
    ("long u_nom", J34, X0, np.zeros(4), rg.InputError.NominalSize),
    ("NaN u_nom", J34, X0, np.array([0, np.nan, 0]), rg.InputError.NominalNotFinite),
    ("huge u_nom", J34, X0, np.array([0, 0, 1e101]), rg.InputError.NominalMagnitude),
]


@pytest.mark.parametrize("what,J,x,u,expected", BAD_INPUTS, ids=[c[0] for c in BAD_INPUTS])
@pytest.mark.parametrize("kind", ["task", "joint"])
def test_invalid_input_has_reason_nan_h_and_fresh_counters(what, J, x, u, expected, kind):
    if kind == "task":
        f = make_filter(qlim=np.full(4, 2.0), barriers=[wall(), wall(2.0)])
    else:
        s = rg.JointSpaceFilterSettings(task_dim=3, joint_dim=4, regularization=1e-6, joint_velocity_limit=np.full(4, 2.0))
        f = rg.JointSpaceFilter(s, [wall(), wall(2.0)])
    good = f.filter(J34, X0, U0)
    assert good.ok and good.iterations > 0
    out = f.filter(J, x, u)
    assert out.status == rg.Status.InvalidInput
    assert out.input_error == expected
    assert rg.input_error_to_string(expected) in out.reason
    assert np.all(np.isnan(out.h)), out.h
    assert out.iterations == 0 and out.solve_time_us == 0.0
    assert np.all(out.qdot == 0.0)


def test_reason_is_readable():
    out = make_filter().filter(J34.T, X0, U0)
    assert out.reason.startswith("invalid_input: jacobian_shape")
    assert "transposed" in out.reason
    assert "input_error=jacobian_shape" in repr(out)
    assert make_filter().filter(J34, X0, U0).reason == "solved"


# ---- settings of a built filter are read-only --------------------------------------------------


def test_settings_of_built_filter_are_a_copy():
    f = make_filter(barriers=[wall()])  # built without joint limits
    reference = f.filter(J34, X0, U0)
    s = f.settings
    s.joint_velocity_limit = np.full(4, 0.01)  # used to segfault / abort (munmap_chunk)
    s.mode = rg.FeasibilityMode.NullspacePair  # used to abort (double free)
    s.dt = 100.0  # used to skip the kappa <= 1/dt check
    f.settings.qp.max_iterations = 1
    out = f.filter(J34, X0, U0)
    assert out.ok
    np.testing.assert_array_equal(out.qdot, reference.qdot)
    assert f.settings.mode == rg.FeasibilityMode.RangeSpace
    assert f.settings.dt == 0.0
    assert f.settings.joint_velocity_limit.size == 0


def test_joint_space_settings_are_a_copy_and_the_setter_works():
    s = rg.JointSpaceFilterSettings(task_dim=3, joint_dim=3, joint_velocity_limit=np.full(3, 2.0))
    f = rg.JointSpaceFilter(s, [wall()])
    J, x, u = np.eye(3), np.array([1.0, 0, 0]), np.array([0.0, 3.0, -3.0])
    f.settings.joint_velocity_limit = np.full(3, 0.1)  # a copy: no effect
    np.testing.assert_allclose(f.filter(J, x, u).qdot, [0, 2, -2], atol=1e-9)
    f.set_joint_velocity_limit(np.array([1.0, 0.5, 0.25]))  # used to be silently ignored
    out = f.filter(J, x, u)
    assert out.status == rg.Status.Solved
    np.testing.assert_allclose(out.qdot, [0, 0.5, -0.25], atol=1e-9)
    np.testing.assert_array_equal(f.settings.joint_velocity_limit, [1.0, 0.5, 0.25])


@pytest.mark.parametrize("mode", MODES)
def test_set_joint_velocity_limit_online(mode):
    f = make_filter(mode=mode, qlim=np.full(3, 2.0), m=3, n=3)
    J, x, u = np.eye(3), np.array([1.0, 0, 0]), np.array([0.0, 3.0, -3.0])
    np.testing.assert_allclose(f.filter(J, x, u).qdot, [0, 2, -2], atol=1e-9)
    f.set_joint_velocity_limit(np.array([np.inf, 0.5, 0.25]))
    np.testing.assert_allclose(f.filter(J, x, u).qdot, [0, 0.5, -0.25], atol=1e-9)
    with pytest.raises(ValueError, match="joint_dim entries.*got 2, need 3"):
        f.set_joint_velocity_limit(np.array([1.0, 1.0]))
    with pytest.raises(ValueError, match="must be > 0"):
        f.set_joint_velocity_limit(np.array([1.0, -1.0, 1.0]))
    with pytest.raises(ValueError, match="must be > 0"):
        f.set_joint_velocity_limit(np.array([1.0, np.nan, 1.0]))
    np.testing.assert_array_equal(f.settings.joint_velocity_limit, [np.inf, 0.5, 0.25])
    without = make_filter(mode=mode, m=3, n=3)
    with pytest.raises(ValueError, match="built without joint velocity limits"):
        without.set_joint_velocity_limit(np.ones(3))


# ---- barrier configuration -----------------------------------------------------------------------


@pytest.mark.parametrize("offset", [2**31 - 1, 2**31 - 2, 2**31 - 3, -1, -2, -3])
def test_offset_overflow_is_refused(offset):
    with pytest.raises(ValueError, match="offset"):
        rg.HalfSpace(np.array([0.0, 0.0, 1.0]), 0.0, 1.0, offset=offset)
    with pytest.raises(ValueError, match="offset"):
        rg.SphereObstacle(np.array([0.0, 0.0, 0.0]), 0.1, 1.0, offset=offset)


def test_callback_task_dim_must_match_filter():
    b = rg.GeneralInequality(lambda x: (1.0, np.ones(3)), task_dim=3, kappa=1.0)
    with pytest.raises(ValueError, match="task_dim = 3 but the filter has task_dim = 6"):
        rg.SafetyFilter(rg.SafetyFilterSettings(task_dim=6, joint_dim=6), [b])
    with pytest.raises(ValueError, match="exactly task_dim = 3"):
        b.evaluate(np.zeros(6))


def test_sphere_radius_overflow_is_refused():
    with pytest.raises(ValueError, match="radius"):
        rg.SphereObstacle(np.array([0.0, 0.0, 0.0]), 1e200, 1.0)


def test_huge_half_space_normal_is_a_unit_normal():
    b = rg.HalfSpace(np.array([1e200, 0.0, 0.0]), 0.5e200, 2.0)
    np.testing.assert_allclose(b.normal, [1.0, 0.0, 0.0])
    assert b.d == pytest.approx(0.5)
    f = rg.SafetyFilter(rg.SafetyFilterSettings(task_dim=3, joint_dim=3), [b])
    out = f.filter(np.eye(3), np.array([1.0, 0, 0]), np.array([-10.0, 0, 0]))
    assert out.status == rg.Status.Solved
    assert out.u_exec[0] == pytest.approx(-1.0)  # u_0 >= -kappa (x_0 - d)


# ---- Python callbacks ---------------------------------------------------------------------------


def raising(exc):
    def c(x):
        raise exc

    return c


@pytest.mark.parametrize("exc", [ValueError("bad"), KeyboardInterrupt(), SystemExit(3), ZeroDivisionError()])
@pytest.mark.parametrize("cls", ["inequality", "equality"])
def test_callback_exception_fails_the_step_and_is_reraised(exc, cls):
    fn = raising(exc)
    b = rg.GeneralInequality(fn, 3, 1.0) if cls == "inequality" else rg.RelaxedEquality(fn, 3, 0.1, 1.0)
    f = rg.SafetyFilter(rg.SafetyFilterSettings(task_dim=3, joint_dim=4), [b])
    with pytest.raises(type(exc)):
        f.filter(J34, X0, U0)
    with pytest.raises(type(exc)):
        b.evaluate(X0)
    with pytest.raises(type(exc)):
        f.build_problem(J34, X0, U0)
    jf = rg.JointSpaceFilter(rg.JointSpaceFilterSettings(task_dim=3, joint_dim=4, regularization=1e-3), [b])
    with pytest.raises(type(exc)):
        jf.filter(J34, X0, U0)


def test_filter_is_usable_after_a_callback_exception():
    state = {"fail": True}

    def c(x):
        if state["fail"]:
            raise RuntimeError("once")
        return x[0], np.array([1.0, 0.0, 0.0])

    f = rg.SafetyFilter(rg.SafetyFilterSettings(task_dim=3, joint_dim=4), [rg.GeneralInequality(c, 3, 1.0)])
    with pytest.raises(RuntimeError, match="once"):
        f.filter(J34, X0, U0)
    state["fail"] = False
    out = f.filter(J34, X0, U0)
    assert out.status == rg.Status.Solved
    np.testing.assert_allclose(out.u_exec[0], -0.5, atol=1e-12)  # u_0 >= -kappa h = -0.5


def test_malformed_callback_results_raise_clear_errors():
    cases = [
        (lambda x: 1.0, TypeError, "must return"),
        (lambda x: (1.0, np.ones(2)), ValueError, "gradient of 2 entries"),
        (lambda x: ("a", np.ones(3)), TypeError, "could not be converted"),
    ]
    for fn, exc, msg in cases:
        f = rg.SafetyFilter(rg.SafetyFilterSettings(task_dim=3, joint_dim=4), [rg.GeneralInequality(fn, 3, 1.0)])
        with pytest.raises(exc, match=msg):
            f.filter(J34, X0, U0)


def test_list_gradient_is_accepted():
    f = rg.SafetyFilter(
        rg.SafetyFilterSettings(task_dim=3, joint_dim=4),
        [rg.GeneralInequality(lambda x: (x[0], [1.0, 0.0, 0.0]), 3, 1.0)],
    )
    out = f.filter(J34, X0, U0)
    assert out.status == rg.Status.Solved
    np.testing.assert_allclose(out.u_exec[0], -0.5, atol=1e-12)


@pytest.fixture
def python_sigint_handling():
    """Python's own Ctrl-C handling for the test: default_int_handler installed (signal.signal also
    re-installs Python's C-level handler) and SIGINT unblocked in this (main) thread, both restored
    afterwards. These tests are about the extension passing on the KeyboardInterrupt that Python's
    handler raises; a library loaded by an earlier test in the same pytest-xdist worker can leave
    SIGINT with another disposition (seen once in a clean-clone CI run: both tests below did not
    raise in worker gw0, while every earlier and later run passed)."""
    old_handler = signal.signal(signal.SIGINT, signal.default_int_handler)
    old_mask = signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old_mask)
        signal.signal(signal.SIGINT, old_handler)


def test_real_sigint_during_a_control_loop_is_not_lost(python_sigint_handling):
    f = rg.SafetyFilter(
        rg.SafetyFilterSettings(task_dim=3, joint_dim=4),
        [rg.GeneralInequality(lambda x: (x[0], np.array([1.0, 0.0, 0.0])), 3, 1.0)],
    )
    timer = threading.Timer(0.2, lambda: os.kill(os.getpid(), signal.SIGINT))
    steps = 0
    timer.start()
    try:
        with pytest.raises(KeyboardInterrupt):
            t_end = time.monotonic() + 20.0
            while time.monotonic() < t_end:
                f.filter(J34, X0, U0)
                steps += 1
    finally:
        timer.cancel()
    assert steps > 0


def test_sigint_raised_inside_the_callback_is_reraised(python_sigint_handling):
    def c(x):
        signal.raise_signal(signal.SIGINT)
        return x[0], np.array([1.0, 0.0, 0.0])

    f = rg.SafetyFilter(rg.SafetyFilterSettings(task_dim=3, joint_dim=4), [rg.GeneralInequality(c, 3, 1.0)])
    with pytest.raises(KeyboardInterrupt):
        f.filter(J34, X0, U0)


def test_reentrant_call_is_busy_and_outer_result_is_right():
    inner = []
    holder = {}

    def c(x):
        if "f" in holder:
            inner.append(holder["f"].filter(J34, x, np.full(3, 5.0)))
        return x[0], np.array([1.0, 0.0, 0.0])

    f = rg.SafetyFilter(rg.SafetyFilterSettings(task_dim=3, joint_dim=4), [rg.GeneralInequality(c, 3, 1.0)])
    ref = f.filter(J34, X0, U0)
    holder["f"] = f
    out = f.filter(J34, X0, U0)
    assert len(inner) == 1 and inner[0].status == rg.Status.Busy
    assert np.all(inner[0].qdot == 0) and np.all(np.isnan(inner[0].h))
    np.testing.assert_array_equal(out.qdot, ref.qdot)
    assert out.status == rg.Status.Solved


def test_threads_sharing_one_filter_get_right_answers_or_busy():
    def c(x):
        return 0.4 - x[1], np.array([0.0, -1.0, 0.0])

    barriers = [wall(), rg.GeneralInequality(c, 3, 2.0)]
    s = rg.SafetyFilterSettings(task_dim=3, joint_dim=4, joint_velocity_limit=np.full(4, 1.5))
    shared = rg.SafetyFilter(s, barriers)
    errors, counts = [], {"busy": 0, "solved": 0}
    lock = threading.Lock()

    def worker(t):
        mine = rg.SafetyFilter(s, barriers)
        for k in range(300):
            x = np.array([0.1 + 0.01 * t, 0.3 - 0.001 * k, 0.0])
            u = np.array([-1.0 - 0.1 * t, 0.5 + 0.01 * k, 0.3])
            a, b = shared.filter(J34, x, u), mine.filter(J34, x, u)
            with lock:
                if a.status == rg.Status.Busy:
                    counts["busy"] += 1
                    if np.any(a.qdot != 0):
                        errors.append((t, k, "busy with motion"))
                else:
                    counts["solved"] += 1
                    if a.status != b.status or not np.array_equal(a.qdot, b.qdot) or not np.array_equal(a.h, b.h):
                        errors.append((t, k, a.status, a.qdot - b.qdot))

    threads = [threading.Thread(target=worker, args=(t,)) for t in range(8)]
    for th in threads:
        th.start()
    for th in threads:
        th.join()
    assert errors == []
    assert counts["solved"] > 0 and counts["busy"] + counts["solved"] == 8 * 300


def test_module_level_callback_barrier_does_not_leak(tmp_path):
    script = tmp_path / "leak.py"
    script.write_text(
        textwrap.dedent(
            """
            import numpy as np
            import rangeguard as rg

            def c(x):
                return x[0], np.array([1.0, 0.0, 0.0])

            barrier = rg.GeneralInequality(c, 3, 1.0)
            equality = rg.RelaxedEquality(c, 3, 0.1, 1.0)
            f = rg.SafetyFilter(rg.SafetyFilterSettings(task_dim=3, joint_dim=3), [barrier, equality])
            g = rg.JointSpaceFilter(rg.JointSpaceFilterSettings(task_dim=3, joint_dim=3, regularization=1e-3), [barrier])
            out = f.filter(np.eye(3), np.array([1.0, 0, 0]), np.zeros(3))
            assert out.ok
            print("done")
            """
        )
    )
    r = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert "done" in r.stdout
    assert "leak" not in r.stderr, r.stderr


# ---- values that lie ---------------------------------------------------------------------------------


@pytest.mark.parametrize("mode", MODES)
def test_joint_rate_limit_holds_in_rad_per_second(mode):
    f = make_filter(mode=mode, barriers=[], qlim=np.ones(2), m=2, n=2)
    out = f.filter(np.diag([1.0, 2e-8]), np.zeros(2), np.array([0.0, 1.0]))
    assert out.status == rg.Status.Solved
    assert abs(out.qdot[1]) <= 1.0 + 1e-9  # was 1.004 with Solved
    assert out.qdot[1] == pytest.approx(1.0, abs=1e-6)
    assert out.joint_limit_active[1] == 1


@pytest.mark.parametrize("scale", [1e14, 1e16, 1e18, 1e20])
@pytest.mark.parametrize("mode", MODES)
def test_huge_nominal_is_held_or_refused(scale, mode):
    f = make_filter(mode=mode, qlim=np.ones(4))
    x = np.array([0.3, 0.0, 0.0])
    out = f.filter(J34, x, scale * np.array([-1.0, 0.7, -0.3]))
    if out.ok:
        assert np.all(np.abs(out.qdot) <= 1.0 + 1e-9)
        if mode != rg.FeasibilityMode.None_:
            assert out.u_exec[0] + 0.3 >= -1e-9  # hdot + kappa h >= 0
    else:
        assert np.all(out.qdot == 0)


def test_log_so3_of_a_non_rotation_raises():
    with pytest.raises(ValueError, match="not a rotation"):
        rg.se3.log_so3(np.ones((3, 3)))
    with pytest.raises(ValueError, match="not a rotation"):
        rg.se3.log_so3(-np.eye(3))
    T = np.eye(4)
    T[3, 0] = 1.0
    with pytest.raises(ValueError, match="not a rigid transform"):
        rg.se3.log_se3(T)
    assert not rg.se3.is_rotation(np.ones((3, 3)))
    phi = np.array([0.3, -1.0, 0.5])
    np.testing.assert_allclose(rg.se3.log_so3(rg.se3.exp_so3(phi)), phi, atol=1e-12)


def test_filter_releases_the_gil():
    # A pure-Python thread makes progress while the main thread runs many filter steps.
    f = make_filter(qlim=np.ones(4))
    ticks = []
    stop = threading.Event()

    def ticker():
        while not stop.is_set():
            ticks.append(1)
            time.sleep(0)

    th = threading.Thread(target=ticker)
    th.start()
    try:
        for _ in range(2000):
            assert f.filter(J34, X0, U0).ok
    finally:
        stop.set()
        th.join()
    assert len(ticks) > 0

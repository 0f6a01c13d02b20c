"""Joint command limits and the command checker from Python (rangeguard.check_commands,
rangeguard.command_limits, ``rangeguard check-commands``): streams with known violations, random streams
against an independent numpy implementation, the joint_limits.yaml reader on written files and its errors,
the CLI end to end on a run log of the kinematic simulator."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

import rangeguard as rg
from rangeguard import command_limits as cl
from rangeguard.cli import main

INF = math.inf
PANDA_V = [2.175, 2.175, 2.175, 2.175, 2.61, 2.61, 2.61]
PANDA_A = [15, 7.5, 10, 12.5, 15, 20, 20]
PANDA_J = [7500, 3750, 5000, 6250, 7500, 10000, 10000]


def one_joint(v, a, j):
    return rg.JointCommandLimits(velocity=np.array([v], float), acceleration=np.array([a], float),
                                 jerk=np.array([j], float))


def keys(result):
    return [(v.sample, v.joint, rg.command_limit_kind_name(v.kind)) for v in result.violations]


def reference(qdot, dt, limits, v0=None, tol=rg.command_limits.COMMAND_CHECK_TOLERANCE):
    """The definitions of docs/command_limits.md in numpy: (sample, joint, kind) of every violation."""
    qdot = np.asarray(qdot, float)
    T, n = qdot.shape
    prev = np.vstack([np.zeros((1, n)) if v0 is None else np.asarray(v0, float)[None, :], qdot[:-1]])
    a = (qdot - prev) / dt
    j = (a - np.vstack([np.zeros((1, n)), a[:-1]])) / dt
    out = []
    lim = {"velocity": limits.velocity, "acceleration": limits.acceleration, "jerk": limits.jerk}
    values = {"velocity": qdot, "acceleration": a, "jerk": j}
    over = {k: (np.abs(values[k]) > np.asarray(L)[None, :] * (1 + tol)) if L is not None else np.zeros((T, n), bool)
            for k, L in lim.items()}
    for k in range(T):
        for i in range(n):
            for kind in ("velocity", "acceleration", "jerk"):
                if over[kind][k, i]:
                    out.append((k, i, kind))
    return out, values


# ---------------------------------------------------------------------- the checker


def test_kind_lists_match_cpp():
    cpp = list(rg.all_command_limit_kinds())
    assert cpp == list(rg.CommandLimitKind.__members__.values())
    names = [rg.command_limit_kind_name(k) for k in cpp]
    assert names == ["velocity", "acceleration", "jerk"]
    assert [rg.command_limit_kind(n) for n in names] == cpp
    with pytest.raises(ValueError, match="allowed: velocity, acceleration, jerk"):
        rg.command_limit_kind("snap")


def test_exactly_at_the_limits_passes_just_beyond_fails():
    # dt = 0.5 and dyadic values: exact differences. v = [1 2 2 0], a = [2 2 0 -4], j = [4 0 -4 -8].
    at = rg.check_commands(np.array([[1.0], [2.0], [2.0], [0.0]]), 0.5, one_joint(2, 4, 8))
    assert at.ok and at.total == 0 and at.violations == []
    assert at.max_ratio == {"velocity": 1.0, "acceleration": 1.0, "jerk": 1.0}
    assert at.max_ratio_sample == {"velocity": 1, "acceleration": 3, "jerk": 3}
    # velocity over at sample 1; acceleration -4.5 and jerk -9 at sample 3 in the second stream
    r = rg.check_commands(np.array([[1.0], [2.5], [2.0], [0.0]]), 0.5, one_joint(2, 4, 8))
    assert keys(r) == [(1, 0, "velocity")]
    assert (r.violations[0].value, r.violations[0].limit) == (2.5, 2.0)
    r = rg.check_commands(np.array([[1.0], [2.0], [2.0], [-0.25]]), 0.5, one_joint(2, 4, 8))
    assert keys(r) == [(3, 0, "acceleration"), (3, 0, "jerk")]
    assert r.counts == {"velocity": 0, "acceleration": 1, "jerk": 1}
    assert [v.value for v in r.violations] == [-4.5, -9.0]
    # the tolerance: 0.5e-9 relative over passes, 2e-9 fails; with tolerance 0 both fail
    lim = rg.JointCommandLimits(velocity=np.array([2.0]))
    assert rg.check_commands(np.array([[2 * (1 + 0.5e-9)]]), 0.5, lim).ok
    assert not rg.check_commands(np.array([[2 * (1 + 2e-9)]]), 0.5, lim).ok
    exact = rg.CommandCheckSettings(relative_tolerance=0.0)
    assert not rg.check_commands(np.array([[2 * (1 + 0.5e-9)]]), 0.5, lim, settings=exact).ok


def test_panda_stream_built_at_its_limits_passes_and_scaled_up_fails():
    """A jerk-limited profile at the Panda's 1 kHz period: jerk ±J while the acceleration ramps to A and back,
    integrated with the checker's own definitions, from rest; every joint reaches exactly its acceleration
    limit and a jerk of A / (2 dt) <= its published jerk limit."""
    dt, r, hold = 1e-3, 2, 3
    A = np.array(PANDA_A, float)
    J = A / (r * dt)
    assert np.all(J <= np.array(PANDA_J))
    signs = [1] * r + [0] * hold + [-1] * (2 * r) + [0] * hold + [1] * r
    a, v, rows = np.zeros(7), np.zeros(7), []
    for s in signs:
        a = a + dt * J * s
        v = v + dt * a
        rows.append(v.copy())
    q = np.array(rows)
    limits = rg.JointCommandLimits(velocity=np.array(PANDA_V), acceleration=A, jerk=J)
    res = rg.check_commands(q, dt, limits)
    assert res.ok, keys(res)[:5]
    assert res.max_ratio["acceleration"] == pytest.approx(1.0, abs=1e-12)
    assert res.max_ratio["jerk"] == pytest.approx(1.0, abs=1e-12)
    up = rg.check_commands(q * (1 + 1e-7), dt, limits)
    assert up.counts == {"velocity": 0, "acceleration": 7 * 2 * (hold + 1), "jerk": 7 * 4 * r}
    assert keys(up) == reference(q * (1 + 1e-7), dt, limits)[0]
    # and with the published limits the same stream passes too (J is below them)
    assert rg.check_commands(q, dt, cl.panda_joint_limits()).ok


def test_initial_velocity_and_unchecked_kinds():
    q = np.ones((3, 1))
    lim = rg.JointCommandLimits(acceleration=np.array([1.0]), jerk=np.array([1.0]))
    r = rg.check_commands(q, 0.5, lim)  # from rest: a = [2 0 0], j = [4 -4 0]
    assert keys(r) == [(0, 0, "acceleration"), (0, 0, "jerk"), (1, 0, "jerk")]
    assert r.checked == {"velocity": False, "acceleration": True, "jerk": True}
    assert rg.check_commands(q, 0.5, lim, initial_velocity=np.array([1.0])).ok
    inf = rg.JointCommandLimits(velocity=np.array([INF, 1.0]))
    r = rg.check_commands(np.array([[100.0, 3.0]]), 0.01, inf)
    assert keys(r) == [(0, 1, "velocity")]
    assert rg.check_commands(np.zeros((0, 2)), 0.01, inf).ok  # no samples


def test_max_listed_keeps_the_counts():
    r = rg.check_commands(np.array([[5.0], [-5.0], [5.0]]), 1.0, rg.JointCommandLimits(velocity=np.array([1.0])),
                          settings=rg.CommandCheckSettings(max_listed=1))
    assert len(r.violations) == 1 and r.counts["velocity"] == 3 and r.truncated and r.total == 3
    assert "velocity=3" in repr(r) and "ok=False" in repr(r)


@pytest.mark.parametrize("case", range(12))
def test_random_streams_agree_with_numpy(case, seed):
    rng = np.random.default_rng(seed + case)
    T, n = int(rng.integers(1, 300)), int(rng.integers(1, 8))
    dt = float(10 ** rng.uniform(-3, -1))
    acc = np.cumsum(rng.normal(0, 2000 * dt, size=(T, n)), axis=0)  # a random walk in acceleration
    v0 = rng.normal(0, 0.3, n) if case % 2 else None
    q = (np.zeros(n) if v0 is None else v0) + np.cumsum(dt * acc, axis=0)
    _, values = reference(q, dt, rg.JointCommandLimits(), v0)

    def lim(kind):
        if rng.uniform() < 0.2:
            return None
        L = np.abs(values[kind]).max() * rng.uniform(0.3, 1.2, n) + 1e-9
        L[rng.uniform(size=n) < 0.15] = INF
        return L

    limits = rg.JointCommandLimits(velocity=lim("velocity"), acceleration=lim("acceleration"), jerk=lim("jerk"))
    r = rg.check_commands(q, dt, limits, initial_velocity=v0)
    expected, values = reference(q, dt, limits, v0)
    assert keys(r) == expected
    for kind in ("velocity", "acceleration", "jerk"):
        assert r.counts[kind] == sum(1 for e in expected if e[2] == kind)
        L = getattr(limits, kind)
        if L is None:
            assert not r.checked[kind] and r.max_ratio[kind] == 0.0
            continue
        ratio = np.where(np.isinf(L)[None, :], 0.0, np.abs(values[kind]) / L[None, :])
        assert r.max_ratio[kind] == pytest.approx(ratio.max(), rel=1e-15)
    for v in r.violations:
        assert v.value == values[rg.command_limit_kind_name(v.kind)][v.sample, v.joint]


def test_bad_input_is_a_value_error_naming_it():
    lim = one_joint(1, 1, 1)
    q = np.array([[0.1], [0.2]])
    with pytest.raises(ValueError, match=r"dt = 0 s: allowed are finite numbers > 0"):
        rg.check_commands(q, 0.0, lim)
    with pytest.raises(ValueError, match=r"qdot\[1, 0\] \(sample 1, joint 0\) is not finite"):
        rg.check_commands(np.array([[0.1], [np.nan]]), 0.1, lim)
    with pytest.raises(ValueError, match="velocity has 1 entries, expected 2"):
        rg.check_commands(np.zeros((2, 2)), 0.1, lim)
    with pytest.raises(ValueError, match="initial_velocity has 3 entries, expected 1"):
        rg.check_commands(q, 0.1, lim, initial_velocity=np.zeros(3))
    with pytest.raises(ValueError, match=r"jerk\[0\] = -1: allowed are numbers > 0, or \+inf"):
        rg.check_commands(q, 0.1, one_joint(1, 1, -1))
    with pytest.raises(ValueError, match="relative_tolerance = -1"):
        rg.check_commands(q, 0.1, lim, settings=rg.CommandCheckSettings(relative_tolerance=-1.0))
    with pytest.raises(ValueError, match=r"velocity\[0\] = nan"):
        rg.JointCommandLimits(velocity=np.array([np.nan])).validate(1)


def test_limits_are_plain_data_with_none_for_no_limit():
    lim = rg.JointCommandLimits(velocity=np.array([1.0, 2.0]))
    assert lim.acceleration is None and lim.jerk is None and not lim.empty()
    lim.jerk = np.array([5.0, 6.0])
    v = lim.velocity
    v[:] = -1.0  # a copy
    assert list(lim.velocity) == [1.0, 2.0]
    lim.velocity = None
    assert lim.velocity is None
    assert "jerk=[5, 6]" in repr(lim)
    assert rg.JointCommandLimits().empty()


# ---------------------------------------------------------------------- joint_limits.yaml


def moveit_yaml(joints, *, style=0):
    """A joint_limits.yaml as MoveIt Setup Assistant writes it, in one of a few equivalent styles (indent width,
    quoting, comments, number spelling): an independent writer of the layout the C++ reader parses.
    joints: {name: {"velocity": v or None, "acceleration": ..., "jerk": ...}}."""
    ind = ["  ", "    ", " "][style % 3]
    lines = ["# joint_limits.yaml", "default_velocity_scaling_factor: 0.1", "default_acceleration_scaling_factor: 0.1",
             "", "joint_limits:"]
    for name, lim in joints.items():
        key = [name, f'"{name}"', f"'{name}'"][style % 3]
        lines.append(f"{ind}{key}:" + ("  # a joint" if style % 2 else ""))
        lines.append(f"{ind * 2}has_position_limits: true")
        lines.append(f"{ind * 2}max_position: 2.8973")
        for kind in ("velocity", "acceleration", "jerk"):
            v = lim.get(kind)
            has = "true" if v is not None else "false"
            if style % 2:
                has = has.capitalize()
            lines.append(f"{ind * 2}has_{kind}_limits: {has}")
            if v is None:
                lines.append(f"{ind * 2}max_{kind}: 0")
            else:
                text = ".inf" if v == INF else (repr(float(v)) if style % 2 else f"{v:.17e}")
                lines.append(f"{ind * 2}max_{kind}: {text}" + ("   # units" if style == 1 else ""))
        lines.append("")
    return "\n".join(lines) + "\n"


@pytest.mark.parametrize("style", range(6))
def test_reader_agrees_with_a_writer_of_the_layout(style, seed):
    rng = np.random.default_rng(seed + style)
    n = int(rng.integers(1, 9))
    names = [f"arm_joint_{i}" for i in range(n)]
    joints = {}
    for name in names:
        joints[name] = {k: (None if rng.uniform() < 0.2 else (INF if rng.uniform() < 0.1 else float(rng.uniform(0.1, 1e4))))
                        for k in ("velocity", "acceleration", "jerk")}
    text = moveit_yaml(dict(reversed(list(joints.items()))), style=style)  # file order differs from names
    lim = rg.parse_joint_limits_yaml(text, names, "gen.yaml")
    for kind in ("velocity", "acceleration", "jerk"):
        want = [joints[nm][kind] for nm in names]
        got = getattr(lim, kind)
        if all(w is None for w in want):
            assert got is None, kind
        else:
            assert list(got) == [INF if w is None else w for w in want], kind


def test_panda_file_has_the_published_limits_and_ships_with_the_package():
    assert cl.PANDA_JOINT_LIMITS_FILE.is_file()
    assert cl.PANDA_JOINT_LIMITS_FILE.parent.parent == Path(rg.__file__).parent
    lim = cl.panda_joint_limits()
    assert list(lim.velocity) == PANDA_V
    assert list(lim.acceleration) == PANDA_A
    assert list(lim.jerk) == PANDA_J
    sub = cl.panda_joint_limits(["panda_joint7", "panda_joint2"])
    assert list(sub.jerk) == [10000, 3750]


def test_load_from_a_file_and_its_errors(tmp_path):
    f = tmp_path / "joint_limits.yaml"
    f.write_text("joint_limits:\n  a:\n    has_velocity_limits: true\n    max_velocity: 1.5\n"
                 "  gripper:\n    has_velocity_limits: true\n    max_velocity: '0.1'\n")
    with pytest.raises(ValueError, match=r"joint_limits.yaml:7: max_velocity of joint 'gripper' must be a number, "
                                         r"got \"0.1\" \(a quoted string"):
        rg.load_joint_limits_yaml(str(f), ["a"], allow_unlisted_joints=True)  # skipped joints are still read
    f.write_text("joint_limits:\n  a:\n    has_velocity_limits: true\n    max_velocity: 1.5\n"
                 "  gripper:\n    has_velocity_limits: false\n")
    with pytest.raises(ValueError, match=r":5: joint 'gripper' in the file is not among the joints 'a'"):
        rg.load_joint_limits_yaml(str(f), ["a"])
    assert list(rg.load_joint_limits_yaml(str(f), ["a"], allow_unlisted_joints=True).velocity) == [1.5]
    with pytest.raises(ValueError, match=r":1: no limits for joint 'b' under joint_limits"):
        rg.load_joint_limits_yaml(str(f), ["a", "b", "gripper"])
    with pytest.raises(ValueError, match="cannot open the joint limits file"):
        rg.load_joint_limits_yaml(str(tmp_path / "missing.yaml"), ["a"])


@pytest.mark.parametrize("text,message", [
    ("joint_limits:\n  a:\n    has_velocity_limits: true\n    max_velocity: [1]\n", r"<string>:4: the value is a flow"),
    ("joint_limits:\n  a:\n  - b\n", r"<string>:3: the key is a sequence"),
    ("joint_limits:\n  a:\n    has_jerk_limits: true\n    max_jerk: 1e3\n    max_jerk: 2e3\n",
     r"<string>:5: duplicate key 'max_jerk' \(first on line 4\)"),
    ("joint_limits:\n  a:\n    has_jerk_limits: on\n", r"<string>:3: has_jerk_limits of joint 'a' must be true or false"),
    ("joint_limits:\n  a:\n    max_acceleration: 3\n", r"<string>:3: joint 'a' has max_acceleration but no"),
    ("joint_limits:\n  a:\n    has_velocity_limits: true\n    max_velocity: 1\n    max_velocity_scaling: 1\n",
     r"<string>:5: unknown key 'max_velocity_scaling' for joint 'a'"),
    ("robot_limits:\n", r"<string>:1: unknown top-level key 'robot_limits'"),
    ("joint_limits:\n  a:\n   has_velocity_limits: true\n    max_velocity: 1\n", r"<string>:4: unexpected indentation"),
    ("joint_limits:\n  a: *anchor\n", r"<string>:2: the value is an anchor or alias"),
])
def test_reader_errors_have_line_numbers(text, message):
    with pytest.raises(ValueError, match=message):
        rg.parse_joint_limits_yaml(text, ["a"])


# ---------------------------------------------------------------------- rangeguard check-commands


@pytest.fixture(scope="module")
def run_log(tmp_path_factory):
    """S3/T1 with the strict method on the kinematic simulator, saved as rangeguard reproduce saves it."""
    from rangeguard.experiments.panda import run_trajectory, save_run_csv
    from rangeguard.scenarios import load_scenario

    out = tmp_path_factory.mktemp("check_commands")
    with pytest.warns(UserWarning, match="unlimited"):
        log = run_trajectory(load_scenario("S3"), "T1", "strict", "kinematic", steps=200)
    path = out / "runs" / "kinematic" / "S3_T1_strict.csv"
    save_run_csv(log, path)
    return path


def _csv_qdot(path):
    import csv

    with open(path) as fh:
        rows = list(csv.reader(fh))
    h = rows[0]
    cols = [h.index(f"qdot{i}") for i in range(1, 8)]
    return np.array([[float(r[c]) for c in cols] for r in rows[1:]])


def test_cli_on_a_run_log_reports_what_the_checker_finds(run_log, capsys):
    rc = main(["check-commands", str(run_log), "--limits", "panda", "--json", "--max-lines", "100000"])
    out = json.loads(capsys.readouterr().out)
    qdot = _csv_qdot(run_log)
    expected, _ = reference(qdot, 0.005, cl.panda_joint_limits())
    assert out["dt"] == 0.005 and out["dt_source"] == "scenario" and out["rows"] == 200
    assert out["joints"] == [f"panda_joint{i}" for i in range(1, 8)]
    assert [(v["sample"], v["joint"], v["kind"]) for v in out["violations"]] == \
        [(k, f"panda_joint{i + 1}", kind) for k, i, kind in expected]
    assert out["ok"] == (not expected)
    assert rc == (0 if not expected else 1)
    # the arm starts from rest at the first command: the step to it is an acceleration far above the limits
    assert expected and expected[0][0] == 0 and out["counts"]["acceleration"] > 0


def test_cli_text_report_and_generous_limits_pass(run_log, tmp_path, capsys):
    rc = main(["check-commands", str(run_log), "--limits", "panda", "--max-lines", "2"])
    text = capsys.readouterr().out
    assert rc == 1
    assert "dt = 0.005 s (from the scenario)" in text and "first 2 violations:" in text and "... " in text
    assert "acceleration" in text and "x its limit" in text
    f = tmp_path / "loose.yaml"
    f.write_text(moveit_yaml({f"panda_joint{i}": {"velocity": 100.0, "acceleration": 1e6, "jerk": 1e9}
                              for i in range(1, 8)}))
    rc = main(["check-commands", str(run_log), "--limits", str(f)])
    text = capsys.readouterr().out
    assert rc == 0, text
    assert text.strip().endswith("no violations")
    # held at 1 ms, as a 1 kHz controller receives the 200 Hz stream: 5 samples per row
    rc = main(["check-commands", str(run_log), "--limits", str(f), "--hold-period", "0.001", "--json"])
    out = json.loads(capsys.readouterr().out)
    assert out["samples"] == 5 * 200 and out["hold_period"] == 0.001


def test_cli_without_a_scenario_takes_dt_from_the_t_column(run_log, tmp_path, capsys):
    lone = tmp_path / "copied_run.csv"  # a name that identifies no scenario
    lone.write_text(run_log.read_text())
    rc = main(["check-commands", str(lone), "--limits", "panda", "--json"])
    out = json.loads(capsys.readouterr().out)
    assert rc == 1 and out["dt_source"] == "t column" and out["dt"] == pytest.approx(0.005, abs=1e-12)
    rc = main(["check-commands", str(lone), "--limits", str(tmp_path / "x.yaml")])
    assert rc == 2


@pytest.mark.parametrize("extra,message", [
    (["--limits", "nowhere.yaml"], "No such joint limits file"),
    (["--limits", "panda", "--joints", "a,b"], "--joints names 2 joints, the log has 7 qdot columns"),
    (["--limits", "panda", "--joints", "a,b,c,d,e,f,g"], "the log's joints a, b, c, d, e, f, g are not the Panda's"),
    (["--limits", "panda", "--dt", "0.004"], "the t column steps by 0.005 s on line 3, not by the period 0.004 s"),
    (["--limits", "panda", "--hold-period", "0.003"], "not an integer multiple of the hold period"),
    (["--limits", "panda", "--tolerance", "-1"], "expected a finite number >= 0"),
    (["--limits", "BAD"], "No such joint limits file"),
])
def test_cli_bad_input_is_one_line_and_exit_2(run_log, extra, message, capsys):
    try:
        rc = main(["check-commands", str(run_log), *extra])
    except SystemExit as exc:  # argparse's own errors (option values)
        rc = exc.code
    err = capsys.readouterr().err
    assert rc == 2, err
    assert message in err
    assert err.count("\n") == 1 and err.startswith("rangeguard check-commands: error:")


def test_cli_bad_limits_file_names_its_line(run_log, tmp_path, capsys):
    f = tmp_path / "joint_limits.yaml"
    f.write_text("joint_limits:\n  panda_joint1:\n    has_velocity_limits: true\n    max_velocity: fast\n")
    assert main(["check-commands", str(run_log), "--limits", str(f)]) == 2
    err = capsys.readouterr().err
    assert f"{f}:4: max_velocity of joint 'panda_joint1' must be a number, got 'fast'" in err


def test_cli_refuses_a_file_that_is_not_a_run_log(tmp_path, capsys):
    f = tmp_path / "S3_T1_x.csv"
    f.write_text("t,q1\n0,0\n")
    assert main(["check-commands", str(f), "--limits", "panda"]) == 2
    assert "no joint-velocity columns qdot1..qdotn" in capsys.readouterr().err
    assert main(["check-commands", str(tmp_path / "none.csv"), "--limits", "panda"]) == 2
    assert "No such run log" in capsys.readouterr().err


def test_hold_repeats_each_command():
    q = np.array([[1.0, 2.0], [3.0, 4.0]])
    assert cl.hold(q, 0.005, 0.001).shape == (10, 2)
    assert np.array_equal(cl.hold(q, 0.005, 0.001)[4:6], [[1.0, 2.0], [3.0, 4.0]])
    with pytest.raises(ValueError, match="not an integer multiple"):
        cl.hold(q, 0.005, 0.002)

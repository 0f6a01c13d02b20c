"""Singularity robustness: the filter's options compared (docs/singularity.md).

Options (all with the C++ SafetyFilter, mode range_space):

* ``off``        the paper's QP (SingularitySettings.damping = 0, the default);
* ``damped:λ``   damped execution: min ½‖u_exec − u_nom‖²_W + ½λ²‖q̇‖², u_exec = J q̇ certified;
* ``damped:λ:ε`` the same with the damping region ε: λ_i² = λ²(1 − (σ_i/ε)²) where σ_i < ε, 0 elsewhere;
* ``floor:σ``    the rank threshold as a bound on ‖J†‖: directions with σ ≤ σ_floor are outside the
                 range (RankSettings.absolute_tolerance = σ_floor), so ‖J†‖ ≤ 1/σ_floor.

Two benchmarks:

1. **Table II stress path** (``scenarios/stress.json``, see ``rangeguard table2``): the Panda joint
   path that stretches the elbow to σ_min ≈ 5e-5, open loop, W = I, |q̇_i| ≤ 0.5 rad/s, no barriers.
   Reported: tracking RMS ‖u_exec − u_nom‖ over all samples, over the benign ones (σ_min(J) ≥ 0.05)
   and over the near-singular ones, max |q̇|, solved steps, steps with FilterWarning.NearSingular
   (the default level 1e-3).
2. **Random near-singular closed loops**: the pybullet_data Panda and KUKA iiwa, one random joint
   locked (the 6-D pose Jacobian is 6 × 6), started at the most singular of 300 random
   configurations, constant task velocity (0.3 m/s toward a wall 3 cm ahead, 0.2 rad/s-scale random
   rotation), kinematic simulator q ← q + q̇ Δt (Δt = 5 ms), through SafeVelocityController.
   Reported: min h over all runs (h from forward kinematics at the simulated state), the executed
   certificate max_k (−ḣ_exec − κh) with ḣ_exec = ∂h/∂x J q̇ (≤ 0: the executed velocity satisfies
   the CBF row), max |q̇_i| / URDF limit, RMS ‖u_exec − u_nom‖ (the wall stops the translation in
   every option alike) and of its rotation rows ‖ω_exec − ω‖, and the steps with each warning.
   The option ``off`` runs twice: with the URDF limits (the default) and ``unlimited`` (the
   configuration without joint-rate limits).

``rangeguard singularity`` prints both tables as Markdown and writes singularity.json to --out.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
from typing import Any, Dict, List, Optional, Sequence

import numpy as np

__all__ = ["Option", "parse_options", "stress_comparison", "closed_loop_comparison", "run_singularity",
           "add_singularity_arguments"]

DEFAULT_OPTIONS = "off,damped:0.02,damped:0.05,damped:0.1,damped:0.05:0.05,damped:0.1:0.05,damped:0.1:0.1,floor:0.01"
#: Samples with σ_min(J) at least this count as benign (far from the singularity) in the stress table.
BENIGN_SIGMA = 0.05


class Option:
    """One filter option: kind off / damped / floor, with its parameter."""

    def __init__(self, kind: str, value: float = 0.0, limits: str = "urdf", region: float = 0.0):
        if kind not in ("off", "damped", "floor"):
            raise ValueError(f"unknown option kind {kind!r}; allowed: off, damped:<lambda>[:<region>], floor:<sigma>")
        if kind != "off" and not (value > 0 and math.isfinite(value)):
            raise ValueError(f"{kind}: the parameter must be a finite value > 0, got {value}")
        if not (region >= 0 and math.isfinite(region)) or (region > 0 and kind != "damped"):
            raise ValueError(f"a damping region (finite, >= 0) belongs to damped:<lambda>:<region> only, got {region}")
        self.kind, self.value, self.limits, self.region = kind, float(value), limits, float(region)

    @property
    def label(self) -> str:
        base = "off" if self.kind == "off" else f"{self.kind}:{self.value:g}"
        if self.region > 0:
            base += f":{self.region:g}"
        return base if self.limits == "urdf" else f"{base} ({self.limits})"

    def apply(self, settings) -> None:
        """Writes the option into a SafetyFilterSettings (in place)."""
        import rangeguard as rg

        # Explicit for every kind: a default ControllerSettings' filter is already damped
        # (DEFAULT_SINGULARITY_DAMPING), and off / floor mean no damping.
        g = settings.singularity
        g.damping = self.value if self.kind == "damped" else 0.0
        g.damping_region = self.region if self.kind == "damped" else 0.0
        settings.singularity = g
        if self.kind == "floor":
            settings.rank = rg.RankSettings(absolute_tolerance=self.value)


def parse_options(text: str) -> List[Option]:
    """"off,damped:0.05,damped:0.1:0.05,floor:0.01" -> [Option, ...]."""
    out = []
    for item in text.split(","):
        item = item.strip()
        if not item:
            continue
        kind, _, rest = item.partition(":")
        value, _, region = rest.partition(":")
        try:
            out.append(Option(kind, float(value) if value else 0.0, region=float(region) if region else 0.0))
        except ValueError as exc:
            raise argparse.ArgumentTypeError(str(exc)) from None
    if not out:
        raise argparse.ArgumentTypeError("no options given")
    return out


# ---------------------------------------------------------------------- 1. the Table II stress path
def stress_comparison(options: Sequence[Option], stride: int = 1) -> Dict[str, Any]:
    """The options on the Table II stress path, open loop (one row per option)."""
    import rangeguard as rg
    from rangeguard.experiments.stress import generate_samples, load_stress_spec

    spec = load_stress_spec()
    samples = generate_samples(spec, stride=stride)
    rows = {}
    for opt in options:
        s = rg.SafetyFilterSettings(task_dim=6, joint_dim=spec.n, weight=spec.weight,
                                    joint_velocity_limit=spec.joint_velocity_limit, dt=spec.dt)
        opt.apply(s)
        f = rg.SafetyFilter(s, [])
        nom_err, sigma, max_qd, solved, near, sig = [], [], 0.0, 0, 0, math.inf
        for i in range(len(samples.t)):
            out = f.filter(samples.J[i], samples.x[i], samples.u_nom[i])
            solved += int(out.status == rg.Status.Solved)
            nom_err.append(float(np.linalg.norm(np.asarray(out.u_exec) - samples.u_nom[i])))
            sigma.append(float(samples.singular_values[i, -1]))
            max_qd = max(max_qd, out.max_abs_qdot)
            near += int(bool(out.warnings & int(rg.FilterWarning.NearSingular)))
            sig = min(sig, out.sigma_range_min)
        ne, sv = np.asarray(nom_err), np.asarray(sigma)
        benign = sv >= BENIGN_SIGMA
        rows[opt.label] = dict(samples=len(samples.t), solved=solved, nominal_rms=float(np.sqrt(np.mean(ne**2))),
                               benign_samples=int(benign.sum()),
                               benign_rms=float(np.sqrt(np.mean(ne[benign] ** 2))) if benign.any() else 0.0,
                               near_rms=float(np.sqrt(np.mean(ne[~benign] ** 2))) if (~benign).any() else 0.0,
                               max_abs_qdot=max_qd, near_singular_steps=near, min_sigma_range=sig)
    return dict(path=spec.path, limit=float(np.max(spec.joint_velocity_limit)), rows=rows)


# ---------------------------------------------------------------------- 2. random near-singular loops
ARMS = {
    "panda": dict(urdf="pybullet_data:franka_panda/panda.urdf", frame="panda_grasptarget",
                  joints=[f"panda_joint{i}" for i in range(1, 8)],
                  fixed={"panda_finger_joint1": 0.02, "panda_finger_joint2": 0.02}),
    "iiwa": dict(urdf="pybullet_data:kuka_iiwa/model.urdf", frame="lbr_iiwa_link_7", joints=None, fixed=None),
}


def _robot(arm: str, locked: Optional[List[str]] = None):
    from rangeguard.robot import RobotModel

    a = ARMS[arm]
    return RobotModel(a["urdf"], joints=a["joints"], fixed_joint_positions=a["fixed"], locked_joints=locked)


def _controller(robot, frame: str, opt: Option, wall, dt: float, unlimited: bool = False):
    from rangeguard.robot import ControllerSettings, PoseTask, SafeVelocityController, VelocityLimitSource

    s = ControllerSettings()
    fs = s.filter
    fs.dt = dt
    opt.apply(fs)
    s.filter = fs
    s.gains = {"position": 1.0, "orientation": 1.0}
    if unlimited:
        s.velocity_limits = VelocityLimitSource.Unlimited
    task = PoseTask(frame, reference_rotation=np.eye(3), name="ee")
    # warn=False: the unlimited choice is the point of that variant (the table names it)
    return SafeVelocityController(robot, task, s, [wall] if wall is not None else [], warn=False)


def _cases(runs: int, seed: int, dt: float) -> List[Dict[str, Any]]:
    """Per arm, `runs` random cases: locked joint, the most singular of 300 random q, direction, ω."""
    rng = np.random.default_rng(seed)
    cases = []
    for arm in ARMS:
        names = list(_robot(arm).cpp.joint_names)
        for _ in range(runs):
            locked = names[int(rng.integers(len(names)))]
            robot = _robot(arm, [locked])
            probe = _controller(robot, ARMS[arm]["frame"], Option("off"), None, dt, unlimited=True)
            lo, hi = np.asarray(robot.lower_limits), np.asarray(robot.upper_limits)
            best, best_sigma = None, math.inf
            for _ in range(300):
                q = lo + (hi - lo) * rng.uniform(0.1, 0.9, size=lo.size)
                out = probe.step_nominal(q, np.zeros(6))
                if out.ok and out.filter.sigma_range_min < best_sigma:
                    best, best_sigma = q, out.filter.sigma_range_min
            d = rng.standard_normal(3)
            cases.append(dict(arm=arm, locked=locked, q0=best, sigma0=best_sigma, direction=d / np.linalg.norm(d),
                              omega=0.2 * rng.standard_normal(3)))
    return cases


def _closed_loop(case: Dict[str, Any], opt: Option, steps: int, dt: float, unlimited: bool) -> Dict[str, Any]:
    import rangeguard as rg

    arm = case["arm"]
    robot = _robot(arm, [case["locked"]])
    frame = ARMS[arm]["frame"]
    p0 = robot.frame_position(case["q0"], frame)
    n = -case["direction"]
    d = float(n @ p0) - 0.03
    kappa = 20.0
    wall = rg.HalfSpace(normal=n, d=d, kappa=kappa, offset=0, name="wall")
    ctrl = _controller(robot, frame, opt, wall, dt, unlimited)
    active = [i for i, name in enumerate(robot.cpp.joint_names) if name != case["locked"]]
    urdf = np.asarray(robot.velocity_limits)[active]
    u_nom = np.concatenate([0.3 * case["direction"], case["omega"]])
    q = np.array(case["q0"], float)
    res = dict(min_h=math.inf, certificate=-math.inf, max_ratio=0.0, max_qdot=0.0, err2=0.0, rot2=0.0, steps=0,
               failed=0, near=0, extreme=0)
    for _ in range(steps):
        out = ctrl.step_nominal(q, u_nom)
        if not out.ok:
            res["failed"] += 1
            break
        res["steps"] += 1
        h = float(n @ robot.frame_position(q, frame)) - d  # at the simulated state, from FK
        res["min_h"] = min(res["min_h"], h)
        f = out.filter
        res["certificate"] = max(res["certificate"], float(-f.hdot[0] - kappa * f.h[0]))
        qd = np.asarray(f.qdot)
        res["max_ratio"] = max(res["max_ratio"], float(np.max(np.abs(qd) / urdf)))
        res["max_qdot"] = max(res["max_qdot"], out.max_abs_qdot)
        res["err2"] += float(np.sum((np.asarray(f.u_exec) - u_nom) ** 2))
        res["rot2"] += float(np.sum((np.asarray(f.u_exec)[3:] - u_nom[3:]) ** 2))
        res["near"] += int(bool(out.warnings & int(rg.FilterWarning.NearSingular)))
        res["extreme"] += int(bool(out.warnings & int(rg.FilterWarning.JointRateExtreme)))
        q = q + dt * np.asarray(out.qdot)
    return res


def closed_loop_comparison(options: Sequence[Option], runs: int = 10, seed: int = 12, steps: int = 200,
                           dt: float = 0.005) -> Dict[str, Any]:
    """The options on random near-singular closed loops of both arms (one row per option)."""
    cases = _cases(runs, seed, dt)
    variants = [(Option("off", limits="unlimited"), True)] + [(o, False) for o in options]
    rows = {}
    for opt, unlimited in variants:
        rs = [_closed_loop(c, opt, steps, dt, unlimited) for c in cases]
        total = sum(r["steps"] for r in rs)
        rows[opt.label] = dict(
            runs=len(rs), steps=total, failed_runs=sum(r["failed"] > 0 for r in rs),
            min_h=min(r["min_h"] for r in rs),
            runs_below_1e4=sum(r["min_h"] < -1e-4 for r in rs),
            max_certificate=max(r["certificate"] for r in rs),
            max_qdot_over_urdf=max(r["max_ratio"] for r in rs),
            max_abs_qdot=max(r["max_qdot"] for r in rs),
            tracking_rms=math.sqrt(sum(r["err2"] for r in rs) / max(total, 1)),
            rotation_rms=math.sqrt(sum(r["rot2"] for r in rs) / max(total, 1)),
            near_singular_steps=sum(r["near"] for r in rs),
            joint_rate_extreme_steps=sum(r["extreme"] for r in rs))
    return dict(runs_per_arm=runs, seed=seed, steps=steps, dt=dt,
                min_sigma0=min(c["sigma0"] for c in cases), rows=rows)


# ---------------------------------------------------------------------- CLI
def _fmt(v) -> str:
    if isinstance(v, float):
        return f"{v:.3g}"
    return str(v)


def format_tables(result: Dict[str, Any]) -> str:
    lines = []
    s = result.get("stress")
    if s:
        lines += [f"Table II stress path ({s['rows'][next(iter(s['rows']))]['samples']} samples, "
                  f"|qdot_i| <= {s['limit']:g} rad/s, open loop, no barriers)", "",
                  f"| option | solved | tracking RMS | tracking RMS, sigma_min >= {BENIGN_SIGMA:g} "
                  f"({s['rows'][next(iter(s['rows']))]['benign_samples']} samples) | tracking RMS, below | "
                  "max abs qdot (rad/s) | NearSingular steps | min sigma_r |",
                  "|---|---|---|---|---|---|---|---|"]
        for k, r in s["rows"].items():
            lines.append(f"| {k} | {r['solved']}/{r['samples']} | {_fmt(r['nominal_rms'])} | {_fmt(r['benign_rms'])} | "
                         f"{_fmt(r['near_rms'])} | {_fmt(r['max_abs_qdot'])} | {r['near_singular_steps']} | "
                         f"{_fmt(r['min_sigma_range'])} |")
        lines.append("")
    c = result.get("closed_loop")
    if c:
        lines += [f"Random near-singular closed loops ({c['runs_per_arm']} per arm, Panda and iiwa, seed {c['seed']}, "
                  f"{c['steps']} steps of {c['dt']:g} s; min sigma_r at the starts {c['min_sigma0']:.2g})", "",
                  "| option | failed runs | min h (m) | runs with h < -1e-4 | executed certificate max | "
                  "max abs qdot / URDF | max abs qdot (rad/s) | tracking RMS | rotation tracking RMS | "
                  "NearSingular steps | JointRateExtreme steps |",
                  "|---|---|---|---|---|---|---|---|---|---|---|"]
        for k, r in c["rows"].items():
            lines.append(f"| {k} | {r['failed_runs']}/{r['runs']} | {_fmt(r['min_h'])} | {r['runs_below_1e4']} | "
                         f"{_fmt(r['max_certificate'])} | {_fmt(r['max_qdot_over_urdf'])} | {_fmt(r['max_abs_qdot'])} | "
                         f"{_fmt(r['tracking_rms'])} | {_fmt(r['rotation_rms'])} | {r['near_singular_steps']}/{r['steps']} | "
                         f"{r['joint_rate_extreme_steps']} |")
    return "\n".join(lines)


def add_singularity_arguments(p: argparse.ArgumentParser) -> None:
    from rangeguard.experiments.cliutil import positive_int

    p.add_argument("--options", type=parse_options, default=parse_options(DEFAULT_OPTIONS),
                   help=f"comma-separated options: off, damped:<lambda>[:<region>], floor:<sigma> (default {DEFAULT_OPTIONS})")
    p.add_argument("--runs", type=positive_int, default=10, help="random closed loops per arm (default 10)")
    p.add_argument("--steps", type=positive_int, default=200, help="steps per closed loop (default 200 = 1 s)")
    p.add_argument("--seed", type=int, default=12, help="seed of the random cases (default 12)")
    p.add_argument("--stride", type=positive_int, default=1, help="every stride-th stress sample (default 1: all 2400)")
    p.add_argument("--skip-stress", action="store_true", help="only the random closed loops")
    p.add_argument("--out", default="results", help="folder for singularity.json (default results/)")


def run_singularity(args: argparse.Namespace) -> int:
    result: Dict[str, Any] = {"options": [o.label for o in args.options]}
    if not args.skip_stress:
        result["stress"] = stress_comparison(args.options, stride=args.stride)
    result["closed_loop"] = closed_loop_comparison(args.options, runs=args.runs, seed=args.seed, steps=args.steps)
    print(format_tables(result))
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    with open(out / "singularity.json", "w") as fh:
        json.dump(result, fh, indent=1)
    print(f"\nwrote {out / 'singularity.json'}")
    return 0

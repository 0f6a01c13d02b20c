"""The paper's Example 1 (loss of CBF satisfaction after pseudoinverse execution) and
Example 2 (excessive CBF gain breaks sample-and-hold safety), both through SafetyFilter."""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np

import rangeguard as rg

__all__ = ["example1_result", "example2_runs", "save_example2_figure"]


def example1_result() -> dict:
    """Example 1: 1-DoF rotator at θ = π/4, J = (−1, 1)ᵀ, ∂h/∂x = (1, 0), α(h) = 0.1, u_nom = (0, 1).

    The barrier is the wall x₁ ≥ d with κ = 1 placed so that α(h) = κ h = 0.1 at the link tip
    x = (cos π/4, sin π/4). Returns the baseline (mode none) and proposed (range_space) results.
    """
    J = np.array([[-1.0], [1.0]])
    x = np.array([math.cos(math.pi / 4), math.sin(math.pi / 4)])
    alpha = 0.1
    wall = rg.HalfSpace(normal=np.array([1.0, 0.0]), d=x[0] - alpha, kappa=1.0, name="example1_wall")
    u_nom = np.array([0.0, 1.0])
    result = {"J": J[:, 0].tolist(), "dh_dx": [1.0, 0.0], "alpha": alpha, "u_nom": u_nom.tolist()}
    for key, mode in (("baseline", rg.FeasibilityMode.None_), ("proposed", rg.FeasibilityMode.RangeSpace)):
        f = rg.SafetyFilter(rg.SafetyFilterSettings(task_dim=2, joint_dim=1, mode=mode), [wall])
        out = f.filter(J, x, u_nom)
        # CBF condition ḣ + α(h) ≥ 0, evaluated with the optimizer's u and with the executed u.
        cbf_opt = float(out.u[0] + alpha)
        cbf_exec = float(out.hdot[0] + alpha)
        entry = {
            "mode": rg.feasibility_mode_name(mode),
            "status": rg.status_to_string(out.status),
            "u": out.u.tolist(),
            "qdot": out.qdot.tolist(),
            "u_exec": out.u_exec.tolist(),
            "cbf_margin_optimized": cbf_opt,
            "cbf_margin_executed": cbf_exec,
            "barrier_satisfied_executed": bool(cbf_exec >= -1e-12),
        }
        if key == "baseline":
            entry["u_hat"] = entry["u"]
        result[key] = entry
    return result


def example2_runs(
    kappas: Sequence[float] = (1.0, 15.0, 25.0, 40.0),
    dt: float = 0.05,
    radius: float = 0.20,
    delta: float = 0.02,
    steps: int = 60,
    u_nom: Sequence[float] = (-0.60, 0.0),
) -> dict:
    """Example 2 / Fig. 3: ẋ = u with sample-and-hold u(t) = u_k, circular obstacle at the
    origin, x₀ = (r + δ, 0). The filter knows Δt; gains above 1/Δt are accepted only through the
    explicit opt-out allow_kappa_above_sample_bound, since reproducing them is the point.

    h is evaluated from the sampled state, h_k = ‖x_k‖² − r², not taken from the filter output, and
    a run is ``safe`` only if h_k ≥ 0 at every sample *and* every filter step succeeded
    (``failed_steps`` counts the others; q̇ = 0 is applied on a failed step)."""
    for label, v in (("dt", dt), ("radius", radius), ("delta", delta)):
        if not math.isfinite(float(v)):
            raise ValueError(f"example2: {label} must be a finite number, got {v}")
    if not all(math.isfinite(float(k)) and float(k) > 0 for k in kappas) or len(kappas) == 0:
        raise ValueError(f"example2: kappa must be one or more finite numbers > 0, got {list(kappas)}")
    if dt <= 0 or radius <= 0 or int(steps) != steps or steps < 1:
        raise ValueError("example2 needs dt > 0, radius > 0 and steps >= 1")
    u_nom_v = np.asarray(u_nom, dtype=float)
    if not np.all(np.isfinite(u_nom_v)):
        raise ValueError(f"example2: u_nom must be finite, got {u_nom_v.tolist()}")
    J = np.eye(2)
    runs = []
    for kappa in kappas:
        above = kappa > 1.0 / dt
        settings = rg.SafetyFilterSettings(task_dim=2, joint_dim=2, dt=dt, allow_kappa_above_sample_bound=above)
        obstacle = rg.SphereObstacle(center=np.zeros(2), radius=radius, kappa=float(kappa), name="obstacle")
        f = rg.SafetyFilter(settings, [obstacle])
        x = np.array([radius + delta, 0.0])
        xs, hs, statuses, failed = [x.copy()], [], [], 0
        for _ in range(steps):
            hs.append(_h(x, radius))
            out = f.filter(J, x, u_nom_v)
            statuses.append(rg.status_to_string(out.status))
            if rg.is_success(out.status):
                x = x + dt * np.asarray(out.u_exec)
            else:  # a failed step certifies nothing; the robot is sent q̇ = 0
                failed += 1
            xs.append(x.copy())
        hs.append(_h(x, radius))
        min_h = float(min(hs)) if all(math.isfinite(h) for h in hs) else float("nan")
        runs.append(
            {
                "kappa": float(kappa),
                "kappa_above_bound": bool(above),
                "min_h": min_h,
                "safe": bool(failed == 0 and min_h >= 0.0),
                "failed_steps": int(failed),
                "statuses": sorted(set(statuses)),
                "h": hs,
                "x": [p.tolist() for p in xs],
            }
        )
    return {"dt": dt, "bound": 1.0 / dt, "radius": radius, "delta": delta, "steps": steps,
            "u_nom": u_nom_v.tolist(), "runs": runs}


def _h(x: np.ndarray, radius: float) -> float:
    """h = ‖x‖² − r² of Example 2's obstacle (NaN/inf when it overflows, never an exception)."""
    with np.errstate(over="ignore", invalid="ignore"):
        return float(np.dot(x, x) - np.float64(radius) * np.float64(radius))


def save_example2_figure(result: dict, path) -> None:
    """Fig. 3-style PNG: h over time per κ (left) and the position x₁ over time (right)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    dt = result["dt"]
    fig, (ax_h, ax_x) = plt.subplots(1, 2, figsize=(10, 3.8))
    for run in result["runs"]:
        t = np.arange(len(run["h"])) * dt
        label = f"κ = {run['kappa']:g}" + (" (> 1/Δt)" if run["kappa_above_bound"] else "")
        ax_h.plot(t, run["h"], marker=".", ms=3, label=label)
        xs = np.asarray(run["x"])
        ax_x.plot(np.arange(len(xs)) * dt, xs[:, 0], marker=".", ms=3, label=label)
    ax_h.axhline(0.0, color="k", lw=0.8)
    ax_h.set(xlabel="time [s]", ylabel="h(x) = ‖x‖² − r²", title=f"Barrier, Δt = {dt:g} s (1/Δt = {1 / dt:g})")
    ax_x.axhline(result["radius"], color="k", lw=0.8, ls="--", label="obstacle boundary r")
    ax_x.set(xlabel="time [s]", ylabel="x₁ [m]", title="Trajectory (x₂ stays 0)")
    ax_h.legend(fontsize=8)
    ax_x.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)

"""rangeguard: a task-space CBF safety filter for velocity-driven (underactuated) robot arms.

The filtered task velocity is kept in range(J), so that what the QP certifies is what the
robot executes after q̇ = J†u. Everything here is the C++ core (module ``rangeguard._core``)
under its C++ names; numpy arrays in and out.

Task models, simulators and experiments live in submodules (``rangeguard.robot``,
``rangeguard.tasks``, ``rangeguard.sim``, ``rangeguard.experiments``) and are imported on demand.
"""

from ._core import (
    Barrier,
    FeasibilityMode,
    FilterOutput,
    FilterSettings,
    GeneralInequality,
    HalfSpace,
    JointSpaceFilter,
    JointSpaceFilterSettings,
    QpProblem,
    QpResult,
    QpSettings,
    QpSolver,
    RangeBasis,
    RankSettings,
    RelaxedEquality,
    SafetyFilter,
    SafetyFilterSettings,
    SphereObstacle,
    Status,
    __version__,
    all_statuses,
    feasibility_mode,
    feasibility_mode_name,
    is_success,
    se3,
    solve_qp,
    status_to_string,
)

__all__ = [
    "Barrier",
    "FeasibilityMode",
    "FilterOutput",
    "FilterSettings",
    "GeneralInequality",
    "HalfSpace",
    "JointSpaceFilter",
    "JointSpaceFilterSettings",
    "QpProblem",
    "QpResult",
    "QpSettings",
    "QpSolver",
    "RangeBasis",
    "RankSettings",
    "RelaxedEquality",
    "SafetyFilter",
    "SafetyFilterSettings",
    "SphereObstacle",
    "Status",
    "__version__",
    "all_statuses",
    "feasibility_mode",
    "feasibility_mode_name",
    "is_success",
    "se3",
    "solve_qp",
    "status_to_string",
]

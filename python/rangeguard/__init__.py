"""rangeguard: a task-space CBF safety filter for velocity-driven (underactuated) robot arms.

The filtered task velocity is kept in range(J), so that what the QP certifies is what the
robot executes after q̇ = J†u. Everything here is the C++ core (module ``rangeguard._core``)
under its C++ names; numpy arrays in and out.

Task models, simulators and experiments live in submodules (``rangeguard.robot``,
``rangeguard.tasks``, ``rangeguard.sim``, ``rangeguard.experiments``) and are imported on demand.
"""

from ._core import (
    Barrier,
    Decomposition,
    FeasibilityMode,
    FilterOutput,
    FilterSettings,
    FilterWarning,
    GeneralInequality,
    HalfSpace,
    InfeasibleResponse,
    InputError,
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
    SingularitySettings,
    SphereObstacle,
    Status,
    __version__,
    all_input_errors,
    all_statuses,
    decomposition,
    describe_input_error,
    feasibility_mode,
    feasibility_mode_name,
    infeasible_response,
    infeasible_response_name,
    input_error_to_string,
    is_success,
    se3,
    solve_qp,
    status_to_string,
)

__all__ = [
    "Barrier",
    "Decomposition",
    "FeasibilityMode",
    "FilterOutput",
    "FilterSettings",
    "FilterWarning",
    "GeneralInequality",
    "HalfSpace",
    "InfeasibleResponse",
    "InputError",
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
    "SingularitySettings",
    "SphereObstacle",
    "Status",
    "__version__",
    "all_input_errors",
    "all_statuses",
    "decomposition",
    "describe_input_error",
    "feasibility_mode",
    "feasibility_mode_name",
    "infeasible_response",
    "infeasible_response_name",
    "input_error_to_string",
    "is_success",
    "se3",
    "solve_qp",
    "status_to_string",
]

# Barriers on the configuration q (joint position limits, link spheres against spheres, walls and
# boxes, self-collision pairs; docs/robot_layer.md). The robot layer itself: rangeguard.robot.
from ._core import (  # noqa: E402
    ConfigurationBarrier,
    ConfigurationBarrierSet,
    JointPositionLimits,
    LinkSphere,
    LinkSphereBox,
    LinkSphereHalfSpace,
    LinkSphereObstacle,
    LinkSpherePair,
)

__all__ += [
    "ConfigurationBarrier",
    "ConfigurationBarrierSet",
    "JointPositionLimits",
    "LinkSphere",
    "LinkSphereBox",
    "LinkSphereHalfSpace",
    "LinkSphereObstacle",
    "LinkSpherePair",
]

# Joint velocity, acceleration and jerk limits of a command stream as data (MoveIt's joint_limits.yaml
# layout) and the offline command checker (docs/command_limits.md); the Panda's published limits and the
# run-log reader: rangeguard.command_limits.
from ._core import (  # noqa: E402
    CommandCheckResult,
    CommandCheckSettings,
    CommandLimitKind,
    CommandViolation,
    JointCommandLimits,
    all_command_limit_kinds,
    check_commands,
    command_limit_kind,
    command_limit_kind_name,
    load_joint_limits_yaml,
    parse_joint_limits_yaml,
)

__all__ += [
    "CommandCheckResult",
    "CommandCheckSettings",
    "CommandLimitKind",
    "CommandViolation",
    "JointCommandLimits",
    "all_command_limit_kinds",
    "check_commands",
    "command_limit_kind",
    "command_limit_kind_name",
    "load_joint_limits_yaml",
    "parse_joint_limits_yaml",
]

"""The teleoperation controller: one tick = freshest skeleton frame in, one safe joint command out.

Per tick (default 100 Hz, NAO's DCM period): take the freshest skeleton frame (older ones are
dropped, as the seed's queue of one did), retarget it (:class:`naoteleop.retarget.Retargeter`),
move each arm target to the closest point the arm can reach (:meth:`Controller.reachable`), run
the static balance on the legs (:class:`naoteleop.balance.Balancer`) and one IK step on each arm
(:func:`naoteleop.ik.step`, the seed's law with the target velocity fed forward), and pass the
result through the safety layer. A chain whose joints were not tracked in a frame keeps its
previous target; before the clip starts the robot moves (slowly) to the first frame's posture.

Safety is the controller's, not the backend's:

* every command is finite, inside the joint limits and within ``velocity_fraction`` of each
  joint's velocity limit (a rate limit against the previous command); L/RHipYawPitch are equal;
* tracking loss (no valid frame) holds the last posture; after ``loss_timeout_s`` the robot eases
  to the safe posture (StandInit, double support) until tracking comes back;
* :func:`run` wakes the robot before reading the posture it starts from, and always ends by
  easing to the safe posture, whatever stopped it (end of input, Ctrl-C, a backend error): on
  one foot the balance first puts the other foot down; on a robot that can fall the balance then
  keeps holding the legs while the rest eases to StandInit; then it closes the backend (a real
  robot then rests). Every phase moves the robot through one :func:`drive` step.
* the run log streams to ``RunOptions.log_dir`` (:class:`naoteleop.runlog.RunLogWriter`): the
  memory a run needs does not grow with its length.

Modules: :mod:`~naoteleop.controller.config` (the options, solvers, presets),
:mod:`~naoteleop.controller.tick` (:class:`Controller`), :mod:`~naoteleop.controller.watch` (falls,
lifts, metrics) and :mod:`~naoteleop.controller.loop` (:func:`run`, :func:`drive`);
every name is importable from here.

Gains: :data:`PRESETS` keep the seed's K (10 /s, and 3 /s for the low-gain set) with the damping
k = 0.01 m; README.md ("Gains") says why, with the measurements.
"""

from naoteleop.controller.config import (
    ARM_CHAINS,
    JOINT_NAMES,
    LEG_CHAINS,
    PRESETS,
    ROBOT_SOLVER,
    SAFE_POSTURE,
    SOLVERS,
    ControllerConfig,
    Solver,
    TickInfo,
    check_solver,
    own_solver,
    preset,
)
from naoteleop.controller.loop import (
    MEASURED_LIMIT_TOLERANCE_RAD,
    FrameFeed,
    Pacer,
    RunOptions,
    TickEvent,
    drive,
    plans_arms,
    run,
    stop_safely,
)
from naoteleop.controller.tick import (
    ARM_SLOW_MARGIN_M,
    ARM_SLOW_TILT_RAD,
    MAX_LEAD_S,
    NAN3,
    REACH_BASIN_COST_M,
    REACH_FLIP_RAD,
    REACH_PULL_APART_RAD,
    REACH_PULL_ERROR_M,
    REACH_PULL_GAP_M,
    REACH_PULL_RAMP_M,
    Controller,
    arm_speed_scale,
)
from naoteleop.controller.watch import (
    FALL_TILT_DEG,
    FALL_TORSO_HEIGHT_M,
    FallWatch,
    continuous_start,
    fall_reason,
    run_metrics,
    violations,
)

__all__ = [
    "ARM_CHAINS",
    "ARM_SLOW_MARGIN_M",
    "ARM_SLOW_TILT_RAD",
    "FALL_TILT_DEG",
    "FALL_TORSO_HEIGHT_M",
    "JOINT_NAMES",
    "LEG_CHAINS",
    "MAX_LEAD_S",
    "MEASURED_LIMIT_TOLERANCE_RAD",
    "NAN3",
    "PRESETS",
    "REACH_BASIN_COST_M",
    "REACH_FLIP_RAD",
    "REACH_PULL_APART_RAD",
    "REACH_PULL_ERROR_M",
    "REACH_PULL_GAP_M",
    "REACH_PULL_RAMP_M",
    "ROBOT_SOLVER",
    "SAFE_POSTURE",
    "SOLVERS",
    "Controller",
    "ControllerConfig",
    "FallWatch",
    "FrameFeed",
    "Pacer",
    "RunOptions",
    "Solver",
    "TickEvent",
    "TickInfo",
    "arm_speed_scale",
    "check_solver",
    "continuous_start",
    "drive",
    "fall_reason",
    "own_solver",
    "plans_arms",
    "preset",
    "run",
    "run_metrics",
    "stop_safely",
    "violations",
]

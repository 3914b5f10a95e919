"""Position inverse kinematics of one NAO chain, two ways behind one interface.

* ``"matrix"``: homogeneous-matrix FK, geometric translation Jacobian, Moore-Penrose
  pseudo-inverse (seed eq. 2.29; what NAOqi's ALMath does), its singular values damped relative
  to the largest (:data:`MATRIX_DAMPING_RATIO`, 5 %: smooth near singularities; 0 = the pure law).
* ``"dq"``: the seed's Algorithm 1: translation error from DQRobotics dual quaternions
  (t = 2 D(x) P(x)^*), DQRobotics' translation Jacobian, damped pseudo-inverse
  ``J^T (J J^T + k^2 I)^-1`` with damping ``k``.

Two entry points, both pure functions of (chain, configuration, target, options):

* :func:`step`: one control step of the seed's law ``q <- q + dt J^+ (v_d + K e)`` (eq. 2.33 with
  the feed-forward target velocity ``v_d``, which the seed set to zero), for a controller tick.
* :func:`solve`: iterate to convergence, for offline use and checks; an unreachable target gives
  the closest reachable point it finds (``converged=False``).

Every returned configuration is inside the joint limits and finite. Joints may be held fixed
(``fixed={"LHipYawPitch": value}``: L/RHipYawPitch are one motor, so a leg solve can take the
other leg's value as given).

Notes on the seed's Algorithm 1: its line 7 tests ``norm(t_e) < threshold`` where the text (and
any working controller) means ``>``, and its line 6 writes the error as ``x - x_d`` where the text
has ``t_d - t``; here the error is ``target - position`` and a step is skipped below the threshold.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from functools import cache
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike

from naoteleop import kinematics, nao
from naoteleop.errors import InvalidInputError, UnknownNameError
from naoteleop.nao import FloatArray

Method = Literal["dq", "matrix"]
SOLVERS: tuple[Method, ...] = ("dq", "matrix")

# The seed's presets for the control law (section 4): gain K and damping k.
DEFAULT_GAIN = 10.0  # K [1/s]
DEFAULT_DAMPING = 0.01  # k [m]; with k^2 = 1e-4 m^2 the damping only matters near singularities
DEFAULT_DT = 0.01  # [s], NAO's DCM period


@dataclass(frozen=True)
class IKResult:
    """Outcome of :func:`solve`.

    Attributes:
        q: (n,) joint angles [rad], inside the limits.
        position: (3,) effector position reached, torso frame [m].
        error_m: distance from ``position`` to the target [m].
        iterations: iterations run.
        converged: ``error_m <= tolerance_m``.
    """

    q: FloatArray
    position: FloatArray
    error_m: float
    iterations: int
    converged: bool


@cache
def _bounds(chain_name: str) -> tuple[FloatArray, FloatArray]:
    """Cached (lower, upper) limits of a chain, made read-only so the cache cannot be corrupted."""
    lower, upper = nao.limits(chain_name)
    lower.flags.writeable = False
    upper.flags.writeable = False
    return lower, upper


@cache
def _bound_lists(chain_name: str) -> tuple[list[float], list[float]]:
    lower, upper = _bounds(chain_name)
    return lower.tolist(), upper.tolist()


def check_solver(method: str) -> Method:
    """``method`` if it is one of :data:`SOLVERS`, else :class:`UnknownNameError` listing them."""
    if method not in SOLVERS:
        raise UnknownNameError("IK solver", method, SOLVERS)
    return method


def check_target(chain_name: str, target_xyz: ArrayLike) -> FloatArray:
    """``target_xyz`` as a new (3,) float array; raises :class:`InvalidInputError` if it is not."""
    target = np.array(target_xyz, dtype=float)
    if target.shape == (3,) and math.isfinite(target @ target):
        return target
    target = target.reshape(-1)
    if target.shape != (3,):
        raise InvalidInputError(
            f"{chain_name}: target must be (x, y, z) [m], got shape {np.shape(target_xyz)}"
        )
    if not np.all(np.isfinite(target)):
        raise InvalidInputError(f"{chain_name}: target is not finite: {target.tolist()}")
    return target


def default_start(chain_name: str) -> FloatArray:
    """(n,) the fixed start of :func:`solve`: NAO's StandInit posture for the chain (inside limits)."""
    lower, upper = nao.limits(chain_name)
    q = np.array([nao.STAND_INIT.get(name, 0.0) for name in nao.joint_names(chain_name)])
    return np.clip(q, lower, upper)


@cache
def _joint_index(chain_name: str) -> dict[str, int]:
    return {name: i for i, name in enumerate(nao.joint_names(chain_name))}


@cache
def _fixed_mask(chain_name: str, fixed_names: tuple[str, ...]) -> FloatArray:
    """Cached, read-only free mask (1 = free, 0 = held) for one set of held joints."""
    names = nao.joint_names(chain_name)
    mask = np.ones(len(names))
    for name in fixed_names:
        if name not in names:
            raise UnknownNameError(f"joint of {chain_name}", name, names)
        mask[names.index(name)] = 0.0
    mask.flags.writeable = False
    return mask


def _free_mask(chain_name: str, fixed: Mapping[str, float] | None) -> FloatArray:
    if not fixed:
        return np.ones(len(nao.joint_names(chain_name)))
    return _fixed_mask(chain_name, tuple(fixed))


def _apply_fixed(chain_name: str, q: FloatArray, fixed: Mapping[str, float] | None) -> FloatArray:
    if not fixed:
        return q
    index = _joint_index(chain_name)
    out = q.copy()
    for name, value in fixed.items():
        if name not in index:
            raise UnknownNameError(f"joint of {chain_name}", name, tuple(index))
        if not np.isfinite(value):
            raise InvalidInputError(f"{chain_name}: fixed value of {name} is not finite: {value}")
        out[index[name]] = float(value)
    return out


def position_and_jacobian(chain_name: str, q: FloatArray, method: Method) -> tuple[FloatArray, FloatArray]:
    """((3,) effector position, (3, n) translation Jacobian) in the torso frame by ``method``."""
    if method == "dq":
        robot = kinematics.dq_robot(chain_name)
        x = robot.fkm(q)
        J = kinematics.dq_translation_jacobian_of(robot.pose_jacobian(q), x)
        return x.translation().vec3(), J[1:4]
    frames = kinematics.joint_frames(chain_name, q)
    p = frames[-1, :3, 3]
    z = frames[:-1, :3, 2]  # joint axes
    r = p - frames[:-1, :3, 3]  # joint origins -> effector
    J = np.empty((3, z.shape[0]))  # z x r per component: np.cross's arithmetic, less overhead
    J[0] = z[:, 1] * r[:, 2] - z[:, 2] * r[:, 1]
    J[1] = z[:, 2] * r[:, 0] - z[:, 0] * r[:, 2]
    J[2] = z[:, 0] * r[:, 1] - z[:, 1] * r[:, 0]
    return p, J


def _damped_pinv_times(
    J: FloatArray, v: FloatArray | tuple[float, float, float], damping: float
) -> FloatArray:
    """``J^T (J J^T + k^2 I)^-1 v`` for a (3, n) J and a (3,) v (an array or three floats): the
    one damped law of the ``"dq"`` method.

    The 3x3 system is solved by Cramer's rule on Python floats: for one 3x3 system that is about
    7x cheaper than ``numpy.linalg.solve``'s call overhead, and ``k^2 > 0`` keeps it regular.
    """
    (a, b, c), (_, e, f), (_, _, i) = (J @ J.T).tolist()  # symmetric: d = b, g = c, h = f
    k2 = damping * damping
    a, e, i = a + k2, e + k2, i + k2
    x, y, z = v.tolist() if isinstance(v, np.ndarray) else v
    co0, co1, co2 = e * i - f * f, f * c - b * i, b * f - e * c
    det = a * co0 + b * co1 + c * co2
    if det == 0.0:  # only with damping = 0 at a singularity
        return np.asarray(np.linalg.pinv(J) @ np.asarray(v, dtype=float))
    w = (
        (co0 * x + co1 * y + co2 * z) / det,
        (co1 * x + (a * i - c * c) * y + (c * b - a * f) * z) / det,
        (co2 * x + (b * c - a * f) * y + (a * e - b * b) * z) / det,
    )
    return np.asarray(np.array(w) @ J)


MATRIX_DAMPING_RATIO = 5e-2
"""The ``"matrix"`` law's regularisation: each singular value s of J is inverted as
``s / (s^2 + (r s_max)^2)`` with this ratio ``r`` (a damping relative to J's largest singular
value ``s_max``), not ``1 / s``. That is the Moore-Penrose inverse within 1 % for s > 10 r s_max
(the relative difference is ``1 / (1 + (s / (r s_max))^2)``), and near a singularity it goes
smoothly to 0 (at most ``1 / (2 r s_max)``) instead of growing without bound. 5 %: about the
dq law's k = 0.01 m against an arm's s_max of 0.2 m; with 1 % the matrix arm chattered between
two postures near a singularity on CMU 131_01 (2 rad steps clipped by the safety layer, right
arm RMS 103 mm against the reference, 38 mm with 5 %). Before, singular
values below 1 % of the largest were dropped (numpy's ``rcond = 1e-2``): the 100 Hz step jumped
(from 1/s = 100 / s_max to 0) when one crossed 1 %. ``0`` selects the seed's pure Moore-Penrose
inverse (``numpy.linalg.pinv``: only numerical zeros dropped)."""


def _moore_penrose_times(J: FloatArray, v: FloatArray, ratio: float | None = None) -> FloatArray:
    """``J^+ v`` of the ``"matrix"`` law: the singular-value-damped inverse of
    :data:`MATRIX_DAMPING_RATIO` (``ratio`` = another; 0: the pure Moore-Penrose inverse)."""
    r = MATRIX_DAMPING_RATIO if ratio is None else ratio
    if r == 0.0:
        return np.asarray(np.linalg.pinv(J) @ v)
    U, S, Vt = np.linalg.svd(J, full_matrices=False)
    if S[0] == 0.0:
        return np.zeros(J.shape[1])
    inverse = S / (S * S + (r * S[0]) ** 2)
    return np.asarray(Vt.T @ (inverse * (U.T @ v)))


def _delta(
    method: Method, J: FloatArray, v: FloatArray, damping: float, ratio: float | None = None
) -> FloatArray:
    if method == "dq":
        return _damped_pinv_times(J, v, damping)
    return _moore_penrose_times(J, v, ratio)


def step(
    chain_name: str,
    q: ArrayLike,
    target_xyz: ArrayLike,
    method: Method = "dq",
    *,
    gain: float = DEFAULT_GAIN,
    damping: float = DEFAULT_DAMPING,
    dt: float = DEFAULT_DT,
    target_velocity: ArrayLike | None = None,
    fixed: Mapping[str, float] | None = None,
    threshold_m: float = 0.0,
    pinv_ratio: float | None = None,
) -> FloatArray:
    """One control step: ``q + dt J^+ (v_d + K (target - p(q)))``, clipped to the joint limits.

    Args:
        chain_name: ``"LArm"``, ``"RArm"``, ``"LLeg"`` or ``"RLeg"``.
        q: (n,) current joint angles [rad].
        target_xyz: (3,) desired effector position in the torso frame [m].
        method: ``"dq"`` (damped pseudo-inverse) or ``"matrix"`` (Moore-Penrose).
        gain: K [1/s].
        damping: k [m] of the damped pseudo-inverse (``"dq"`` only).
        dt: control period [s].
        target_velocity: (3,) feed-forward target velocity v_d [m/s]; ``None`` = 0 (the seed).
        fixed: {joint name: angle} held at that value and left out of the Jacobian.
        threshold_m: no motion while the error is below this (the seed's threshold).
        pinv_ratio: the ``"matrix"`` law's singular-value damping ratio (``None`` =
            :data:`MATRIX_DAMPING_RATIO`; 0 = the seed's pure Moore-Penrose inverse).

    A joint at a limit that the step would push further out is taken out of the Jacobian for
    this step, so that the other joints take up the motion instead of the step being lost to the
    clip.

    Returns:
        (n,) new joint angles [rad], a new array, finite and inside the limits.
    """
    check_solver(method)
    q_arr = _apply_fixed(chain_name, kinematics.check_q(chain_name, q), fixed)
    target = check_target(chain_name, target_xyz)
    lower, upper = _bounds(chain_name)
    # one pass over Python floats: strictly inside every limit? (much cheaper than numpy's
    # reductions on five elements; q_arr is finite here, so comparisons are exact)
    inside = all(lo < v < hi for v, lo, hi in zip(q_arr.tolist(), *_bound_lists(chain_name), strict=True))
    if not inside:
        q_arr = np.minimum(np.maximum(q_arr, lower), upper)
    at_limit = not inside
    p, J = position_and_jacobian(chain_name, q_arr, method)
    if method == "dq" and not fixed and not at_limit:
        # the common case on 3-vectors of Python floats (numpy's per-call overhead dominates)
        (tx, ty, tz), (px, py, pz) = target.tolist(), p.tolist()
        ex, ey, ez = tx - px, ty - py, tz - pz
        if threshold_m > 0.0 and ex * ex + ey * ey + ez * ez < threshold_m * threshold_m:
            return q_arr
        vx, vy, vz = gain * ex, gain * ey, gain * ez
        if target_velocity is not None:
            fx, fy, fz = check_target(chain_name, target_velocity).tolist()
            vx, vy, vz = vx + fx, vy + fy, vz + fz
        q_new = q_arr + dt * _damped_pinv_times(J, (vx, vy, vz), damping)
        if not math.isfinite(q_new @ q_new):
            return q_arr
        return np.minimum(np.maximum(q_new, lower), upper)
    error = target - p
    if threshold_m > 0.0 and float(error @ error) < threshold_m * threshold_m:
        return q_arr
    v = gain * error
    if target_velocity is not None:
        v = v + check_target(chain_name, target_velocity)
    if fixed or at_limit:
        free = _free_mask(chain_name, fixed)
        delta = _delta(method, J * free, v, damping, pinv_ratio) * free
        if at_limit:  # joints held by a limit leave the Jacobian, the others take up the motion
            pushing_out = ((q_arr <= lower) & (delta < 0)) | ((q_arr >= upper) & (delta > 0))
            if np.any(pushing_out):
                free = free * ~pushing_out
                delta = _delta(method, J * free, v, damping, pinv_ratio) * free
    else:
        delta = _delta(method, J, v, damping, pinv_ratio)
    q_new = q_arr + dt * delta
    if not math.isfinite(q_new @ q_new):  # a singular Moore-Penrose step: stay put
        return q_arr
    return np.minimum(np.maximum(q_new, lower), upper)


def _restart_starts(chain_name: str, count: int) -> list[FloatArray]:
    """``count`` deterministic, well-spread starts inside the limits (a Halton sequence)."""
    lower, upper = nao.limits(chain_name)
    primes = (2, 3, 5, 7, 11, 13)
    starts = []
    for k in range(1, count + 1):
        u = np.empty(len(lower))
        for j in range(len(lower)):
            f, x, i = 1.0, 0.0, k
            while i > 0:
                f /= primes[j]
                x += f * (i % primes[j])
                i //= primes[j]
            u[j] = x
        starts.append(lower + (0.05 + 0.9 * u) * (upper - lower))
    return starts


def _iterate(
    chain_name: str,
    target: FloatArray,
    q: FloatArray,
    method: Method,
    free: FloatArray,
    tolerance_m: float,
    max_iterations: int,
    damping: float,
    max_step_rad: float,
) -> IKResult:
    # Small-vector bookkeeping (limits, finiteness, step size) is done on Python floats: for
    # 5-6 joints that is several times cheaper than numpy's reductions.
    lower, upper = _bounds(chain_name)
    lower_list, upper_list = _bound_lists(chain_name)
    p, J = position_and_jacobian(chain_name, q, method)
    error = target - p
    best_q, best_p, best_err = q, p, math.sqrt(float(error @ error))
    iterations = 0
    stalled = 0
    while best_err > tolerance_m and iterations < max_iterations and stalled < STALL_ITERATIONS:
        iterations += 1
        active = free
        q_list = q.tolist()
        for _ in range(2):
            dq = _delta(method, J * active, error, damping) * active
            dq_list = dq.tolist()
            pushing_out = [
                a > 0.0 and ((v <= lo and d < 0.0) or (v >= hi and d > 0.0))
                for v, d, lo, hi, a in zip(
                    q_list, dq_list, lower_list, upper_list, active.tolist(), strict=True
                )
            ]
            if not any(pushing_out):
                break
            active = active * ~np.array(pushing_out)
        if not math.isfinite(sum(dq_list)):  # max() would not see a NaN; a sum does
            break
        largest = max(abs(d) for d in dq_list)
        if largest > max_step_rad:
            dq = dq * (max_step_rad / largest)
        q = np.minimum(np.maximum(q + dq, lower), upper)
        p, J = position_and_jacobian(chain_name, q, method)
        error = target - p
        err = math.sqrt(float(error @ error))
        stalled = stalled + 1 if err > best_err - STALL_PROGRESS_M else 0
        if err < best_err:
            best_q, best_p, best_err = q, p, err
    return IKResult(
        q=best_q.copy(),
        position=np.array(best_p, dtype=float),
        error_m=best_err,
        iterations=iterations,
        converged=best_err <= tolerance_m,
    )


STALL_ITERATIONS = 4
STALL_PROGRESS_M = 1e-7
""":func:`solve` stops a start after this many iterations in a row that gained less than this
(a target out of reach, or a minimum against the limits): more iterations would not help."""

SOLVE_OPTIONS: tuple[str, ...] = (
    "q0", "method", "tolerance_m", "max_iterations", "damping", "max_step_rad", "fixed", "restarts",
)  # fmt: skip


def solve(
    chain_name: str,
    target_xyz: ArrayLike,
    q0: ArrayLike | None = None,
    method: Method = "dq",
    *,
    tolerance_m: float = 1e-4,
    max_iterations: int = 300,
    damping: float = DEFAULT_DAMPING,
    max_step_rad: float = 0.3,
    fixed: Mapping[str, float] | None = None,
    restarts: int = 4,
    **unknown: Any,
) -> IKResult:
    """Iterate the chosen law (full steps, ``dt K = 1``) until the effector is within
    ``tolerance_m`` of the target, or the iterations run out.

    Joints that sit at a limit and would be pushed past it are taken out of the Jacobian for that
    iteration (a clamped least-squares step), so that the other joints take up the motion. Each
    iteration's largest joint change is capped at ``max_step_rad``. If the start does not
    converge (a local minimum against the limits, or a target out of reach), up to ``restarts``
    more starts spread over the joint space are tried and the closest result is returned, so that
    an unreachable target gives the closest reachable point found.

    Args:
        chain_name: ``"LArm"``, ``"RArm"``, ``"LLeg"`` or ``"RLeg"``.
        target_xyz: (3,) desired effector position in the torso frame [m].
        q0: (n,) start [rad]; ``None`` = :func:`default_start`. Clipped into the limits.
        method: ``"dq"`` or ``"matrix"``.
        tolerance_m: convergence radius [m].
        max_iterations: iteration budget per start.
        damping: k [m] of the damped pseudo-inverse (``"dq"`` only).
        max_step_rad: cap on any joint's change per iteration [rad].
        fixed: {joint name: angle} held at that value.
        restarts: extra starts tried when the first does not converge (0: one start only).

    Returns:
        :class:`IKResult`; ``iterations`` counts all starts.
    """
    if unknown:
        raise UnknownNameError("ik.solve option", next(iter(unknown)), SOLVE_OPTIONS)
    check_solver(method)
    target = check_target(chain_name, target_xyz)
    lower, upper = nao.limits(chain_name)
    q = default_start(chain_name) if q0 is None else kinematics.check_q(chain_name, q0)
    free = _free_mask(chain_name, fixed)
    best = _iterate(
        chain_name, target, np.clip(_apply_fixed(chain_name, q, fixed), lower, upper),
        method, free, tolerance_m, max_iterations, damping, max_step_rad,
    )  # fmt: skip
    total_iterations = best.iterations
    if not best.converged:
        for start in _restart_starts(chain_name, restarts):
            result = _iterate(
                chain_name, target, np.clip(_apply_fixed(chain_name, start, fixed), lower, upper),
                method, free, tolerance_m, max_iterations, damping, max_step_rad,
            )  # fmt: skip
            total_iterations += result.iterations
            if result.error_m < best.error_m:
                best = result
            if best.converged:
                break
    return IKResult(best.q, best.position, best.error_m, total_iterations, best.converged)

"""The whole-body QP (:class:`WholeBody`) and its options; the design is in :mod:`naoteleop.wholebody`."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from naoteleop import nao
from naoteleop.errors import InvalidInputError, UnknownNameError
from naoteleop.nao import FloatArray
from naoteleop.wholebody.body import (
    FREE,
    GRAVITY,
    HIP_L,
    HIP_R,
    JOINT_NAMES,
    MAX_DRIFT_M,
    MAX_DRIFT_RAD,
    MAX_EDGES,
    N_EQ,
    N_JOINTS,
    N_ROWS,
    N_VARS,
    SIDES,
    SUPPORTS,
    WORLD_ROWS,
    WholeBodyError,
    centroid,
    flat_sole,
    hull,
    make_kinematics,
    polygon_halfplanes,
    rotation_error,
    skew,
)
from naoteleop.wholebody.config import WholeBodyConfig

# --- The solver ---------------------------------------------------------------------------------


@dataclass
class WholeBodyResult:
    """One tick's output of :meth:`WholeBody.step`.

    Attributes:
        q: (24,) the command [rad] in :data:`JOINT_NAMES` order (limits, speeds, HipYawPitch pair
            respected).
        support: ``"double"``, ``"left"`` or ``"right"``.
        phase: ``"stand"``, ``"shift"``, ``"single"``, ``"land"`` or ``"recenter"``.
        com_xy: (2,) the model CoM's ground projection, world frame [m] (after the step).
        polygon: (k, 2) the support polygon (not shrunk), world frame [m].
        com_margin_m: signed margin of ``com_xy`` to ``polygon`` [m].
        sole_targets: {"left", "right": (3,) sole target in the torso frame [m]}.
        status: the QP's exit flag (1 = optimal; see DAQP), or 0 if the step was held.
        iterations: the QP's active-set iterations.
    """

    q: FloatArray
    support: str
    phase: str
    com_xy: FloatArray
    polygon: FloatArray
    com_margin_m: float
    sole_targets: dict[str, FloatArray] = field(default_factory=dict)
    status: int = 1
    iterations: int = 0


class WholeBody:
    """The ``wb`` solver with its explicit state (support, phase, swing offset, world soles).

    Args:
        q0: (24,) start posture [rad] (:data:`JOINT_NAMES` order), both soles on the floor.
        config: weights and gains.
    """

    def __init__(self, q0: ArrayLike, config: WholeBodyConfig | None = None) -> None:
        self.config = config or WholeBodyConfig()
        self.kinematics = make_kinematics(self.config.kinematics)
        try:
            import daqp
        except ImportError as err:
            raise WholeBodyError("the wb solver needs DAQP: pip install 'daqp>=0.11'") from err
        self._daqp = daqp
        cfg = self.config
        self.lower = np.array([nao.JOINTS[n].lower for n in JOINT_NAMES])
        self.upper = np.array([nao.JOINTS[n].upper for n in JOINT_NAMES])
        speed = np.array([nao.JOINTS[n].velocity for n in JOINT_NAMES]) * cfg.velocity_fraction * cfg.dt
        self.max_step = speed * (1.0 - 1e-6)
        keep = [i for i in range(N_JOINTS) if i != HIP_R]
        self._keep = np.array(keep)
        pair = np.arange(N_JOINTS)
        pair[HIP_L] = HIP_R  # the merged column takes the tighter bound of the two
        self._lo_r = np.maximum(self.lower, self.lower[pair])[keep]
        self._hi_r = np.minimum(self.upper, self.upper[pair])[keep]
        self._step_r = np.minimum(self.max_step, self.max_step[pair])[keep]
        self.posture = np.array([nao.STAND_INIT[n] for n in JOINT_NAMES])
        self._posture_r = self.posture[self._keep]
        self._merge = np.zeros((N_JOINTS, N_VARS))  # q step (24,) = merge @ x (23,)
        self._merge[self._keep, np.arange(N_VARS)] = 1.0
        self._merge[HIP_R, HIP_L] = 1.0
        self._sqrt_w = {
            "hand": math.sqrt(cfg.hand_weight),
            "swing": math.sqrt(cfg.swing_weight),
        }
        self._local_polygons = {side: nao.sole_polygon(side) for side in SIDES}
        self._sole_local = {
            side: [(float(x), float(y)) for x, y in p.tolist()] for side, p in self._local_polygons.items()
        }
        self.reset(q0)

    # --- state -----------------------------------------------------------------------------

    def reset(self, q0: ArrayLike) -> None:
        """Start in double support at ``q0`` (24,): the soles' poses there, laid flat, become
        their places on the floor; the torso's orientation there is the one kept."""
        q: FloatArray = np.array(q0, dtype=float).reshape(-1)
        if q.shape != (N_JOINTS,) or not np.all(np.isfinite(q)):
            raise InvalidInputError(f"WholeBody.reset: expected {N_JOINTS} finite angles {JOINT_NAMES}")
        q = np.clip(q, self.lower, self.upper)
        q[HIP_R] = q[HIP_L]
        self.q = q
        body = self.kinematics(q)
        T = {side: np.eye(4) for side in SIDES}
        for i, side in enumerate(SIDES):
            T[side][:3, :3] = body.rotations[2 + i]
            T[side][:3, 3] = body.positions[2 + i]
        # the world is the left sole's frame at q0, assumed flat on the floor: R_world_sole = I
        R_world_torso = T["left"][:3, :3].T
        p_world_torso = -R_world_torso @ T["left"][:3, 3]
        self.R_world_torso0 = R_world_torso
        self.world_soles: dict[str, FloatArray] = {}
        for side in SIDES:
            W = np.eye(4)
            W[:3, :3] = R_world_torso @ T[side][:3, :3]
            W[:3, 3] = R_world_torso @ T[side][:3, 3] + p_world_torso
            self.world_soles[side] = flat_sole(W)
        self.support = "double"
        self.phase = "stand"
        self.target_side: str | None = None
        self.swing_offset = np.zeros(3)
        self._polygons = self._make_polygons()
        self._sole_rows = {side: self.world_soles[side].tolist() for side in SIDES}
        cfg = self.config
        # task rows: hands (6), torso (3), CoM (2), other sole (6); weights are square roots
        self._A = np.zeros((17, N_VARS))
        self._b = np.zeros(17)
        self._w = np.zeros(17)
        self._w[6:9] = math.sqrt(cfg.torso_weight)
        self._w[9:11] = math.sqrt(cfg.com_weight)
        self._C = np.zeros((N_ROWS, N_VARS))
        self._lower_all = np.full(N_VARS + N_ROWS, -FREE)
        self._upper_all = np.full(N_VARS + N_ROWS, FREE)
        self._sense = np.zeros(N_VARS + N_ROWS, dtype=np.int32)
        self._sense[N_VARS : N_VARS + N_EQ] = 5
        self._swinging_rows = False
        self._polygon_support = ""
        self._model = self._daqp.Model()
        self._model_ready = False
        self.last_qp: tuple[Any, ...] | None = None
        """(H, f, C, lower, upper, sense, x, multipliers) of the last QP (views of buffers that
        the next step overwrites); its bounds come first in lower/upper/sense."""

    def _make_polygons(self) -> dict[str, tuple[FloatArray, FloatArray, FloatArray, FloatArray]]:
        """{support: (polygon (k, 2), normals (k, 2), offsets (k,), centre (2,))}, world frame."""
        points = {}
        for side in SIDES:
            W = self.world_soles[side]
            local = self._local_polygons[side]
            points[side] = local @ W[:2, :2].T + W[:2, 3]
        out = {}
        for support in SUPPORTS:
            pts = np.vstack([points[s] for s in (SIDES if support == "double" else (support,))])
            polygon = hull(pts)
            normals, offsets = polygon_halfplanes(polygon)
            out[support] = (polygon, normals, offsets, centroid(polygon))
        return out

    # --- the tick ----------------------------------------------------------------------------

    def step(
        self,
        q: ArrayLike,
        hand_targets: Mapping[str, ArrayLike] | None = None,
        hand_velocities: Mapping[str, ArrayLike] | None = None,
        requested_support: str = "double",
        swing_offset: ArrayLike | None = None,
        posture_weight: float | None = None,
        posture: ArrayLike | None = None,
    ) -> WholeBodyResult:
        """One QP step from the posture ``q`` (24,) [rad] (the last command).

        Args:
            hand_targets: {"LArm", "RArm": (3,) gripper target, torso frame [m]}; a chain left
                out has no hand task (the posture regulariser holds it).
            hand_velocities: the targets' velocities [m/s], fed forward (optional).
            requested_support: ``"double"``, ``"left"`` (stand on the left foot) or ``"right"``.
            swing_offset: (3,) desired swing-sole offset from its place, world axes [m]
                (x forward, y left, z up); ``None`` = (0, 0, 0).
            posture_weight: override of the posture regulariser's weight this tick.
            posture: (24,) this tick's joint goal for the regulariser (the step toward it is
                asked in full); default: a pull toward StandInit at ``posture_gain``.
        """
        cfg = self.config
        if requested_support not in SUPPORTS:
            raise UnknownNameError("support", requested_support, SUPPORTS)
        q_in: FloatArray = np.array(q, dtype=float)
        if q_in.shape != (N_JOINTS,) or not math.isfinite(float(q_in @ q_in)):
            raise InvalidInputError(f"WholeBody.step: q must be {N_JOINTS} finite angles {JOINT_NAMES}")
        q_now: FloatArray = np.minimum(np.maximum(q_in, self.lower), self.upper)
        q_now[HIP_R] = q_now[HIP_L]
        body = self.kinematics(q_now)
        Jr = body.J @ self._merge  # (21, 23): HipYawPitch pair merged
        positions = body.positions

        primary = "left" if self.support == "double" else self.support
        other = "right" if primary == "left" else "left"
        ip, io = (2, 3) if primary == "left" else (3, 2)
        p_s = positions[ip]
        W_s = self.world_soles[primary]
        R_wt = W_s[:3, :3] @ body.rotations[ip].T
        p_wt = W_s[:3, 3] - R_wt @ p_s
        Jw = np.matmul(R_wt, Jr.reshape(7, 3, N_VARS))  # each 3-row block in world axes
        bs, bo = (2, 4) if primary == "left" else (4, 2)  # blocks: sole position, rotation + 1
        Jw_s, Jw_sa = Jw[bs], Jw[bs + 1]
        com_w = R_wt @ body.com + p_wt
        p_wo = R_wt @ positions[io] + p_wt
        A = self._A
        # CoM (2 rows) and the other sole (6 rows), relative to the fixed primary sole
        A[9:11] = (Jw[6] - Jw_s + skew(com_w - W_s[:3, 3]) @ Jw_sa)[:2]
        A[11:14] = Jw[bo] - Jw_s + skew(p_wo - W_s[:3, 3]) @ Jw_sa
        A[14:17] = Jw[bo + 1] - Jw_sa
        A[6:9] = -Jw_sa  # the torso's angular velocity in the world
        A[0:6] = Jr[0:6]  # hands, torso frame

        # support state machine (on the model CoM)
        offset = self._checked_offset(swing_offset)
        com_xy = com_w[:2]
        self._state_machine(requested_support, com_w)
        if self.support != "double":
            self._move_swing(offset if self.phase == "single" else np.zeros(3))
        else:
            self.swing_offset = np.zeros(3)
        swinging = self.support != "double"

        dt = cfg.dt
        b = self._b
        w = self._w
        targets = hand_targets or {}
        hand_k = cfg.hand_gain * dt
        for chain, r in (("LArm", 0), ("RArm", 3)):
            goal = targets.get(chain)
            if goal is None:
                w[r : r + 3] = 0.0
                b[r : r + 3] = 0.0
                continue
            gx, gy, gz = np.asarray(goal, dtype=float).tolist()
            px, py, pz = positions[r // 3].tolist()
            ex, ey, ez = gx - px, gy - py, gz - pz
            norm = math.sqrt(ex * ex + ey * ey + ez * ez)
            k = hand_k if norm <= cfg.max_hand_error_m else hand_k * cfg.max_hand_error_m / norm
            ex, ey, ez = k * ex, k * ey, k * ez  # far (out of reach): a steady pull, no overshoot
            if hand_velocities is not None and chain in hand_velocities:
                vx, vy, vz = np.asarray(hand_velocities[chain], dtype=float).tolist()
                ex, ey, ez = ex + dt * vx, ey + dt * vy, ez + dt * vz
            b[r : r + 3] = (ex, ey, ez)
            w[r : r + 3] = self._sqrt_w["hand"]
        b[6:9] = min(cfg.torso_gain * dt, 1.0) * rotation_error(self.R_world_torso0, R_wt)
        step = cfg.com_gain * dt * (self._com_goal() - com_xy)
        norm = math.hypot(step[0], step[1])
        cap = cfg.com_speed_mps * dt
        if norm > cap:
            step *= cap / norm
        b[9:11] = step
        # the other sole: its drift (double support) or its swing target (single)
        W_o = self.world_soles[other]
        b[11:14] = W_o[:3, 3] + self.swing_offset - p_wo
        b[14:17] = rotation_error(W_o[:3, :3], R_wt @ body.rotations[io])
        w[11:17] = self._sqrt_w["swing"] if swinging else 0.0

        As = A * w[:, None]
        H = As.T @ As
        f = -(As.T @ (w * b))
        q_r = q_now[self._keep]
        pw = cfg.posture_weight if posture_weight is None else float(posture_weight)
        H.flat[:: N_VARS + 1] += pw + cfg.damping
        if posture is None:  # a slow pull toward StandInit
            f -= (pw * min(cfg.posture_gain * dt, 1.0)) * (self._posture_r - q_r)
        else:  # this tick's joint goal
            f -= pw * (np.asarray(posture, dtype=float)[self._keep] - q_r)

        # bounds (joint limits, speeds); rows: [other sole fixed (6), CoM, capture point]
        lower = self._lower_all
        upper = self._upper_all
        lo = np.minimum(np.maximum(self._lo_r - q_r, -self._step_r), 0.0)
        hi = np.maximum(np.minimum(self._hi_r - q_r, self._step_r), 0.0)
        lower[:N_VARS] = lo
        upper[:N_VARS] = hi
        C = self._C
        sense_changed = swinging != self._swinging_rows
        if swinging:
            if sense_changed:
                C[:N_EQ] = 0.0
                lower[N_VARS : N_VARS + N_EQ] = -FREE
                upper[N_VARS : N_VARS + N_EQ] = FREE
                self._sense[N_VARS : N_VARS + N_EQ] = 0
        else:
            C[:N_EQ] = A[11:17]
            px, py, pz, rx, ry, rz = (0.5 * b[11:17]).tolist()  # the second sole's drift, corrected
            kp = min(1.0, MAX_DRIFT_M / max(math.sqrt(px * px + py * py + pz * pz), 1e-300))
            kr = min(1.0, MAX_DRIFT_RAD / max(math.sqrt(rx * rx + ry * ry + rz * rz), 1e-300))
            drift = (kp * px, kp * py, kp * pz, kr * rx, kr * ry, kr * rz)
            lower[N_VARS : N_VARS + N_EQ] = drift
            upper[N_VARS : N_VARS + N_EQ] = drift
            if sense_changed:
                self._sense[N_VARS : N_VARS + N_EQ] = 5
        self._swinging_rows = swinging
        polygon, normals, offsets, _ = self._polygons[self.support]
        k = len(offsets)
        if self._polygon_support != self.support:
            C[N_EQ:] = 0.0
            lower[N_VARS + N_EQ :] = -FREE
            self._polygon_support = self.support
        room = np.minimum(offsets + cfg.shrink_m - normals @ com_xy, 0.0)  # <= 0: the room left
        NJ = normals @ A[9:11]
        r0 = N_EQ
        C[r0 : r0 + k] = NJ
        lower[N_VARS + r0 : N_VARS + r0 + k] = room
        if cfg.capture_point:
            omega = math.sqrt(GRAVITY / max(float(com_w[2]), 0.05))
            r1 = N_EQ + MAX_EDGES
            C[r1 : r1 + k] = NJ * (1.0 + 1.0 / (omega * dt))
            lower[N_VARS + r1 : N_VARS + r1 + k] = room
        x, status, iterations = self._solve(H, f, C, upper, lower, sense_changed)
        if status < 1 and not swinging:  # no drift correction: x = 0 is then feasible
            lower[N_VARS : N_VARS + N_EQ] = 0.0
            upper[N_VARS : N_VARS + N_EQ] = 0.0
            x, status, more = self._solve(H, f, C, upper, lower, True)
            iterations += more
        if status < 1:
            x = np.zeros(N_VARS)
        x = np.minimum(np.maximum(x, lo), hi)
        q_new = q_now + self._merge @ x
        self.q = q_new

        com_next = com_xy + A[9:11] @ x
        margin = float((normals @ com_next - offsets).min())
        if margin < 0:
            from naoteleop.geometry import signed_margin

            margin = signed_margin(com_next, polygon)
        R_tw = R_wt.T
        sole_targets = {
            primary: positions[ip].copy(),
            other: R_tw @ (W_o[:3, 3] + self.swing_offset - p_wt),
        }
        return WholeBodyResult(
            q=q_new.copy(),
            support=self.support,
            phase=self.phase,
            com_xy=com_next,
            polygon=polygon,
            com_margin_m=margin,
            sole_targets=sole_targets,
            status=status,
            iterations=iterations,
        )

    def _solve(
        self,
        H: FloatArray,
        f: FloatArray,
        C: FloatArray,
        upper: FloatArray,
        lower: FloatArray,
        new_sense: bool,
    ) -> tuple[FloatArray, int, int]:
        """DAQP on a persistent workspace; its working set carries over from the last tick (a
        warm start) unless the constraints' kinds changed (a support switch)."""
        model = self._model
        if not self._model_ready:
            model.setup(H, f, C, upper, lower, self._sense)
            self._model_ready = True
        elif new_sense:
            model.update(H=H, f=f, A=C, bupper=upper, blower=lower, sense=self._sense)
        else:
            model.update(H=H, f=f, A=C, bupper=upper, blower=lower)
        x, _, status, info = model.solve()
        self.last_qp = (H, f, C, lower, upper, self._sense, x, info.get("lam"))
        return np.asarray(x, dtype=float), int(status), int(info["iterations"])

    # --- pieces ------------------------------------------------------------------------------

    def _com_goal(self) -> FloatArray:
        if self.phase == "shift":
            assert self.target_side is not None
            return self._polygons[self.target_side][3]
        return self._polygons[self.support][3]

    def _state_machine(self, request: str, com_w: FloatArray) -> None:
        """One tick of :func:`naoteleop.balance.support.next_phase` (the balancer's own state
        machine) on the model: the world soles and the model CoM ``com_w`` (3,), world frame."""
        from naoteleop.balance.stability import FootGeometry
        from naoteleop.balance.support import SupportState, next_phase

        cfg = self.config
        geo = FootGeometry(WORLD_ROWS, self._sole_rows, com_w.tolist(), self._sole_local)
        state = SupportState(self.support, self.phase, self.target_side)  # type: ignore[arg-type]
        offset = math.sqrt(float(self.swing_offset @ self.swing_offset))
        new = next_phase(
            state, request, geo, offset,  # type: ignore[arg-type]
            min_margin_m=cfg.shrink_m, shift_tolerance_m=cfg.shift_tolerance_m,
        )  # fmt: skip
        if new.support != self.support:
            self.swing_offset = np.zeros(3)
        self.support, self.phase, self.target_side = new.support, new.phase, new.target_side

    def _checked_offset(self, swing_offset: ArrayLike | None) -> FloatArray:
        if swing_offset is None:
            return np.zeros(3)
        offset = np.array(swing_offset, dtype=float).reshape(-1)
        if offset.shape != (3,) or not np.all(np.isfinite(offset)):
            raise InvalidInputError(f"swing_offset must be a finite (3,) [m], got {swing_offset!r}")
        bound = np.asarray(self.config.max_offset_m)
        offset = np.clip(offset, -bound, bound)
        offset[2] = max(offset[2], 0.0)
        # the swing foot must not step into the support foot
        if self.support == "left":
            offset[1] = min(offset[1], 0.01)
        elif self.support == "right":
            offset[1] = max(offset[1], -0.01)
        return offset

    def _move_swing(self, goal: FloatArray) -> None:
        """Rate-limited move of the swing offset toward ``goal``: up before sideways, sideways
        before down, so the sole never drags along the floor."""
        cfg = self.config
        current = self.swing_offset
        goal = goal.copy()
        clear = cfg.swing_clearance_m
        if float(np.hypot(*(goal[:2] - current[:2]))) > 1e-4:
            if current[2] < clear - 1e-9:
                goal = np.array([current[0], current[1], clear])
            else:
                goal[2] = max(goal[2], clear)
        delta = goal - current
        norm = float(np.linalg.norm(delta))
        cap = cfg.swing_speed_mps * cfg.dt
        if norm > cap:
            delta *= cap / norm
        self.swing_offset = current + delta
        if float(np.linalg.norm(self.swing_offset)) < 1e-9:
            self.swing_offset = np.zeros(3)

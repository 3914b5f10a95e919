"""The peer of bench/teleop_bench.py: one whole-body IK step of placo (Rhoban's QP inverse
kinematics) on the NAO, timed as one iteration of a control loop.

The task is the teleoperation controller's, posed as one QP: floating base free, both soles fixed
where they stand (hard frame tasks on l_sole and r_sole), both grippers to moving targets (soft
position tasks on l_gripper and r_gripper), the CoM kept inside the double-support polygon (hard
CoM polygon constraint, convex hull of the eight FSR points, 5 mm margin), joint and velocity
limits on, dt = 10 ms. Each iteration sets the two hand targets, calls ``solver.solve(True)`` (one
QP, the result integrated into the robot's state) and ``robot.update_kinematics()``.

The model is the NAO URDF shipped in qibullet's wheel (the main venv's ``qibullet/robot_data/
nao.urdf``), copied to a temporary file with its <visual>/<collision> elements removed (their
meshes are not in the wheel) and the hand and finger joints made fixed, which leaves the 24 body
joints that naoteleop drives (the grippers' positions do not depend on the hand joints).

placo pins pinocchio 3.8, so this script runs in a venv of its own and does not import naoteleop:

    python3 -m venv .venv-placo && .venv-placo/bin/pip install placo==0.10.2
    .venv-placo/bin/python bench/placo_peer.py [--calls 10000] [--blocks 5] [--json]
        [--urdf PATH] [--task FILE]
    .venv-placo/bin/python bench/placo_peer.py --serve [--task FILE]

``--task FILE`` (JSON, written by teleop_bench.py): ``posture`` {joint: rad}, ``dt`` [s],
``targets`` {"LArm": (N, 3), "RArm": (N, 3)} gripper targets in the starting torso frame [m] (one
per iteration, looped), ``sole_polygons`` {"left": (4, 2), "right": (4, 2)} in the sole frames [m]
and ``margin_m``. Without it, StandInit and targets moving on Lissajous curves (8 cm) around the
hands' StandInit positions.

``--serve`` answers lines on stdin, one JSON line each on stdout: ``run N`` -> {"solve_us": [...],
"iteration_us": [...]} (per call [us]); ``checks`` -> how well the task was held;
``converge I N`` -> from the start posture (base at the identity), the hands' targets set to the
task's I-th pair, N solves: {"hands": {"LArm": (3,), "RArm": (3,)}, "com_xy": (2,), "q": {joint:
rad}} (for comparing solutions on one frame); ``quit`` (or end of input) stops. A first line
{"ready": true, ...} tells that the model is loaded and warm.
"""

from __future__ import annotations

import argparse
import glob
import json
import math
import os
import re
import statistics
import sys
import tempfile
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

REPO = Path(__file__).resolve().parents[1]

BODY_JOINTS: tuple[str, ...] = (
    "HeadYaw", "HeadPitch",
    "LShoulderPitch", "LShoulderRoll", "LElbowYaw", "LElbowRoll", "LWristYaw",
    "RShoulderPitch", "RShoulderRoll", "RElbowYaw", "RElbowRoll", "RWristYaw",
    "LHipYawPitch", "LHipRoll", "LHipPitch", "LKneePitch", "LAnklePitch", "LAnkleRoll",
    "RHipYawPitch", "RHipRoll", "RHipPitch", "RKneePitch", "RAnklePitch", "RAnkleRoll",
)  # fmt: skip
"""naoteleop's 24 body joints (nao.BODY_JOINTS); every other revolute joint is made fixed."""

STAND_INIT: dict[str, float] = {
    "LShoulderPitch": 1.40, "LShoulderRoll": 0.25, "LElbowYaw": -1.39, "LElbowRoll": -0.99,
    "RShoulderPitch": 1.40, "RShoulderRoll": -0.25, "RElbowYaw": 1.39, "RElbowRoll": 0.99,
    "LHipPitch": -0.45, "LKneePitch": 0.70, "LAnklePitch": -0.25,
    "RHipPitch": -0.45, "RKneePitch": 0.70, "RAnklePitch": -0.25,
}  # fmt: skip
"""Default start (naoteleop's nao.STAND_INIT; joints not named are 0). teleop_bench passes its own."""

SOLE_POLYGONS: dict[str, list[list[float]]] = {
    "left": [[0.07025, 0.0299], [-0.03025, 0.0299], [-0.02965, -0.0191], [0.07025, -0.0231]],
    "right": [[0.07025, 0.0231], [-0.03025, 0.0191], [-0.02965, -0.0299], [0.07025, -0.0299]],
}
"""Default FSR points in the sole frames [m] (naoteleop's nao.SOLE_POLYGON_LEFT/RIGHT)."""

HANDS = {"LArm": "l_gripper", "RArm": "r_gripper"}
SOLES = {"left": "l_sole", "right": "r_sole"}


def find_urdf() -> Path:
    """qibullet's nao.urdf in the main venv (the one next to this repo's bench/)."""
    hits = sorted(glob.glob(str(REPO / ".venv" / "lib" / "python*" / "site-packages" / "qibullet")))
    for hit in hits:
        path = Path(hit) / "robot_data" / "nao.urdf"
        if path.is_file():
            return path
    raise SystemExit(
        "placo_peer: qibullet's nao.urdf not found under .venv/lib/python*/site-packages/qibullet; "
        "install the main venv (make install) or pass --urdf PATH"
    )


def body_only_urdf(source: Path, folder: str) -> Path:
    """A copy of ``source`` without visual/collision elements and with the joints that are not
    in :data:`BODY_JOINTS` made fixed; returns its path inside ``folder``."""
    text = source.read_text()
    text = re.sub(r"<visual\b.*?</visual>", "", text, flags=re.S)
    text = re.sub(r"<collision\b.*?</collision>", "", text, flags=re.S)

    def fix(match: re.Match[str]) -> str:
        name = match.group(1)
        return match.group(0) if name in BODY_JOINTS else f'<joint name="{name}" type="fixed"'

    text = re.sub(r'<joint name="([^"]*)" type="revolute"', fix, text)
    path = Path(folder) / "nao_body.urdf"
    path.write_text(text)
    return path


def convex_hull_clockwise(points: np.ndarray) -> np.ndarray:
    """(M, 2) the convex hull of (N, 2) points, clockwise (placo's CoM polygon convention)."""
    pts = sorted({(float(x), float(y)) for x, y in points})

    def cross(o: tuple[float, float], a: tuple[float, float], b: tuple[float, float]) -> float:
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    lower: list[tuple[float, float]] = []
    upper: list[tuple[float, float]] = []
    for p in pts:
        while len(lower) >= 2 and cross(lower[-2], lower[-1], p) <= 0:
            lower.pop()
        lower.append(p)
    for p in reversed(pts):
        while len(upper) >= 2 and cross(upper[-2], upper[-1], p) <= 0:
            upper.pop()
        upper.append(p)
    ccw = lower[:-1] + upper[:-1]
    return np.array(ccw[::-1])


def signed_margin_clockwise(point: np.ndarray, polygon: np.ndarray) -> float:
    """Distance [m] of ``point`` (2,) inside the clockwise ``polygon`` (negative outside)."""
    margins = []
    for a, b in zip(polygon, np.roll(polygon, -1, axis=0), strict=True):
        edge = b - a
        inward = np.array([edge[1], -edge[0]]) / np.linalg.norm(edge)  # right of a -> b
        margins.append(float(inward @ (point - a)))
    return min(margins)


def lissajous_targets(start: Mapping[str, np.ndarray], n: int, dt: float) -> dict[str, np.ndarray]:
    """(n, 3) targets per arm moving 8 cm around the hands' start positions (period 2 pi s)."""
    t = np.arange(n) * dt
    out = {}
    for chain, side in (("LArm", 1.0), ("RArm", -1.0)):
        offset = np.stack([np.sin(t), side * (0.5 * np.cos(t) - 0.5), 0.5 * np.sin(2 * t) + 0.5], axis=1)
        out[chain] = start[chain] + 0.08 * offset
    return out


class Peer:
    """placo's KinematicsSolver set up for the NAO teleoperation task (see the module docstring)."""

    def __init__(self, urdf: Path, task: Mapping[str, Any]) -> None:
        import placo

        self._tmp = tempfile.TemporaryDirectory(prefix="placo_peer_")
        self.urdf = urdf
        self.robot = placo.RobotWrapper(str(body_only_urdf(urdf, self._tmp.name)))
        posture = {**STAND_INIT, **task.get("posture", {})}
        self.posture = posture
        for name in self.robot.joint_names():
            self.robot.set_joint(name, float(posture.get(name, 0.0)))
        self.robot.update_kinematics()  # floating base at the identity: world = starting torso frame
        self.solver = placo.KinematicsSolver(self.robot)
        self.solver.dt = float(task.get("dt", 0.01))
        self.solver.enable_joint_limits(True)
        self.solver.enable_velocity_limits(True)
        self.soles = {}
        for frame in SOLES.values():
            T = self.robot.get_T_world_frame(frame).copy()
            sole_task = self.solver.add_frame_task(frame, T)
            sole_task.configure(frame, "hard", 1.0, 1.0)
            self.soles[frame] = T
        corners = []
        polygons = task.get("sole_polygons", SOLE_POLYGONS)
        for side, frame in SOLES.items():
            for x, y in polygons[side]:
                corners.append((self.soles[frame] @ np.array([x, y, 0.0, 1.0]))[:2])
        self.polygon = convex_hull_clockwise(np.array(corners))
        margin = float(task.get("margin_m", 0.005))
        com = self.solver.add_com_polygon_constraint([p for p in self.polygon], margin)
        com.configure("com_polygon", "hard", 1.0)
        start = {c: self.robot.get_T_world_frame(f)[:3, 3].copy() for c, f in HANDS.items()}
        self.hands = {}
        for chain, frame in HANDS.items():
            hand_task = self.solver.add_position_task(frame, start[chain])
            hand_task.configure(frame, "soft", 1.0)
            self.hands[chain] = hand_task
        if "targets" in task:
            self.targets = {c: np.asarray(task["targets"][c], dtype=float) for c in HANDS}
        else:
            self.targets = lissajous_targets(start, 2000, self.solver.dt)
        self.n_targets = min(len(v) for v in self.targets.values())
        if self.n_targets == 0 or not all(np.all(np.isfinite(v)) for v in self.targets.values()):
            raise SystemExit("placo_peer: the task's targets are empty or not finite")
        self.k = 0
        self.hand_errors: list[float] = []
        self.sole_drift_m = 0.0
        self.min_com_margin_m = math.inf

    def run(self, calls: int, check: bool = True) -> tuple[list[float], list[float]]:
        """``calls`` control iterations; per call: (solve [us], whole iteration [us])."""
        solve_us, iteration_us = [], []
        clock = time.perf_counter_ns
        for _ in range(calls):
            i = self.k % self.n_targets
            self.k += 1
            t0 = clock()
            for chain, hand_task in self.hands.items():
                hand_task.target_world = self.targets[chain][i]
            t1 = clock()
            self.solver.solve(True)
            t2 = clock()
            self.robot.update_kinematics()
            t3 = clock()
            solve_us.append((t2 - t1) / 1e3)
            iteration_us.append((t3 - t0) / 1e3)
            if check:
                self._check(i)
        return solve_us, iteration_us

    def converge(self, i: int, iterations: int) -> dict[str, Any]:
        """From the start posture, the I-th targets, ``iterations`` solves: where the hands and the
        CoM end up, and the joint angles."""
        self.robot.set_T_world_fbase(np.eye(4))
        for name in self.robot.joint_names():
            self.robot.set_joint(name, float(self.posture.get(name, 0.0)))
            self.robot.set_joint_velocity(name, 0.0)
        self.robot.update_kinematics()
        j = i % self.n_targets
        for chain, hand_task in self.hands.items():
            hand_task.target_world = self.targets[chain][j]
        for _ in range(iterations):
            self.solver.solve(True)
            self.robot.update_kinematics()
        return {
            "hands": {c: self.robot.get_T_world_frame(f)[:3, 3].tolist() for c, f in HANDS.items()},
            "com_xy": np.asarray(self.robot.com_world())[:2].tolist(),
            "q": {name: float(self.robot.get_joint(name)) for name in BODY_JOINTS},
        }

    def _check(self, i: int) -> None:
        for chain, frame in HANDS.items():
            reached = self.robot.get_T_world_frame(frame)[:3, 3]
            self.hand_errors.append(float(np.linalg.norm(reached - self.targets[chain][i])))
        for frame, T in self.soles.items():
            drift = float(np.linalg.norm(self.robot.get_T_world_frame(frame)[:3, 3] - T[:3, 3]))
            self.sole_drift_m = max(self.sole_drift_m, drift)
        com_xy = np.asarray(self.robot.com_world())[:2]
        self.min_com_margin_m = min(self.min_com_margin_m, signed_margin_clockwise(com_xy, self.polygon))

    def checks(self) -> dict[str, float]:
        """How well the task was held over the checked iterations."""
        errors = self.hand_errors or [math.nan]
        return {
            "iterations_checked": len(self.hand_errors) // 2,
            "hand_error_median_m": statistics.median(errors),
            "hand_error_p95_m": percentile(errors, 95),
            "hand_error_max_m": max(errors),
            "sole_drift_max_m": self.sole_drift_m,
            "com_margin_min_m": self.min_com_margin_m,
        }

    def info(self) -> dict[str, Any]:
        import importlib.metadata

        return {
            "placo": importlib.metadata.version("placo"),
            "pinocchio": importlib.metadata.version("pin"),
            "urdf": str(self.urdf),
            "nq": int(self.robot.model.nq),
            "nv": int(self.robot.model.nv),
            "targets": self.n_targets,
            "dt": self.solver.dt,
        }


def percentile(values: Sequence[float], q: float) -> float:
    return float(np.percentile(np.asarray(values), q))


def summary(name: str, blocks: Sequence[Sequence[float]]) -> dict[str, Any]:
    pooled = [v for block in blocks for v in block]
    return {
        f"{name}_median_us": statistics.median(pooled),
        f"{name}_p99_us": percentile(pooled, 99),
        f"{name}_block_medians_us": [statistics.median(b) for b in blocks],
    }


def serve(peer: Peer) -> None:
    def reply(obj: Mapping[str, Any]) -> None:
        sys.stdout.write(json.dumps(obj) + "\n")
        sys.stdout.flush()

    reply({"ready": True, **peer.info()})
    for line in sys.stdin:
        words = line.split()
        if not words:
            continue
        if words[0] == "run" and len(words) == 2 and words[1].isdigit():
            solve_us, iteration_us = peer.run(int(words[1]))
            reply({"solve_us": solve_us, "iteration_us": iteration_us})
        elif words[0] == "checks":
            reply(peer.checks())
        elif words[0] == "converge" and len(words) == 3 and words[1].isdigit() and words[2].isdigit():
            reply(peer.converge(int(words[1]), int(words[2])))
        elif words[0] == "quit":
            return
        else:
            reply({"error": f"unknown request {line.strip()!r}; known: run N, checks, converge I N, quit"})


def main() -> None:
    parser = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    parser.add_argument("--calls", type=int, default=10000, help="timed iterations in all (default 10000)")
    parser.add_argument("--blocks", type=int, default=5, help="split into this many blocks (default 5)")
    parser.add_argument("--warmup", type=int, default=300, help="untimed iterations first (default 300)")
    parser.add_argument("--urdf", type=Path, default=None, help="NAO URDF (default: qibullet's, main venv)")
    parser.add_argument("--task", type=Path, default=None, help="task JSON (see the module docstring)")
    parser.add_argument("--serve", action="store_true", help="answer 'run N' requests on stdin")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    args = parser.parse_args()
    task = json.loads(args.task.read_text()) if args.task is not None else {}
    peer = Peer(args.urdf if args.urdf is not None else find_urdf(), task)
    peer.run(args.warmup, check=False)
    if args.serve:
        serve(peer)
        return
    per_block = max(1, args.calls // max(1, args.blocks))
    solve_blocks, iteration_blocks = [], []
    for _ in range(max(1, args.blocks)):
        solve_us, iteration_us = peer.run(per_block)
        solve_blocks.append(solve_us)
        iteration_blocks.append(iteration_us)
    result = {
        **peer.info(),
        "calls": per_block * max(1, args.blocks),
        "blocks": max(1, args.blocks),
        **summary("solve", solve_blocks),
        **summary("iteration", iteration_blocks),
        "checks": peer.checks(),
        "pid": os.getpid(),
    }
    if args.json:
        print(json.dumps(result, indent=2))
        return
    print(report(result))


def report(result: Mapping[str, Any]) -> str:
    """The readable form of :func:`main`'s figures."""
    checks = result["checks"]
    lines = [
        f"placo {result['placo']} (pinocchio {result['pinocchio']}), NAO nq={result['nq']} nv={result['nv']}",
        f"{result['calls']} calls in {result['blocks']} blocks",
        f"  solve(True)                    median {result['solve_median_us']:7.1f} us"
        f"   p99 {result['solve_p99_us']:7.1f} us",
        f"  + targets, update_kinematics   median {result['iteration_median_us']:7.1f} us"
        f"   p99 {result['iteration_p99_us']:7.1f} us",
        f"  block medians (solve) [us]: {', '.join(f'{v:.1f}' for v in result['solve_block_medians_us'])}",
        f"  task: hand error median {1e3 * checks['hand_error_median_m']:.2f} mm, "
        f"p95 {1e3 * checks['hand_error_p95_m']:.2f} mm, max {1e3 * checks['hand_error_max_m']:.1f} mm; "
        f"sole drift max {1e3 * checks['sole_drift_max_m']:.3f} mm; "
        f"CoM margin min {1e3 * checks['com_margin_min_m']:.1f} mm",
    ]
    return "\n".join(lines)


if __name__ == "__main__":
    main()

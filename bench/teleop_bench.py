"""Teleoperation benchmarks: the controller's tick against placo's whole-body IK step, the
end-to-end rate of ``naoteleop run`` on a real clip, and the peak memory of ``naoteleop demo``.

1. Tick: ``RunLog.tick_us`` of :func:`naoteleop.controller.run` on the kinematic NAO (retargeting
   of the freshest frame + :meth:`Controller.observe` + :meth:`Controller.tick`: both arms' IK
   steps, the balance on the legs, the safety layer), for the synthetic motions ``both-arms`` and
   ``left-leg-raise`` and the CMU clip 01_01, per solver (dq, matrix). A breakdown comes from one
   more run per solver with the retargeter's update, the reachable-target projection, the arm IK
   steps and the balancer's update wrapped in timers (naoteleop itself is not changed).
2. Peer: bench/placo_peer.py (placo 0.10.2, one QP step of the same task: soles fixed, both
   hands to the controller's own targets of the 01_01 run, CoM in the support polygon) in
   ``.venv-placo``, created on demand. Peer blocks and our blocks alternate (peer, dq, peer,
   matrix, peer, ...): these 2 shared cores have slow phases. Figures are the medians over all
   calls; the ratio is ours / peer.
3. End to end: clip frames and ticks per second of wall time of ``controller.run`` on 01_01 (the
   runs of part 1), and once the whole ``naoteleop run`` command (subprocess; loading, report and
   plots included).
4. Demo memory: peak RSS of ``naoteleop demo`` (the MuJoCo demo, about a minute) in a subprocess
   (``os.wait4``'s rusage of that child); goal under 1 GB. ``--no-demo`` skips it.

    .venv/bin/python bench/teleop_bench.py [--json] [--quick] [--no-demo] [--no-peer] [--rounds 2]
"""

from __future__ import annotations

import argparse
import contextlib
import datetime
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from collections import defaultdict
from collections.abc import Callable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from naoteleop import balance, controller, ik, nao, sources, wholebody
from naoteleop.retarget import Retargeter
from naoteleop.robots.kinematic import KinematicRobot
from naoteleop.runlog import RunLog
from naoteleop.skeleton import Motion

REPO = Path(__file__).resolve().parents[1]
CLIP = REPO / "data" / "mocap" / "01_01.bvh"
PEER_VENV = REPO / ".venv-placo"
PEER_SCRIPT = REPO / "bench" / "placo_peer.py"
PLACO = "placo==0.10.2"
# the controller's own solvers (naoqi's IK runs on the robot: no kinematic backend for it)
SOLVERS: tuple[str, ...] = tuple(s for s in controller.SOLVERS if s != controller.ROBOT_SOLVER)
RESULTS = REPO / "bench" / "results"
CONVERGE_FRAMES = 12  # frames of the peer task on which wb's and placo's solutions are compared
CONVERGE_ITERATIONS = 300
SYNTHETIC: tuple[str, ...] = ("both-arms", "left-leg-raise")
DEMO_RSS_GOAL_MB = 1024.0


def note(message: str) -> None:
    """Progress on stderr (stdout carries the figures)."""
    print(f"[teleop_bench] {message}", file=sys.stderr, flush=True)


def pct(values: Sequence[float] | np.ndarray, q: float) -> float:
    return float(np.percentile(np.asarray(values, dtype=float), q))


def med(values: Sequence[float] | np.ndarray) -> float:
    return float(np.median(np.asarray(values, dtype=float)))


def head(motion: Motion, seconds: float) -> Motion:
    """The first ``seconds`` of ``motion``."""
    n = int(np.searchsorted(motion.times, motion.times[0] + seconds, side="right"))
    return Motion(
        motion.joint_names, motion.positions[:n], motion.times[:n], motion.valid[:n],
        fps=motion.fps, source=motion.source, meta=motion.meta,
    )  # fmt: skip


def motions(quick: bool) -> dict[str, Motion]:
    out = {name: sources.synthetic(name) for name in (SYNTHETIC[:1] if quick else SYNTHETIC)}
    if CLIP.is_file():
        clip = sources.load(CLIP)
        out["01_01"] = head(clip, 3.0) if quick else clip
    else:
        note(f"{CLIP} not found: the real clip is left out (end-to-end figures skipped)")
    return out


# --- ours ------------------------------------------------------------------------------------


def run_once(motion: Motion, solver: str) -> tuple[RunLog, float]:
    """One ``controller.run`` on a fresh kinematic NAO; the log and the call's wall time [s]."""
    robot = KinematicRobot()
    t0 = time.perf_counter()
    log = controller.run(motion, robot, controller.ControllerConfig(solver=solver))
    return log, time.perf_counter() - t0


@contextlib.contextmanager
def timed_parts() -> Iterator[dict[str, list[float]]]:
    """Wrap the tick's parts in timers for the duration of the block; yields {part: [us per call]}.

    Parts: ``retarget`` (Retargeter.update), ``reachable`` (Controller.reachable: the warm-started
    arm projection, in Controller.observe), ``arm_ik_step`` (ik.step called by Controller.tick,
    outside the balancer), ``balance`` (Balancer.update called by Controller.tick, its leg IK steps
    included), ``tick`` (Controller.tick). Only calls made by logged ticks are kept: the ready
    phase's balance updates (Controller.move_toward) are left out, and the retargeter's calls
    before its ``reset`` (the ready phase's search for a first valid frame) are dropped.
    """
    parts: dict[str, list[float]] = defaultdict(list)
    depth = {"tick": 0, "balance": 0}
    clock = time.perf_counter_ns
    step, update = ik.step, balance.Balancer.update
    wb_step = wholebody.WholeBody.step
    retarget_update, retarget_reset = Retargeter.update, Retargeter.reset
    reachable, tick = controller.Controller.reachable, controller.Controller.tick

    def timed(name: str, fn: Callable[..., Any], when: Callable[[], bool], scope: str = "") -> Any:
        def wrapper(*args: Any, **kwargs: Any) -> Any:
            if not when():
                return fn(*args, **kwargs)
            if scope:
                depth[scope] += 1
            t0 = clock()
            try:
                return fn(*args, **kwargs)
            finally:
                parts[name].append((clock() - t0) / 1e3)
                if scope:
                    depth[scope] -= 1

        return wrapper

    def reset(self: Retargeter) -> None:
        parts["retarget"].clear()
        retarget_reset(self)

    def always() -> bool:
        return True

    def in_tick() -> bool:
        return depth["tick"] > 0

    def arm_step() -> bool:
        return depth["tick"] > 0 and depth["balance"] == 0

    ik.step = timed("arm_ik_step", step, arm_step)
    balance.Balancer.update = timed("balance", update, in_tick, scope="balance")  # type: ignore[method-assign]
    wholebody.WholeBody.step = timed("wb_step", wb_step, in_tick)  # type: ignore[method-assign]
    Retargeter.update = timed("retarget", retarget_update, always)  # type: ignore[method-assign]
    Retargeter.reset = reset  # type: ignore[method-assign]
    controller.Controller.reachable = timed("reachable", reachable, always)  # type: ignore[method-assign]
    controller.Controller.tick = timed("tick", tick, always, scope="tick")  # type: ignore[method-assign]
    try:
        yield parts
    finally:
        ik.step = step
        balance.Balancer.update = update  # type: ignore[method-assign]
        wholebody.WholeBody.step = wb_step  # type: ignore[method-assign]
        Retargeter.update = retarget_update  # type: ignore[method-assign]
        Retargeter.reset = retarget_reset  # type: ignore[method-assign]
        controller.Controller.reachable = reachable  # type: ignore[method-assign]
        controller.Controller.tick = tick  # type: ignore[method-assign]


def breakdown(motion: Motion, solver: str) -> dict[str, Any]:
    """Mean microseconds per logged tick of each part of ``RunLog.tick_us``, and per-call medians,
    over one instrumented run (its own tick figures include the timers' overhead, well under 1 us a
    call). ``rest`` = tick_us - the parts: Controller.observe's bookkeeping, the tick's own
    arithmetic (measured angles, leg targets, safety layer) and the run loop's frame lookup."""
    with timed_parts() as parts:
        log, _ = run_once(motion, solver)
    ticks = len(log.tick_us)
    tick_mean = float(np.mean(log.tick_us))
    per_tick = {
        name: float(np.sum(parts[name])) / ticks
        for name in ("retarget", "reachable", "arm_ik_step", "balance", "wb_step")
        if name in parts
    }
    per_tick["rest"] = tick_mean - sum(per_tick.values())
    per_call = {name: {"calls": len(v), "median_us": med(v)} for name, v in parts.items() if v}
    return {
        "motion": motion.source,
        "ticks": ticks,
        "tick_mean_us": tick_mean,
        "tick_median_us": med(log.tick_us),
        "per_tick_mean_us": per_tick,
        "per_call": per_call,
    }


# --- the peer --------------------------------------------------------------------------------


def peer_python(allow_install: bool) -> tuple[Path | None, str]:
    """The peer venv's interpreter, created with placo if missing; (None, reason) if impossible."""
    python = PEER_VENV / "bin" / "python"
    probe = [str(python), "-c", "import placo, importlib.metadata as m; print(m.version('placo'))"]
    if python.exists():
        found = subprocess.run(probe, capture_output=True, text=True, check=False)
        if found.returncode == 0:
            return python, f"placo {found.stdout.strip()} in {PEER_VENV}"
    if not allow_install:
        return None, f"{PEER_VENV} has no working placo"
    note(f"creating {PEER_VENV} and installing {PLACO} (once; about a minute)")
    steps = [
        [sys.executable, "-m", "venv", str(PEER_VENV)],
        [str(PEER_VENV / "bin" / "pip"), "install", "--quiet", PLACO],
    ]
    for cmd in steps:
        done = subprocess.run(cmd, capture_output=True, text=True, check=False, timeout=1800)
        if done.returncode != 0:
            lines = (done.stderr or done.stdout).strip().splitlines()
            tail = [line for line in lines if not line.startswith("WARNING")][-2:] or lines[-2:]
            return None, f"`{' '.join(cmd)}` failed (exit {done.returncode}): {' | '.join(tail)[:400]}"
    found = subprocess.run(probe, capture_output=True, text=True, check=False)
    if found.returncode != 0:
        return None, f"placo installed but not importable: {found.stderr.strip().splitlines()[-1:]}"
    return python, f"placo {found.stdout.strip()} installed in {PEER_VENV}"


def qibullet_urdf() -> Path | None:
    import importlib.util

    spec = importlib.util.find_spec("qibullet")
    if spec is None or not spec.submodule_search_locations:
        return None
    path = Path(next(iter(spec.submodule_search_locations))) / "robot_data" / "nao.urdf"
    return path if path.is_file() else None


class PeerProcess:
    """bench/placo_peer.py --serve in the peer venv, asked for timed blocks."""

    def __init__(self, python: Path, task: Mapping[str, Any], urdf: Path) -> None:
        self._folder = tempfile.TemporaryDirectory(prefix="teleop_bench_peer_")
        task_path = Path(self._folder.name) / "task.json"
        task_path.write_text(json.dumps(task))
        cmd = [str(python), str(PEER_SCRIPT), "--serve", "--json", "--task", str(task_path)]
        cmd += ["--urdf", str(urdf)]
        self._stderr = tempfile.TemporaryFile("w+")  # noqa: SIM115 (lives as long as the process)
        self.proc = subprocess.Popen(
            cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=self._stderr, text=True
        )
        self.info = self._read()
        if not self.info.get("ready"):
            raise RuntimeError(f"placo peer did not start: {self.info}")

    def _read(self) -> dict[str, Any]:
        assert self.proc.stdout is not None
        line = self.proc.stdout.readline()
        if not line:
            self.proc.wait(timeout=10)
            self._stderr.seek(0)
            tail = self._stderr.read().strip().splitlines()[-5:]
            raise RuntimeError(f"placo peer exited ({self.proc.returncode}): {' | '.join(tail)}")
        answer: dict[str, Any] = json.loads(line)
        return answer

    def ask(self, request: str) -> dict[str, Any]:
        assert self.proc.stdin is not None
        self.proc.stdin.write(request + "\n")
        self.proc.stdin.flush()
        answer = self._read()
        if "error" in answer:
            raise RuntimeError(f"placo peer: {answer['error']}")
        return answer

    def close(self) -> None:
        with contextlib.suppress(OSError, ValueError):
            if self.proc.stdin is not None:
                self.proc.stdin.write("quit\n")
                self.proc.stdin.close()
        try:
            self.proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        self._stderr.close()
        self._folder.cleanup()


def peer_task(log: RunLog) -> dict[str, Any]:
    """The peer's task: StandInit, the controller's own arm goals of ``log`` (torso frame)."""
    targets = {}
    for chain in ("LArm", "RArm"):
        goals = np.asarray(log.targets[chain], dtype=float)
        goals = goals[np.all(np.isfinite(goals), axis=1)]
        targets[chain] = goals.tolist()
    return {
        "posture": dict(nao.STAND_INIT),
        "dt": 0.01,
        "targets": targets,
        "sole_polygons": {"left": nao.SOLE_POLYGON_LEFT.tolist(), "right": nao.SOLE_POLYGON_RIGHT.tolist()},
        "margin_m": 0.005,
        "source": log.meta.get("source", ""),
    }


# --- wb alone, and its solution against placo's ------------------------------------------------


def stand_init() -> np.ndarray:
    return np.array([nao.STAND_INIT[n] for n in wholebody.JOINT_NAMES])


def wb_step_block(
    task: Mapping[str, Any], calls: int, solver: wholebody.WholeBody | None = None
) -> list[float]:
    """``calls`` :meth:`WholeBody.step` calls on the peer's task (StandInit, the same hand targets in
    the same order, double support): microseconds per call (kinematics, QP, integration)."""
    targets = {c: np.asarray(task["targets"][c], dtype=float) for c in ("LArm", "RArm")}
    n = min(len(v) for v in targets.values())
    wb = solver if solver is not None else wholebody.WholeBody(stand_init())
    q = wb.q.copy()
    clock = time.perf_counter_ns
    out: list[float] = []
    for k in range(calls):
        i = k % n
        goal = {"LArm": targets["LArm"][i], "RArm": targets["RArm"][i]}
        t0 = clock()
        q = wb.step(q, goal).q
        out.append((clock() - t0) / 1e3)
    return out


def compare_solutions(peer: PeerProcess, task: Mapping[str, Any]) -> dict[str, Any]:
    """On :data:`CONVERGE_FRAMES` frames of the task: both solvers from StandInit, the frame's hand
    targets, :data:`CONVERGE_ITERATIONS` steps each; where the hands end up (distance between the
    two solutions and each one's error to the target) and the CoM."""
    targets = {c: np.asarray(task["targets"][c], dtype=float) for c in ("LArm", "RArm")}
    n = min(len(v) for v in targets.values())
    rows = []
    for i in np.linspace(0, n - 1, CONVERGE_FRAMES).astype(int).tolist():
        theirs = peer.ask(f"converge {i} {CONVERGE_ITERATIONS}")
        wb = wholebody.WholeBody(stand_init())
        q = wb.q.copy()
        goal = {c: targets[c][i] for c in targets}
        for _ in range(CONVERGE_ITERATIONS):
            out = wb.step(q, goal)
            q = out.q
        body = wb.kinematics(q)
        for k, chain in enumerate(("LArm", "RArm")):
            ours = body.positions[k].copy()
            placo_hand = np.asarray(theirs["hands"][chain])
            rows.append(
                {
                    "frame": i,
                    "chain": chain,
                    "between_m": float(np.linalg.norm(ours - placo_hand)),
                    "wb_error_m": float(np.linalg.norm(ours - goal[chain])),
                    "placo_error_m": float(np.linalg.norm(placo_hand - goal[chain])),
                }
            )
    between = [r["between_m"] for r in rows]
    return {
        "frames": CONVERGE_FRAMES,
        "iterations": CONVERGE_ITERATIONS,
        "hands_apart_median_m": med(between),
        "hands_apart_max_m": float(np.max(between)),
        "wb_error_median_m": med([r["wb_error_m"] for r in rows]),
        "wb_error_max_m": float(np.max([r["wb_error_m"] for r in rows])),
        "placo_error_median_m": med([r["placo_error_m"] for r in rows]),
        "placo_error_max_m": float(np.max([r["placo_error_m"] for r in rows])),
        "rows": rows,
    }


# --- end to end ------------------------------------------------------------------------------


def naoteleop_command() -> list[str]:
    script = Path(sys.executable).with_name("naoteleop")
    return [str(script)] if script.exists() else [sys.executable, "-m", "naoteleop.cli"]


def cli_run(clip: Path, frames: int) -> dict[str, Any]:
    """``naoteleop run --source clip --backend kinematic`` once, timed from outside."""
    with tempfile.TemporaryDirectory(prefix="teleop_bench_cli_") as out:
        cmd = [*naoteleop_command(), "run", "--source", str(clip), "--backend", "kinematic"]
        cmd += ["--out", out, "--quiet"]
        t0 = time.perf_counter()
        done = subprocess.run(cmd, capture_output=True, text=True, check=False, timeout=900)
        wall = time.perf_counter() - t0
    if done.returncode != 0:
        return {"error": f"exit {done.returncode}: {done.stderr.strip()[-300:]}", "command": " ".join(cmd)}
    return {"command": "naoteleop run --source 01_01.bvh --backend kinematic", "wall_s": wall,
            "frames_per_s": frames / wall}  # fmt: skip


def demo_memory(quick_backend: str | None = None) -> dict[str, Any]:
    """``naoteleop demo --out <tmp>`` in a subprocess; its peak RSS from ``os.wait4``."""
    with tempfile.TemporaryDirectory(prefix="teleop_bench_demo_") as out:
        cmd = [*naoteleop_command(), "demo", "--out", out]
        if quick_backend is not None:
            cmd += ["--backend", quick_backend]
        t0 = time.perf_counter()
        with tempfile.TemporaryFile("w+") as log:
            proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT)
            _, status, usage = os.wait4(proc.pid, 0)
            proc.returncode = os.waitstatus_to_exitcode(status)
            wall = time.perf_counter() - t0
            log.seek(0)
            tail = log.read().strip().splitlines()[-3:]
    peak_mb = usage.ru_maxrss / 1024.0  # Linux: kilobytes
    result: dict[str, Any] = {
        "command": "naoteleop demo" + (f" --backend {quick_backend}" if quick_backend else ""),
        "exit": proc.returncode,
        "wall_s": wall,
        "peak_rss_mb": peak_mb,
        "goal_mb": DEMO_RSS_GOAL_MB,
        "under_goal": peak_mb < DEMO_RSS_GOAL_MB,
    }
    if proc.returncode != 0:
        result["error"] = " | ".join(tail)
    return result


# --- the whole bench -------------------------------------------------------------------------


def machine() -> dict[str, Any]:
    return {
        "date": datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%d %H:%M UTC"),
        "cpus": os.cpu_count(),
        "load_average": [round(v, 2) for v in os.getloadavg()],
        "python": platform.python_version(),
        "platform": platform.platform(),
    }


def measure(args: argparse.Namespace) -> dict[str, Any]:
    result: dict[str, Any] = {"machine": machine(), "quick": args.quick}
    clips = motions(args.quick)
    rounds = 1 if args.quick else args.rounds
    peer_calls = args.peer_calls if args.peer_calls is not None else (500 if args.quick else 2500)

    warm_motion = clips.get("01_01", next(iter(clips.values())))
    note(f"warm-up run ({warm_motion.source}, dq)")
    warm_log, _ = run_once(warm_motion, "dq")
    task = peer_task(warm_log)
    wb_alone: list[list[float]] = []
    wb_warm = wholebody.WholeBody(stand_init())
    wb_step_block(task, 300, wb_warm)

    peer: PeerProcess | None = None
    if args.no_peer:
        result["peer"] = {"skipped": "--no-peer"}
    else:
        python, why = peer_python(allow_install=True)
        urdf = qibullet_urdf()
        if python is None:
            result["peer"] = {"skipped": why}
        elif urdf is None:
            result["peer"] = {"skipped": "qibullet's nao.urdf not found in this venv (make install)"}
        else:
            note(f"peer: {why}")
            try:
                peer = PeerProcess(python, task, urdf)
                peer.ask(f"run {max(200, peer_calls // 5)}")  # warm-up on top of the peer's own
            except (RuntimeError, OSError, ValueError) as exc:
                result["peer"] = {"skipped": str(exc)}
                peer = None
        if "skipped" in result.get("peer", {}):
            note(f"peer skipped: {result['peer']['skipped']}")

    peer_solve: list[list[float]] = []
    peer_iteration: list[list[float]] = []
    ticks: dict[str, list[np.ndarray]] = {s: [] for s in SOLVERS}
    per_motion: dict[str, dict[str, list[float]]] = {s: defaultdict(list) for s in SOLVERS}
    walls: dict[str, list[tuple[float, float, int, int]]] = {s: [] for s in SOLVERS}

    def peer_block() -> None:
        if peer is not None:
            note(f"peer block {len(peer_solve) + 1} ({peer_calls} calls)")
            answer = peer.ask(f"run {peer_calls}")
            peer_solve.append(answer["solve_us"])
            peer_iteration.append(answer["iteration_us"])
        note(f"wb step block {len(wb_alone) + 1} ({peer_calls} calls, the peer's task)")
        wb_alone.append(wb_step_block(task, peer_calls, wb_warm))

    try:
        for r in range(rounds):
            for solver in SOLVERS:
                peer_block()
                note(f"ours block: round {r + 1}/{rounds}, {solver}")
                block = []
                for name, motion in clips.items():
                    log, wall = run_once(motion, solver)
                    block.append(log.tick_us)
                    per_motion[solver][name].extend(log.tick_us.tolist())
                    if name == "01_01":
                        walls[solver].append((wall, float(log.meta["wall_s"]), len(motion), len(log.tick_us)))
                ticks[solver].append(np.concatenate(block))
        peer_block()
        checks = peer.ask("checks") if peer is not None else None
        if peer is not None:
            note(f"wb against placo: {CONVERGE_FRAMES} frames, {CONVERGE_ITERATIONS} steps each")
            result["solution_vs_peer"] = compare_solutions(peer, task)
    finally:
        if peer is not None:
            peer.close()

    tick: dict[str, Any] = {}
    for solver in SOLVERS:
        pooled = np.concatenate(ticks[solver])
        tick[solver] = {
            "ticks": len(pooled),
            "median_us": med(pooled),
            "p99_us": pct(pooled, 99),
            "block_medians_us": [med(b) for b in ticks[solver]],
            "per_motion_median_us": {name: med(v) for name, v in per_motion[solver].items()},
        }
    result["tick"] = tick
    pooled_wb = [v for b in wb_alone for v in b]
    result["wb_step"] = {
        "what": "WholeBody.step alone on the peer's task (StandInit, the same hand targets, double "
        "support): kinematics + QP + integration",
        "kinematics": wb_warm.kinematics.name,
        "calls": len(pooled_wb),
        "median_us": med(pooled_wb),
        "p99_us": pct(pooled_wb, 99),
        "block_medians_us": [med(b) for b in wb_alone],
    }

    if peer is not None:
        solve = [v for b in peer_solve for v in b]
        iteration = [v for b in peer_iteration for v in b]
        result["peer"] = {
            **peer.info,
            "what": "placo KinematicsSolver.solve(True): soles hard, hands soft, CoM polygon hard, "
            "joint+velocity limits, dt 10 ms; targets = the controller's arm goals of the warm-up run",
            "calls": len(solve),
            "blocks": len(peer_solve),
            "solve_median_us": med(solve),
            "solve_p99_us": pct(solve, 99),
            "solve_block_medians_us": [med(b) for b in peer_solve],
            "iteration_median_us": med(iteration),
            "iteration_p99_us": pct(iteration, 99),
            "checks": checks,
        }
        result["ratio_ours_over_peer"] = {
            s: {
                "vs_solve": tick[s]["median_us"] / result["peer"]["solve_median_us"],
                "vs_iteration": tick[s]["median_us"] / result["peer"]["iteration_median_us"],
            }
            for s in SOLVERS
        }
        result["ratio_wb_step_over_peer"] = {
            "vs_solve": result["wb_step"]["median_us"] / result["peer"]["solve_median_us"],
            "vs_iteration": result["wb_step"]["median_us"] / result["peer"]["iteration_median_us"],
        }

    breakdown_motion = clips.get("01_01", warm_motion)
    result["breakdown"] = {}
    for solver in SOLVERS:
        note(f"breakdown run ({breakdown_motion.source}, {solver})")
        result["breakdown"][solver] = breakdown(breakdown_motion, solver)

    if "01_01" in clips:
        end_to_end = {}
        for solver in SOLVERS:
            wall, loop, frames, n_ticks = (med([w[i] for w in walls[solver]]) for i in range(4))
            end_to_end[solver] = {
                "clip_frames": int(frames),
                "ticks": int(n_ticks),
                "runs": len(walls[solver]),
                "run_wall_s": wall,
                "frames_per_s": frames / wall,
                "ticks_per_s": n_ticks / wall,
                "loop_wall_s": loop,
                "loop_ticks_per_s": n_ticks / loop,
            }
        result["end_to_end"] = end_to_end
        if args.no_cli or args.quick:
            result["cli"] = {"skipped": "--no-cli" if args.no_cli else "--quick"}
        else:
            note("naoteleop run on 01_01 (subprocess)")
            result["cli"] = cli_run(CLIP, len(sources.load(CLIP)))

    if args.no_demo or args.quick:
        result["demo"] = {"skipped": "--no-demo" if args.no_demo else "--quick"}
    else:
        note("naoteleop demo (MuJoCo; about a minute)")
        result["demo"] = demo_memory()
    result["machine"]["load_average_end"] = [round(v, 2) for v in os.getloadavg()]
    return result


def table(result: Mapping[str, Any]) -> str:
    """The readable form of :func:`measure`'s figures."""
    m = result["machine"]
    lines = [
        f"teleop_bench {m['date']}, {m['cpus']} CPUs, load {m['load_average']} -> {m['load_average_end']}"
        + (" (quick)" if result["quick"] else ""),
        "",
        "controller tick (retarget freshest frame + observe + tick, kinematic NAO) [us]:",
        f"  {'solver':8s} {'ticks':>6s} {'median':>8s} {'p99':>8s}  block medians; per motion medians",
    ]
    for solver, t in result["tick"].items():
        blocks = ", ".join(f"{v:.0f}" for v in t["block_medians_us"])
        motions_ = ", ".join(f"{k} {v:.0f}" for k, v in t["per_motion_median_us"].items())
        lines.append(
            f"  {solver:8s} {t['ticks']:6d} {t['median_us']:8.0f} {t['p99_us']:8.0f}  [{blocks}]; {motions_}"
        )
    peer = result["peer"]
    lines.append("")
    if "skipped" in peer:
        lines.append(f"peer (placo): skipped: {peer['skipped']}")
    else:
        blocks = ", ".join(f"{v:.1f}" for v in peer["solve_block_medians_us"])
        lines += [
            f"peer: placo {peer['placo']} (pinocchio {peer['pinocchio']}), {peer['calls']} calls in "
            f"{peer['blocks']} blocks interleaved with ours",
            f"  solve(True)          median {peer['solve_median_us']:7.1f} us"
            f"  p99 {peer['solve_p99_us']:7.1f} us  [{blocks}]",
            f"  + update_kinematics  median {peer['iteration_median_us']:7.1f} us"
            f"  p99 {peer['iteration_p99_us']:7.1f} us",
        ]
        c = peer.get("checks") or {}
        if c:
            lines.append(
                f"  task held: hand error median {1e3 * c['hand_error_median_m']:.2f} mm "
                f"(p95 {1e3 * c['hand_error_p95_m']:.1f}), "
                f"sole drift max {1e3 * c['sole_drift_max_m']:.2f} mm, "
                f"CoM margin min {1e3 * c['com_margin_min_m']:.1f} mm"
            )
        for solver, r in result["ratio_ours_over_peer"].items():
            lines.append(
                f"  ratio ours/peer ({solver}): {r['vs_solve']:.1f} x solve, "
                f"{r['vs_iteration']:.1f} x iteration  (goal <= 1)"
            )
    wb = result.get("wb_step")
    if wb:
        lines += [
            "",
            f"wb step alone ({wb['kinematics']} kinematics, the peer's task): "
            f"median {wb['median_us']:.1f} us, p99 {wb['p99_us']:.1f} us over {wb['calls']} calls",
        ]
        if "ratio_wb_step_over_peer" in result:
            r = result["ratio_wb_step_over_peer"]
            lines.append(
                f"  ratio wb step / placo: {r['vs_solve']:.2f} x solve, {r['vs_iteration']:.2f} x iteration"
            )
    sol = result.get("solution_vs_peer")
    if sol:
        lines.append(
            f"  same frames ({sol['frames']}, {sol['iterations']} steps from StandInit): hands apart median "
            f"{1e3 * sol['hands_apart_median_m']:.1f} mm (max {1e3 * sol['hands_apart_max_m']:.1f}); "
            f"error to target wb {1e3 * sol['wb_error_median_m']:.1f} "
            f"(max {1e3 * sol['wb_error_max_m']:.1f}), "
            f"placo {1e3 * sol['placo_error_median_m']:.1f} (max {1e3 * sol['placo_error_max_m']:.1f}) mm"
        )
    lines += ["", "tick breakdown (one instrumented run; mean us per tick; per-call medians):"]
    for solver, b in result["breakdown"].items():
        parts = b["per_tick_mean_us"]
        calls = b["per_call"]
        shown = ", ".join(
            f"{k} {v:.0f}" + (f" ({calls[k]['median_us']:.0f}/call)" if k in calls else "")
            for k, v in parts.items()
        )
        lines.append(f"  {solver:8s} tick mean {b['tick_mean_us']:.0f}: {shown}")
    if "end_to_end" in result:
        lines += ["", "end to end on 01_01 (kinematic NAO):"]
        for solver, e in result["end_to_end"].items():
            lines.append(
                f"  controller.run {solver:6s}: {e['clip_frames']} frames, {e['ticks']} ticks in "
                f"{e['run_wall_s']:.2f} s -> {e['frames_per_s']:.0f} frames/s, "
                f"{e['ticks_per_s']:.0f} ticks/s "
                f"(loop only {e['loop_ticks_per_s']:.0f} ticks/s)"
            )
        cli = result.get("cli", {})
        if "wall_s" in cli:
            lines.append(f"  {cli['command']}: {cli['wall_s']:.2f} s -> {cli['frames_per_s']:.0f} frames/s")
        else:
            lines.append(f"  naoteleop run: {cli.get('skipped') or cli.get('error')}")
    demo = result["demo"]
    lines.append("")
    if "skipped" in demo:
        lines.append(f"demo memory: skipped ({demo['skipped']})")
    else:
        verdict = "under" if demo["under_goal"] else "OVER"
        lines.append(
            f"demo memory: {demo['command']}: peak RSS {demo['peak_rss_mb']:.0f} MB ({verdict} the "
            f"{demo['goal_mb']:.0f} MB goal), {demo['wall_s']:.0f} s, exit {demo['exit']}"
            + (f": {demo['error']}" if "error" in demo else "")
        )
    return "\n".join(lines)


def markdown(result: Mapping[str, Any]) -> str:
    """The README table (bench/results/teleop_bench.md) of :func:`measure`'s figures."""
    m = result["machine"]
    solvers = list(result["tick"])
    peer = result["peer"]
    ratio = result.get("ratio_ours_over_peer", {})
    head = "| | " + " | ".join(solvers) + " |\n| --- |" + " --- |" * len(solvers)
    rows = [
        "| controller tick, median / p99 [us] | "
        + " | ".join(
            f"{result['tick'][s]['median_us']:.0f} / {result['tick'][s]['p99_us']:.0f}" for s in solvers
        )
        + " |",
        "| tick / placo solve (goal <= 1) | "
        + " | ".join(f"**{ratio[s]['vs_solve']:.1f}**" if s in ratio else "-" for s in solvers)
        + " |",
    ]
    b = result.get("breakdown", {})
    if b:
        parts = ("retarget", "reachable", "arm_ik_step", "balance", "wb_step")

        def per_call(s: str) -> str:
            calls = b[s]["per_call"]
            return " / ".join(f"{calls[k]['median_us']:.0f}" if k in calls else "-" for k in parts)

        rows.append(
            "| 01_01, median per call [us]: retarget / reachable / arm IK step / balance / wb step | "
            + " | ".join(per_call(s) for s in solvers)
            + " |"
        )
    text = [f"Measured {m['date']}, {m['cpus']} shared cores, load {m['load_average']} -> "
            f"{m.get('load_average_end')}; medians.", "", head, *rows, ""]  # fmt: skip
    wb = result.get("wb_step")
    if "skipped" in peer:
        text.append(f"placo: skipped ({peer['skipped']}).")
    else:
        text.append(
            f"placo {peer['placo']} whole-body step (solve(True)) in the same run: median "
            f"{peer['solve_median_us']:.1f} us, p99 {peer['solve_p99_us']:.0f} us; with update_kinematics "
            f"{peer['iteration_median_us']:.1f} us."
        )
    if wb:
        line = (
            f"The wb step alone (kinematics, QP, integration; placo's task and targets): median "
            f"{wb['median_us']:.1f} us, p99 {wb['p99_us']:.0f} us"
        )
        if "ratio_wb_step_over_peer" in result:
            r = result["ratio_wb_step_over_peer"]
            line += f", **{r['vs_solve']:.2f}x** placo's solve ({r['vs_iteration']:.2f}x its iteration)"
        text.append(line + ".")
    sol = result.get("solution_vs_peer")
    if sol:
        text.append(
            f"Same frames ({sol['frames']} of the 01_01 run, {sol['iterations']} steps each from StandInit): "
            f"the two solvers' hands end {1e3 * sol['hands_apart_median_m']:.1f} mm apart (median; max "
            f"{1e3 * sol['hands_apart_max_m']:.1f}); error to the target wb "
            f"{1e3 * sol['wb_error_median_m']:.1f} mm (max {1e3 * sol['wb_error_max_m']:.1f}), "
            f"placo {1e3 * sol['placo_error_median_m']:.1f} mm (max {1e3 * sol['placo_error_max_m']:.1f})."
        )
    return "\n".join(text) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument(
        "--write", action="store_true", help="also write bench/results/teleop_bench.{json,md}"
    )
    parser.add_argument(
        "--quick",
        action="store_true",
        help="short smoke run (one round, 3 s of the clip, no CLI run, no demo)",
    )
    parser.add_argument("--no-demo", action="store_true", help="skip the demo's memory (about a minute)")
    parser.add_argument("--no-peer", action="store_true", help="skip placo")
    parser.add_argument("--no-cli", action="store_true", help="skip the naoteleop run subprocess")
    parser.add_argument("--rounds", type=int, default=2, help="ours blocks per solver (default 2)")
    parser.add_argument("--peer-calls", type=int, default=None, help="placo calls per block (default 2500)")
    args = parser.parse_args()
    if args.rounds < 1:
        parser.error("--rounds must be >= 1")
    result = measure(args)
    print(json.dumps(result, indent=2) if args.json else table(result))
    if args.write:
        RESULTS.mkdir(parents=True, exist_ok=True)
        (RESULTS / "teleop_bench.json").write_text(json.dumps(result, indent=1) + "\n")
        (RESULTS / "teleop_bench.md").write_text(markdown(result))
        note(f"wrote {RESULTS / 'teleop_bench.json'} and .md")


if __name__ == "__main__":
    main()

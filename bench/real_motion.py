"""Real motion, followed safely: every corpus clip on both simulated backends with every solver.

    .venv/bin/python bench/real_motion.py [--write] [--clips NAME ...] [--backends kinematic mujoco]
        [--solvers dq matrix] [--jobs 2] [--table-only]

The corpus is ``data/corpus`` (``bench/make_corpus.py`` builds it; ``corpus.json`` lists the
clips and which are held out). Per clip the raw arm targets (batch :func:`retarget.retarget`,
the same as the controller's streaming retargeter) and their closest reachable points from the
independent reference (``tests/reach_reference.py``: URDF kinematics, a dense joint grid refined
by ``scipy.optimize.least_squares`` from several starts; no naoteleop solver) are computed once;
then each backend x solver runs :func:`controller.run` and we report:

* ``fell``; the controller's own ``refused_lifts`` / ``limited_s`` where it reports them;
* ``lifts``: the person's one-leg periods (retargeted support not double for >= 0.3 s) and the
  robot's ``lift_latency_s`` for each: from the person's ankle rising above 5 % of the leg length
  to the robot's swing sole 10 mm above the support sole (FK of the measured joints);
* arm error against the reference [mm]: |gripper at the measured joints - reference closest
  point of the tick's frame| over the tracking ticks (the reference on every ``--ref-stride``-th
  frame, default 3), RMS and max of both arms (``ref``); the same at the *commanded* joints
  (``cmd``: what the controller sent; on MuJoCo, where ``dq`` and ``matrix`` send the arms'
  commands the servos' lag ahead, that command runs ahead of the reference when the arm moves
  fast, and ``ref`` minus ``cmd`` is what the servos still lose);
  the controller's own tracking error (against its targets) and the ``imitation_error`` (raw
  targets);
* ``jumps``: frames where an arm's target moved more than 30 mm while the raw target moved less
  (:func:`frame_jumps`);
* ``interventions`` (samples the safety layer changed) and the run's wall time.

Solvers: ``controller.SOLVERS`` when the controller exposes it (a whole-body ``wb`` included;
not ``controller.ROBOT_SOLVER``, the robot's own IK, which needs NAOqi), else ``ik.SOLVERS``.
Processes: at most 2 (``--jobs``).
"""

from __future__ import annotations

import argparse
import json
import math
import platform
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tests"))  # the independent reference lives beside the tests

CORPUS = ROOT / "data" / "corpus"
RESULTS = ROOT / "bench" / "results"
ARMS = ("LArm", "RArm")
JUMP_M = 0.03
LIFT_SOLE_M = 0.01


def solver_list() -> tuple[str, ...]:
    from naoteleop import controller, ik

    robot_own = getattr(controller, "ROBOT_SOLVER", None)  # the robot's own IK needs a real NAOqi
    return tuple(s for s in getattr(controller, "SOLVERS", ik.SOLVERS) if s != robot_own)


def _frame_of_tick(frame_times: np.ndarray, tick_times: np.ndarray) -> np.ndarray:
    return np.clip(np.searchsorted(frame_times, tick_times + 1e-9, side="right") - 1, 0, len(frame_times) - 1)


def person_lifts(motion: Any, targets: Any) -> list[tuple[float, float, str]]:
    """(person's lift time, end of the one-leg period, support side) of each one-leg period."""
    out = []
    t0 = float(motion.times[0])
    leg = motion.leg_length()
    for side in ("left", "right"):
        swing = "right_foot" if side == "left" else "left_foot"
        stand = "left_foot" if side == "left" else "right_foot"
        dz = motion.joint(swing)[:, 2] - motion.joint(stand)[:, 2]
        for start, end in targets.support_periods(side):
            if end - start < 0.3:
                continue
            times = motion.times - t0
            window = (times >= start - 0.3) & (times <= end) & (dz > 0.05 * leg)
            lift_t = float(times[np.argmax(window)]) if window.any() else start
            out.append((lift_t, end, side))
    return sorted(out)


def robot_lift_latencies(log: Any, lifts: list[tuple[float, float, str]]) -> list[float | None]:
    from naoteleop import balance

    names = log.joint_names
    out: list[float | None] = []
    for lift_t, end, side in lifts:
        swing = "right" if side == "left" else "left"
        latency = None
        for k in np.nonzero((log.times >= lift_t - 0.3) & (log.times <= end + 0.5))[0]:
            angles = dict(zip(names, log.measured[k].tolist(), strict=True))
            if balance.sole_clearances(angles, side)[swing] > LIFT_SOLE_M:
                latency = max(float(log.times[k]) - lift_t, 0.0)
                break
        out.append(latency)
    return out


def frame_jumps(tick_targets: np.ndarray, raw: np.ndarray, frame_of_tick: np.ndarray) -> int:
    """Frames where an arm's target moved more than :data:`JUMP_M` from the previous frame's while
    the raw target moved less (the Done-when's measure, per frame). A frame's target is the
    tick's target at the first tracking tick of that frame (carried forward by its velocity for
    less than a tick); a frame without a tracking tick is skipped. (Counting per tick instead
    counted a punch at 3.5 m/s as jumps: its target moves 35 mm a tick between two frames, while
    the frame-held raw target moves 0 mm.)"""
    tracking = np.all(np.isfinite(tick_targets), axis=1)
    first = np.nonzero(tracking & np.r_[True, frame_of_tick[1:] != frame_of_tick[:-1]])[0]
    frames = frame_of_tick[first]
    step = np.linalg.norm(np.diff(tick_targets[first], axis=0), axis=1)
    raw_step = np.linalg.norm(raw[frames[1:]] - raw[frames[:-1]], axis=1)
    return int(np.sum((step > JUMP_M) & (raw_step < JUMP_M)))


def run_clip(
    clip: dict[str, Any], backends: list[str], solvers: list[str], ref_stride: int = 1
) -> list[dict[str, Any]]:
    import reach_reference as ref

    from naoteleop import controller, retarget, sources
    from naoteleop.robots.base import make_robot

    clip_motion = sources.load(str(CORPUS / clip["file"]))
    # the run starts at the clip's continuous motion (a leading T-pose frame is skipped and the
    # ready phase reaches the next one): the reference and the raw targets start there too, and
    # the ticks' times count from that frame (else tick 0 is compared with the T-pose frame)
    skipped = controller.continuous_start(clip_motion)
    motion = clip_motion[skipped:]
    targets = retarget.retarget(motion)
    frame_times = np.asarray(motion.times) - float(motion.times[0])
    t0 = time.perf_counter()
    sampled = {c: targets.points[c].copy() for c in ARMS}
    for c in ARMS:
        sampled[c][np.arange(len(frame_times)) % ref_stride != 0] = np.nan  # reference on every k-th frame
    reference = {c: ref.closest_reachable_series(c, sampled[c]) for c in ARMS}
    ref_s = time.perf_counter() - t0
    lifts = person_lifts(motion, targets)
    rows = []
    for backend in backends:
        for solver in solvers:
            config = controller.ControllerConfig(solver=solver)
            log = controller.run(clip_motion, make_robot(backend), config)
            metrics = controller.run_metrics(log)
            assert metrics.get("skipped_leading_frames", 0) == skipped, (clip["name"], metrics)
            fi = _frame_of_tick(frame_times, log.times)
            err_ref, err_cmd, jumps, own = [], [], 0, []
            for c in ARMS:
                tracking = np.all(np.isfinite(log.targets[c]), axis=1)
                has_ref = tracking & np.all(np.isfinite(reference[c][fi]), axis=1)
                e = np.linalg.norm(log.reached[c] - reference[c][fi], axis=1)[has_ref]
                err_ref.append(e)
                cols = [log.joint_names.index(n) for n in ref.arm_path(c).names]
                at_command = ref.gripper_positions(c, log.commanded[:, cols])  # URDF FK, not ours
                err_cmd.append(np.linalg.norm(at_command - reference[c][fi], axis=1)[has_ref])
                own_e = np.linalg.norm(log.reached[c] - log.targets[c], axis=1)[tracking]
                own.append(own_e)
                jumps += frame_jumps(log.targets[c], targets.points[c], fi)
            e_all = np.concatenate(err_ref) if err_ref else np.zeros(0)
            cmd_all = np.concatenate(err_cmd) if err_cmd else np.zeros(0)
            own_all = np.concatenate(own)
            imitation = metrics.get("imitation_error") or {}
            latencies = metrics.get("lift_latency_s")
            if latencies is None:
                latencies = robot_lift_latencies(log, lifts)
            rows.append(
                {
                    "clip": clip["name"], "rig": clip["rig"], "held_out": clip["held_out"],
                    "backend": backend, "solver": solver, "fell": bool(metrics.get("fell")),
                    "duration_s": float(frame_times[-1]), "skipped_leading_frames": skipped,
                    "lifts": len(lifts), "lift_latency_s": latencies,
                    "refused_lifts": metrics.get("refused_lifts"), "limited_s": metrics.get("limited_s"),
                    "arm_ref_rms_m": float(np.sqrt(np.mean(e_all**2))) if len(e_all) else None,
                    "arm_ref_max_m": float(np.max(e_all)) if len(e_all) else None,
                    "arm_cmd_ref_rms_m": float(np.sqrt(np.mean(cmd_all**2))) if len(cmd_all) else None,
                    "arm_cmd_ref_max_m": float(np.max(cmd_all)) if len(cmd_all) else None,
                    "arm_own_rms_m": float(np.sqrt(np.mean(own_all**2))) if len(own_all) else None,
                    "arm_own_max_m": float(np.max(own_all)) if len(own_all) else None,
                    "imitation_rms_m": max((v["rms_error_m"] for v in imitation.values()), default=None),
                    "target_jumps": jumps,
                    "interventions": metrics.get("safety_interventions"),
                    "tracked_fraction": metrics.get("tracked_fraction"),
                    "wall_s": metrics.get("wall_s"), "reference_s": ref_s,
                }
            )  # fmt: skip
            print(f"{clip['name']} {backend} {solver}: fell={rows[-1]['fell']}", file=sys.stderr, flush=True)
    return rows


def _mm(v: float | None) -> str:
    return "-" if v is None or not math.isfinite(v) else f"{1000 * v:.0f}"


def _latencies(v: list[float | None]) -> str:
    if not v:
        return "-"
    return " ".join("miss" if x is None else f"{x:.2f}" for x in v)


def table(rows: list[dict[str, Any]]) -> str:
    head = (
        "| clip | rig | backend | solver | fell | lift latency [s] | arm err vs ref RMS / max [mm] "
        "| at the command RMS / max [mm] | own RMS / max [mm] | imitation RMS [mm] | jumps | interventions "
        "| limited [s] | wall [s] |\n"
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n"
    )
    lines = [
        f"| {r['clip']} | {r['rig']} | {r['backend']} | {r['solver']} | {'**yes**' if r['fell'] else 'no'} "
        f"| {_latencies(r['lift_latency_s'])} | {_mm(r['arm_ref_rms_m'])} / {_mm(r['arm_ref_max_m'])} "
        f"| {_mm(r.get('arm_cmd_ref_rms_m'))} / {_mm(r.get('arm_cmd_ref_max_m'))} "
        f"| {_mm(r['arm_own_rms_m'])} / {_mm(r['arm_own_max_m'])} | {_mm(r['imitation_rms_m'])} "
        f"| {r['target_jumps']} | {r['interventions']} | "
        f"{'-' if r['limited_s'] is None else format(r['limited_s'], '.1f')} | {r['wall_s']:.1f} |"
        for r in rows
    ]
    return head + "\n".join(lines) + "\n"


def summary(rows: list[dict[str, Any]]) -> str:
    out = ["| set | backend | solver | clips | falls | worst arm max vs ref [mm] | at the command [mm] "
           "| lifts made / the person's | worst latency of those [s] |",
           "|---|---|---|---|---|---|---|---|---|"]  # fmt: skip
    for held in (False, True):
        for backend in sorted({r["backend"] for r in rows}):
            for solver in sorted({r["solver"] for r in rows}):
                sel = [
                    r
                    for r in rows
                    if r["held_out"] == held and r["backend"] == backend and r["solver"] == solver
                ]
                if not sel:
                    continue
                lat = [x for r in sel for x in r["lift_latency_s"]]
                made = [x for x in lat if x is not None]
                worst = f"{max(made):.2f}" if made else "-"
                worst_err = max((r["arm_ref_max_m"] or 0.0) for r in sel)
                worst_cmd = max((r.get("arm_cmd_ref_max_m") or 0.0) for r in sel)
                out.append(
                    f"| {'held out' if held else 'tuning'} | {backend} | {solver} | {len(sel)} "
                    f"| {sum(r['fell'] for r in sel)} | {_mm(worst_err)} | {_mm(worst_cmd)} "
                    f"| {len(made)} / {len(lat)} | {worst} |"
                )
    return "\n".join(out) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--write", action="store_true", help="write bench/results/real_motion.{json,md}")
    parser.add_argument("--clips", nargs="*")
    parser.add_argument("--backends", nargs="*", default=["kinematic", "mujoco"])
    parser.add_argument("--solvers", nargs="*", default=None)
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--ref-stride", type=int, default=3, help="reference on every k-th frame")
    parser.add_argument(
        "--table-only", action="store_true",
        help="rebuild the tables from bench/results/real_motion.json (no run; with --write, the .md only)",
    )  # fmt: skip
    args = parser.parse_args()
    index = json.loads((CORPUS / "corpus.json").read_text())["clips"]
    clips = [c for c in index if not args.clips or c["name"] in args.clips]
    solvers = args.solvers or list(solver_list())
    t0 = time.perf_counter()
    jobs = max(1, min(args.jobs, 2))
    if args.table_only:
        rows = json.loads((RESULTS / "real_motion.json").read_text())["runs"]
        rows = [r for r in rows if r["clip"] in {c["name"] for c in clips}]
    else:
        with ProcessPoolExecutor(jobs) as pool:
            futures = [pool.submit(run_clip, c, args.backends, solvers, args.ref_stride) for c in clips]
            rows = [r for f in futures for r in f.result()]
    tuning = [r for r in rows if not r["held_out"]]
    held = [r for r in rows if r["held_out"]]
    md = (
        "Corpus: " + f"{len(clips)} clips ({sum(c['held_out'] for c in clips)} held out), "
        + f"{len({c['rig'] for c in clips})} rigs; errors against the independent reference.\n\n"
        + summary(rows) + "\n**Tuning clips**\n\n" + table(tuning)
        + ("\n**Held-out clips** (never tuned on)\n\n" + table(held) if held else "")
    )  # fmt: skip
    print(md)
    if args.write and args.table_only:
        (RESULTS / "real_motion.md").write_text(md)
    elif args.write:
        RESULTS.mkdir(parents=True, exist_ok=True)
        meta = {
            "date": datetime.now(UTC).isoformat(timespec="seconds"),
            "machine": f"{platform.machine()}, {platform.python_version()}, 2 shared cores",
            "jobs": jobs, "wall_s": time.perf_counter() - t0,
        }  # fmt: skip
        (RESULTS / "real_motion.json").write_text(json.dumps({"meta": meta, "runs": rows}, indent=1) + "\n")
        (RESULTS / "real_motion.md").write_text(md)


if __name__ == "__main__":
    main()

"""Does "no fall" hold when the NAO's servos are not the simulated ones?

    .venv/bin/python bench/servo_sensitivity.py [--write] [--clips NAME ...] [--solvers dq matrix] [--jobs 2]

The corpus runs (``bench/real_motion.py``) show no fall on the MuJoCo NAO, whose joints are
position actuators with the gains of ``robots/mujoco_model.py`` (legs kp 150 N m/rad, kv 3 N m
s/rad; arms kp 15, kv 0.3). Those gains are estimates, and a real NAO's servos differ. This
script runs every corpus clip on the MuJoCo NAO with the servo gains changed, one variant at a
time (the controller unchanged), and counts the falls and the worst arm error against the
controller's own targets. Writes ``bench/results/servo_sensitivity.{json,md}`` with ``--write``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import figures  # bench/figures.py: --write

ROOT = Path(__file__).resolve().parent.parent
CORPUS = ROOT / "data" / "corpus"

VARIANTS: dict[str, dict[str, float]] = {
    "as simulated": {},
    "legs kp x0.7": {"leg_kp": 0.7},
    "legs kp x1.5": {"leg_kp": 1.5},
    "legs kp x2": {"leg_kp": 2.0},
    "legs kv x0.5": {"leg_kv": 0.5},
    "legs kv x0.3": {"leg_kv": 0.3},
    "legs kv x2": {"leg_kv": 2.0},
    "arms kp x0.7": {"arm_kp": 0.7},
    "arms kp x0.7, told x1": {"arm_kp": 0.7},
    "arms kp x1.5, told x1": {"arm_kp": 1.5},
}
"""Each variant's factors on the model's gains (``MujocoRobot`` keyword -> factor). The balance's
``double_tilt_p_gain`` was chosen against legs kp x1.5 and kv x0.5 on the tuning clips; kp x2 and
kv x0.3 were added after, as a check beyond what it was chosen on."""

TOLD_NOMINAL = frozenset({"arms kp x0.7, told x1", "arms kp x1.5, told x1"})
"""Variants whose robot tells the controller the model's arm gains, not its own: the servo lead
and the torque feed-forward (``Robot.arm_servo_lag_s``, ``arm_servo_stiffness``) then assume a
stiffer (x0.7) or a softer (x1.5: each offset 1.5 times too large) servo than the one there."""


def _plan_once() -> None:
    """From now on this worker's :func:`naoteleop.controller.lookahead.plan_arms` plans once per
    config (the clip run next is the same for every variant; the plan depends on the clip and
    the config, not on the servos)."""
    from naoteleop.controller import lookahead

    planner = getattr(lookahead.plan_arms, "__wrapped__", lookahead.plan_arms)
    plans: dict[Any, Any] = {}

    def plan_arms(motion: Any, config: Any, initial: Any, n_ticks: int, **options: Any) -> Any:
        key = (repr(config), repr(sorted(initial.items())), n_ticks, repr(sorted(options.items())))
        if key not in plans:
            plans[key] = planner(motion, config, initial, n_ticks, **options)
        return plans[key]

    plan_arms.__wrapped__ = planner  # type: ignore[attr-defined]
    lookahead.plan_arms = plan_arms  # type: ignore[assignment]


def run_clip(clip: dict[str, Any], solver: str) -> list[dict[str, Any]]:
    from naoteleop import controller, sources
    from naoteleop.robots import mujoco_model
    from naoteleop.robots.mujoco_sim import MujocoRobot

    nominal = {
        "leg_kp": mujoco_model.LEG_KP, "arm_kp": mujoco_model.ARM_KP,
        "leg_kv": mujoco_model.LEG_KV, "arm_kv": mujoco_model.ARM_KV,
    }  # fmt: skip
    motion = sources.load(str(CORPUS / clip["file"]))
    _plan_once()  # a fresh cache for this clip
    rows = []
    for variant, factors in VARIANTS.items():
        gains = {k: v * factors.get(k, 1.0) for k, v in nominal.items()}
        robot = MujocoRobot(**gains)
        if variant in TOLD_NOMINAL:  # what MujocoRobot() tells of its arms (robots/mujoco_sim.py)
            robot.arm_servo_stiffness = nominal["arm_kp"]
            robot.arm_servo_lag_s = mujoco_model.servo_lag_s(nominal["arm_kp"], nominal["arm_kv"])
        log = controller.run(motion, robot, controller.ControllerConfig(solver=solver))
        metrics = controller.run_metrics(log)
        arms = [metrics["chains"][c]["max_error_m"] for c in ("LArm", "RArm")]  # against own targets
        rows.append(
            {
                "clip": clip["name"], "held_out": clip["held_out"], "solver": solver, "variant": variant,
                "gains": gains,
                "fell": bool(metrics.get("fell")), "max_tilt_deg": metrics.get("max_torso_tilt_deg"),
                "arm_own_max_m": max((e for e in arms if e is not None), default=None),
            }
        )  # fmt: skip
        print(f"{clip['name']} {solver} {variant}: fell={rows[-1]['fell']}", file=sys.stderr, flush=True)
    return rows


def table(rows: list[dict[str, Any]], solvers: list[str]) -> str:
    out = [
        f"Every corpus clip on the MuJoCo NAO (solvers {', '.join(f'`{s}`' for s in solvers)}) with "
        "the servo gains changed, one variant at a time; the controller is unchanged (it reads from "
        "the robot the arms' servo lag and stiffness that it leads and offsets them by; the \"told "
        "x1\" variants' robot tells it the model's instead).\n",
        "| servos | runs | falls | runs that fell | worst arm error vs own targets [mm] |",
        "|---|---|---|---|---|",
    ]
    for variant in VARIANTS:
        sel = [r for r in rows if r["variant"] == variant]
        fell = [f"{r['clip']}{' (held out)' * r['held_out']} {r['solver']}" for r in sel if r["fell"]]
        worst = max((r["arm_own_max_m"] or 0.0) for r in sel)
        out.append(
            f"| {variant} | {len(sel)} | {len(fell)} | {', '.join(fell) or '-'} | {1000 * worst:.0f} |"
        )
    return "\n".join(out) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--write", action="store_true", help="write bench/results/servo_sensitivity.{json,md}"
    )
    parser.add_argument("--clips", nargs="*")
    parser.add_argument("--solvers", nargs="+", default=["dq", "matrix"])
    parser.add_argument("--jobs", type=int, default=2)
    args = parser.parse_args()
    index = json.loads((CORPUS / "corpus.json").read_text())["clips"]
    clips = [c for c in index if not args.clips or c["name"] in args.clips]
    started, t0 = figures.now(), time.perf_counter()
    with ProcessPoolExecutor(max(1, min(args.jobs, 2))) as pool:
        futures = [pool.submit(run_clip, c, s) for c in clips for s in args.solvers]
        rows = [r for f in futures for r in f.result()]
    md = table(rows, args.solvers)
    print(md)
    if args.write:
        raw = {"solvers": args.solvers, "wall_s": time.perf_counter() - t0, "runs": rows}
        figures.write("servo_sensitivity", raw, md, started=started)


if __name__ == "__main__":
    main()

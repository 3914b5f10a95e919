"""Benchmark of the IK control step: median microseconds per `naoteleop.ik.step` for each solver
and chain, against DQRobotics' own `DQ_PseudoinverseController` on the same chain and target.

The peer and ours are timed in turn, in interleaved blocks, in the same run (these machines have
slow phases); each figure is the median over blocks of the per-step mean inside a block.

    .venv/bin/python bench/run.py            # a table
    .venv/bin/python bench/run.py --json     # the figures as JSON
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from collections.abc import Callable

import figures  # bench/figures.py: --write
import numpy as np

from naoteleop import ik, kinematics, nao

GAIN, DAMPING, DT = 10.0, 0.01, 0.01


def _target_and_start(chain: str) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(3)
    lower, upper = nao.limits(chain)
    q_target = lower + (0.25 + 0.5 * rng.random(len(lower))) * (upper - lower)
    return kinematics.fk(chain, q_target)[:3, 3], ik.default_start(chain)


def _ours(chain: str, method: str) -> Callable[[int], None]:
    target, q_start = _target_and_start(chain)

    def run(steps: int) -> None:
        q = q_start
        for _ in range(steps):
            q = ik.step(chain, q, target, method, gain=GAIN, damping=DAMPING, dt=DT)

    return run


def _peer(chain: str) -> Callable[[int], None]:
    from dqrobotics.robot_control import ControlObjective, DQ_PseudoinverseController

    target, q_start = _target_and_start(chain)
    controller = DQ_PseudoinverseController(kinematics.dq_robot(chain))
    controller.set_control_objective(ControlObjective.Translation)
    controller.set_gain(GAIN)
    controller.set_damping(DAMPING)
    reference = np.array([0.0, *target])

    def run(steps: int) -> None:
        q = q_start
        for _ in range(steps):
            q = q + DT * controller.compute_setpoint_control_signal(q, reference)

    return run


def measure(steps: int, blocks: int) -> dict[str, object]:
    block = max(1, steps // blocks)
    cases: dict[str, Callable[[int], None]] = {}
    for chain in nao.CHAINS:
        cases[f"{chain}/peer"] = _peer(chain)
        for method in ik.SOLVERS:
            cases[f"{chain}/{method}"] = _ours(chain, method)
    samples: dict[str, list[float]] = {name: [] for name in cases}
    for run in cases.values():  # warm-up
        run(50)
    for _ in range(blocks):
        for name, run in cases.items():
            t0 = time.perf_counter_ns()
            run(block)
            samples[name].append((time.perf_counter_ns() - t0) / block / 1e3)
    result: dict[str, object] = {"steps_per_case": block * blocks, "blocks": blocks, "chains": {}}
    chains: dict[str, dict[str, float]] = {}
    for chain in nao.CHAINS:
        peer = statistics.median(samples[f"{chain}/peer"])
        row = {"peer_us": round(peer, 3)}
        for method in ik.SOLVERS:
            ours = statistics.median(samples[f"{chain}/{method}"])
            row[f"{method}_us"] = round(ours, 3)
            row[f"{method}_over_peer"] = round(ours / peer, 3)
        chains[chain] = row
    result["chains"] = chains
    result["goal"] = "dq step within 2x of DQ_PseudoinverseController (dq_over_peer <= 2)"
    return result


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--steps", type=int, default=20000, help="steps per case (default 20000)")
    parser.add_argument("--blocks", type=int, default=20, help="interleaved blocks (default 20)")
    parser.add_argument("--json", action="store_true", help="print JSON")
    parser.add_argument(
        "--write",
        action="store_true",
        help="write bench/results/ik_step.{json,md} (for the READMEs: make figures)",
    )
    args = parser.parse_args(argv)
    started = figures.now()
    result = measure(args.steps, args.blocks)
    if args.write:
        rows = [
            (chain, f"{r['peer_us']:.2f}", f"{r['dq_us']:.2f}", f"{r['dq_over_peer']:.2f}",
             f"{r['matrix_us']:.2f}", f"{r['matrix_over_peer']:.2f}")
            for chain, r in result["chains"].items()  # type: ignore[attr-defined]
        ]  # fmt: skip
        header = (
            "chain",
            "DQRobotics [us]",
            "dq [us]",
            "dq / DQRobotics",
            "matrix [us]",
            "matrix / DQRobotics",
        )
        note = (
            f"One IK control step, median of {result['blocks']} interleaved blocks"
            f" ({result['steps_per_case']} steps per case)."
        )
        figures.write("ik_step", result, note + "\n\n" + figures.table(header, rows), started=started)
    if args.json:
        print(json.dumps(result, indent=2))
        return 0
    print(f"median us per step over {result['blocks']} blocks ({result['steps_per_case']} steps per case)")
    print(f"{'chain':6} {'peer':>8} {'dq':>8} {'dq/peer':>8} {'matrix':>8} {'mat/peer':>8}")
    for chain, row in result["chains"].items():  # type: ignore[attr-defined]
        print(
            f"{chain:6} {row['peer_us']:8.2f} {row['dq_us']:8.2f} {row['dq_over_peer']:8.2f} "
            f"{row['matrix_us']:8.2f} {row['matrix_over_peer']:8.2f}"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())

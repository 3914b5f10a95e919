"""Speed of the MuJoCo NAO with the balance controller in the loop.

Runs the right-leg raise (stand, shift, lift, hold, land, recentre) tick by tick at 100 Hz:
read the simulated robot, one :class:`naoteleop.balance.Balancer` update, command, advance 10 ms
(5 physics steps of 2 ms). Prints the medians over repeats of the time per tick [us] and its
parts, and the real-time factor (simulated time / wall time; also / process CPU time, which leaves
out the time other processes on the shared cores took, and 10 ms / median tick).
``--json`` prints one JSON object.

    .venv/bin/python bench/sim_bench.py [--repeats 3] [--solver dq] [--json]
"""

from __future__ import annotations

import argparse
import json
import statistics
import time

import figures  # bench/figures.py: --write
import numpy as np


def run_once(solver: str, seconds: float) -> dict[str, float]:
    from naoteleop import balance
    from naoteleop.experiments import START_POSTURE
    from naoteleop.robots.mujoco_sim import MujocoRobot

    robot = MujocoRobot(initial=START_POSTURE)
    balancer = balance.Balancer(solver=solver, dt=0.01)
    state = robot.read()
    balancer.reset(state.angles)
    n = round(seconds / 0.01)
    t_read, t_balance, t_sim, t_tick = [], [], [], []
    start = time.perf_counter()
    cpu_start = time.process_time()
    for i in range(n):
        request = "double" if i < 100 or i > n - 250 else "left"
        t0 = time.perf_counter()
        out = balancer.update(
            state.angles, request, np.array([0.0, 0.0, 0.045]), state.torso_angle_x, state.torso_angle_y
        )
        t1 = time.perf_counter()
        robot.command(out.leg_angles)
        robot.advance(0.01)
        t2 = time.perf_counter()
        state = robot.read()
        t3 = time.perf_counter()
        t_balance.append(t1 - t0)
        t_sim.append(t2 - t1)
        t_read.append(t3 - t2)
        t_tick.append(t3 - t0)
    wall = time.perf_counter() - start
    cpu = time.process_time() - cpu_start
    robot.close()
    return {
        "tick_mean_us": wall / n * 1e6,
        "tick_median_us": statistics.median(t_tick) * 1e6,
        "balance_us": statistics.median(t_balance) * 1e6,
        "advance_us": statistics.median(t_sim) * 1e6,
        "read_us": statistics.median(t_read) * 1e6,
        "real_time_factor": seconds / wall,
        "real_time_factor_cpu": seconds / cpu,
        "real_time_factor_median_tick": 0.01 / statistics.median(t_tick),
        "fell": float(state.fell),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--seconds", type=float, default=8.0, help="simulated seconds per repeat")
    parser.add_argument("--solver", default="dq", choices=("dq", "matrix"))
    parser.add_argument("--json", action="store_true")
    parser.add_argument(
        "--write",
        action="store_true",
        help="write bench/results/sim.{json,md} (for the READMEs: make figures)",
    )
    args = parser.parse_args()
    started = figures.now()
    runs = [run_once(args.solver, args.seconds) for _ in range(args.repeats)]
    medians = {key: statistics.median(r[key] for r in runs) for key in runs[0]}
    medians["repeats"] = args.repeats
    medians["solver"] = args.solver  # type: ignore[assignment]
    if args.write:
        m = medians
        rows = [
            ("per 10 ms tick, median / mean [us]", f"{m['tick_median_us']:.0f} / {m['tick_mean_us']:.0f}"),
            ("balancer update [us]", f"{m['balance_us']:.0f}"),
            ("advance: 5 physics steps [us]", f"{m['advance_us']:.0f}"),
            ("read [us]", f"{m['read_us']:.0f}"),
            ("real-time factor: wall clock / CPU time / median tick",
             f"{m['real_time_factor']:.1f} / {m['real_time_factor_cpu']:.1f}"
             f" / {m['real_time_factor_median_tick']:.1f}"),
        ]  # fmt: skip
        note = (
            f"The MuJoCo NAO with the balancer in the loop (right-leg raise, {args.solver}),"
            f" {args.seconds:g} s simulated, median of {args.repeats} repeats."
        )
        figures.write("sim", medians, note + "\n\n" + figures.table(("", "value"), rows), started=started)
    if args.json:
        print(json.dumps(medians))
        return
    print(f"MuJoCo NAO + balancer ({args.solver}), {args.seconds} s simulated, median of {args.repeats}:")
    print(
        f"  per 10 ms tick   {medians['tick_median_us']:8.0f} us median, "
        f"{medians['tick_mean_us']:.0f} us mean"
    )
    print(f"  balancer update  {medians['balance_us']:8.0f} us")
    print(f"  advance (5 steps){medians['advance_us']:8.0f} us")
    print(f"  read             {medians['read_us']:8.0f} us")
    print(f"  real-time factor {medians['real_time_factor']:8.1f} x wall clock (other processes included)")
    print(f"                   {medians['real_time_factor_cpu']:8.1f} x process CPU time")
    print(f"                   {medians['real_time_factor_median_tick']:8.1f} x from the median tick")


if __name__ == "__main__":
    main()

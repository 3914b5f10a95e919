"""Wire latency of the NAOqi backend on loopback: from the moment a joint target is handed to
``NaoqiRobot.command`` until the virtual NAO's ``setAngles`` handler receives it.

Both ends run in this process (or, with ``--server-process``, the virtual NAO runs in a child
process, so that it does not compete with the client for the GIL, as a real robot would not)
and read the same clock (``time.perf_counter_ns``, CLOCK_MONOTONIC on Linux). Each command
carries its sequence number in its values (RShoulderPitch = -2.0 + 0.001 * (i mod 4000),
RElbowYaw = -2.0 + 0.001 * (i div 4000)), so the arrivals are matched to their commands even when
commands were coalesced. The loop is the controller's: read, command, advance (wall-clock tick).

Usage: .venv/bin/python bench/naoqi_latency.py [--count 2000] [--rate 100] [--server-process] [--json]
Goal: p99 < 2 ms.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import time

import figures  # bench/figures.py: --write

from naoteleop.robots.naoqi import NaoqiRobot
from naoteleop.robots.virtual_nao import VirtualNao

STEP = 0.001
BASE = -2.0
WRAP = 4000
MARK = "ARRIVAL"


def encode(i: int) -> dict[str, float]:
    return {"RShoulderPitch": BASE + STEP * (i % WRAP), "RElbowYaw": BASE + STEP * (i // WRAP)}


def decode(values: dict[str, float]) -> int:
    low = round((values["RShoulderPitch"] - BASE) / STEP)
    high = round((values["RElbowYaw"] - BASE) / STEP)
    return high * WRAP + low


def percentile(sorted_values: list[float], q: float) -> float:
    if not sorted_values:
        return float("nan")
    k = min(len(sorted_values) - 1, max(0, round(q / 100.0 * (len(sorted_values) - 1))))
    return sorted_values[k]


def serve_and_report() -> int:
    """Child mode: serve a virtual NAO, print its URL, and after stdin closes print the setAngles
    arrivals as JSON lines ``[time_ns, {joint: value}]`` and the number of limit violations."""
    with VirtualNao() as virtual:
        print(virtual.url, flush=True)
        sys.stdin.read()
        for call in virtual.calls_to("setAngles"):
            names, values, _ = call.args
            print(MARK, json.dumps([call.time_ns, dict(zip(names, values, strict=True))]))
        print(MARK, json.dumps(["violations", len(virtual.limit_violations)]), flush=True)
    return 0


def drive(url: str, count: int, period: float) -> tuple[list[int], list[int], list[int], int]:
    """The controller-like loop; (send times [ns], command() durations, read() durations, coalesced)."""
    sent_ns: list[int] = []
    command_ns: list[int] = []
    read_ns: list[int] = []
    robot = NaoqiRobot(url=url)
    try:
        robot.wake_up()
        for i in range(count):
            t0 = time.perf_counter_ns()
            robot.read()
            t1 = time.perf_counter_ns()
            sent_ns.append(time.perf_counter_ns())
            robot.command(encode(i))
            command_ns.append(time.perf_counter_ns() - sent_ns[-1])
            read_ns.append(t1 - t0)
            robot.advance(period)
        for _ in range(20):  # let the last calls arrive
            robot.advance(period)
        coalesced = robot.coalesced_count
    finally:
        robot.close()
    return sent_ns, command_ns, read_ns, coalesced


def run(count: int, rate_hz: float, server_process: bool = False) -> dict[str, float | int | bool]:
    period = 1.0 / rate_hz
    arrivals: list[tuple[int, dict[str, float]]] = []
    if server_process:
        child = subprocess.Popen(
            [sys.executable, __file__, "--serve-only"],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            text=True,
        )
        assert child.stdin is not None and child.stdout is not None
        try:
            url = ""
            while not url.startswith("tcp://"):  # libqi may log to stdout first
                line = child.stdout.readline()
                if not line:
                    raise RuntimeError("the virtual NAO child process exited")
                url = line.strip()
            sent_ns, command_ns, read_ns, coalesced = drive(url, count, period)
            out, _ = child.communicate("", timeout=60)
        finally:
            if child.poll() is None:
                child.kill()
                child.wait()
        violations = -1
        for line in out.splitlines():
            if not line.startswith(MARK):
                continue  # libqi's own log lines
            first, second = json.loads(line[len(MARK) :])
            if first == "violations":
                violations = int(second)
            else:
                arrivals.append((int(first), second))
    else:
        with VirtualNao() as virtual:
            sent_ns, command_ns, read_ns, coalesced = drive(virtual.url, count, period)
            for call in virtual.calls_to("setAngles"):
                names, values, _ = call.args
                arrivals.append((call.time_ns, dict(zip(names, values, strict=True))))
            violations = len(virtual.limit_violations)
    latency_ms = []
    for time_ns, values in arrivals:
        if "RShoulderPitch" not in values or "RElbowYaw" not in values:
            continue  # the rest posture's calls, not ours
        i = decode(values)
        if 0 <= i < count:
            latency_ms.append((time_ns - sent_ns[i]) / 1e6)
    latency_ms.sort()
    command_us = sorted(v / 1e3 for v in command_ns)
    read_us = sorted(v / 1e3 for v in read_ns)
    return {
        "commands": count,
        "rate_hz": rate_hz,
        "server_process": server_process,
        "received": len(latency_ms),
        "coalesced": coalesced,
        "limit_violations": violations,
        "wire_latency_median_ms": statistics.median(latency_ms) if latency_ms else float("nan"),
        "wire_latency_p99_ms": percentile(latency_ms, 99.0),
        "wire_latency_max_ms": latency_ms[-1] if latency_ms else float("nan"),
        "command_call_median_us": statistics.median(command_us),
        "command_call_p99_us": percentile(command_us, 99.0),
        "read_call_median_us": statistics.median(read_us),
        "read_call_p99_us": percentile(read_us, 99.0),
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--count", type=int, default=2000, help="commands to send (default 2000)")
    parser.add_argument("--rate", type=float, default=100.0, help="tick rate [Hz] (default 100)")
    parser.add_argument(
        "--server-process", action="store_true", help="run the virtual NAO in a child process"
    )
    parser.add_argument("--serve-only", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--json", action="store_true", help="print the results as JSON")
    parser.add_argument(
        "--write",
        action="store_true",
        help="write bench/results/naoqi_latency.{json,md} (for the READMEs: make figures)",
    )
    args = parser.parse_args(argv)
    started = figures.now()
    if args.serve_only:
        return serve_and_report()
    if args.count < 1 or args.rate <= 0:
        parser.error("--count must be >= 1 and --rate > 0")
    result = run(args.count, args.rate, args.server_process)
    if args.write:
        r = result
        rows = [
            ("command -> `setAngles` handler [ms]", f"{r['wire_latency_median_ms']:.2f}",
             f"{r['wire_latency_p99_ms']:.2f}", f"{r['wire_latency_max_ms']:.2f}"),
            ("`NaoqiRobot.command()` call [us]", f"{r['command_call_median_us']:.0f}",
             f"{r['command_call_p99_us']:.0f}", ""),
            ("`NaoqiRobot.read()` call [us]", f"{r['read_call_median_us']:.0f}",
             f"{r['read_call_p99_us']:.0f}", ""),
        ]  # fmt: skip
        where = "the virtual NAO in a child process" if r["server_process"] else "the virtual NAO in-process"
        note = (
            f"NAOqi backend on loopback ({where}), {r['commands']} commands at {r['rate_hz']:g} Hz:"
            f" {r['received']} received, {r['coalesced']} coalesced, {r['limit_violations']} limit"
            " violations (goal: p99 < 2 ms)."
        )
        figures.write(
            "naoqi_latency", result, note + "\n\n" + figures.table(("", "median", "p99", "max"), rows),
            started=started,
        )  # fmt: skip
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        where = "server in a child process" if result["server_process"] else "one process"
        print(
            f"NAOqi backend on loopback ({where}), "
            f"{result['commands']} commands at {result['rate_hz']:g} Hz: "
            f"{result['received']} setAngles received ({result['coalesced']} commands coalesced), "
            f"{result['limit_violations']} limit violations"
        )
        print(
            f"  command -> setAngles handler: median {result['wire_latency_median_ms']:.3f} ms, "
            f"p99 {result['wire_latency_p99_ms']:.3f} ms, max {result['wire_latency_max_ms']:.3f} ms "
            "(goal p99 < 2 ms)"
        )
        print(
            f"  NaoqiRobot.command() call: median {result['command_call_median_us']:.1f} us, "
            f"p99 {result['command_call_p99_us']:.1f} us; read(): median "
            f"{result['read_call_median_us']:.1f} us, p99 {result['read_call_p99_us']:.1f} us"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())

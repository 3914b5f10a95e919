"""The whole-body solver's choices, measured, and the three solvers side by side.

    .venv/bin/python bench/wb_bench.py [--write] [--calls 3000] [--no-runs]

1. Kinematics: one pass of frames, Jacobians and CoM at a posture, MuJoCo's C functions
   (``mj_kinematics``, ``mj_comPos``, 4 x ``mj_jacSite``, ``mj_jacSubtreeCom``) against
   numpy (:func:`naoteleop.kinematics.joint_frames` per chain plus cross products); both wrapped
   as :mod:`naoteleop.wholebody` calls them. Interleaved blocks, medians.
2. QP solvers on the wb solver's own QPs (recorded from a run of both-arms and a one-leg stand,
   500 problems): DAQP through its persistent workspace (``daqp.Model.update`` + ``solve``, what
   wb uses), ``daqp.solve`` (a fresh set-up each time), proxsuite's dense ProxQP (``init`` +
   ``solve``) and OSQP (``setup`` + ``solve``); per-call medians and the largest difference of
   each solution to DAQP's.
3. The three solvers side by side in MuJoCo: the seed's three motions and the corpus' fast and
   one-leg clips, ``controller.run`` with matrix, dq and wb: fell, arm imitation error (against
   the raw retargeted targets), lowest CoM margin, time on one foot, median tick.

4. ``--corpus``: every clip of ``data/corpus`` in MuJoCo with dq and wb (two processes): fell,
   arm imitation error, lowest CoM margin, time on one foot, safety-layer interventions.

``--write`` leaves ``bench/results/wb_bench.{json,md}``.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from naoteleop import controller, nao, sources
from naoteleop import wholebody as wbm

REPO = Path(__file__).resolve().parents[1]
RESULTS = REPO / "bench" / "results"
CORPUS_CLIPS = ("mixamo_01_01_fast", "cmu_kicks", "biped_one_leg", "cmu_131_03")
SEED_MOTIONS = ("right-arm-raise", "both-arms", "left-leg-raise")


def note(message: str) -> None:
    print(f"[wb_bench] {message}", file=sys.stderr, flush=True)


def med(values: Any) -> float:
    return float(np.median(np.asarray(values, dtype=float)))


def q0() -> np.ndarray:
    return np.array([nao.STAND_INIT[n] for n in wbm.JOINT_NAMES])


def kinematics_bench(calls: int, blocks: int = 4) -> dict[str, Any]:
    rng = np.random.default_rng(0)
    postures = q0() + rng.uniform(-0.3, 0.3, (256, wbm.N_JOINTS))
    out: dict[str, Any] = {}
    passes = {kind: wbm.make_kinematics(kind) for kind in ("mujoco", "numpy")}
    times: dict[str, list[float]] = {kind: [] for kind in passes}
    clock = time.perf_counter_ns
    for _ in range(blocks):
        for kind, fn in passes.items():
            n = calls if kind == "mujoco" else max(calls // 10, 50)
            for k in range(n):
                q = postures[k % len(postures)]
                t0 = clock()
                fn(q)
                times[kind].append((clock() - t0) / 1e3)
    for kind, values in times.items():
        out[kind] = {
            "calls": len(values),
            "median_us": med(values),
            "p99_us": float(np.percentile(values, 99)),
        }
    out["numpy_over_mujoco"] = out["numpy"]["median_us"] / out["mujoco"]["median_us"]
    return out


def record_qps(count: int) -> list[tuple[np.ndarray, ...]]:
    """``count`` QPs of the wb solver: (H, f, C, lower, upper, sense), bounds first."""
    problems: list[tuple[np.ndarray, ...]] = []
    solver = wbm.WholeBody(q0())
    q = solver.q.copy()
    start = solver.kinematics(q).positions[:2].copy()
    k = 0
    while len(problems) < count:
        t = 0.01 * k
        goal = {
            "LArm": start[0] + 0.08 * np.array([np.sin(2 * t), 0.5 * np.cos(t), 0.5 + 0.5 * np.sin(3 * t)]),
            "RArm": start[1] + 0.08 * np.array([np.cos(2 * t), -0.5 * np.sin(t), 0.5 + 0.5 * np.cos(3 * t)]),
        }
        support = "left" if 150 <= k % 600 < 450 else "double"
        q = solver.step(q, goal, requested_support=support, swing_offset=[0.02, 0.0, 0.03]).q
        assert solver.last_qp is not None
        H, f, C, lower, upper, sense, _, _ = solver.last_qp
        problems.append(tuple(np.array(v, copy=True) for v in (H, f, C, lower, upper, sense)))
        k += 1
    return problems


def qp_bench(count: int) -> dict[str, Any]:
    import daqp

    problems = record_qps(count)
    n = wbm.N_VARS

    def daqp_model() -> Callable[[tuple[np.ndarray, ...]], np.ndarray]:
        model = daqp.Model()
        H, f, C, lower, upper, sense = problems[0]
        model.setup(H, f, C, upper, lower, sense)
        last = {"sense": sense.copy()}

        def solve(p: tuple[np.ndarray, ...]) -> np.ndarray:
            H, f, C, lower, upper, sense = p
            if np.array_equal(sense, last["sense"]):
                model.update(H=H, f=f, A=C, bupper=upper, blower=lower)
            else:
                model.update(H=H, f=f, A=C, bupper=upper, blower=lower, sense=sense)
                last["sense"] = sense.copy()
            return np.asarray(model.solve()[0])

        return solve

    def daqp_fresh(p: tuple[np.ndarray, ...]) -> np.ndarray:
        H, f, C, lower, upper, sense = p
        return np.asarray(daqp.solve(H, f, C, upper, lower, sense)[0])

    def split(p: tuple[np.ndarray, ...]) -> tuple[np.ndarray, ...]:
        H, f, C, lower, upper, sense = p
        eq = sense[n:] == 5
        rows = ~eq
        return (H, f, C[eq], upper[n:][eq], C[rows], lower[n:][rows], upper[n:][rows], lower[:n], upper[:n])

    def proxsuite_dense(p: tuple[np.ndarray, ...]) -> np.ndarray:
        import proxsuite

        H, f, A, b, Ci, li, ui, lb, ub = split(p)
        qp = proxsuite.proxqp.dense.QP(n, A.shape[0], Ci.shape[0], True)
        qp.settings.eps_abs = 1e-8
        qp.init(H, f, A, b, Ci, np.maximum(li, -1e20), np.minimum(ui, 1e20), lb, ub)
        qp.solve()
        return np.asarray(qp.results.x)

    def osqp_solve(p: tuple[np.ndarray, ...]) -> np.ndarray:
        import osqp
        import scipy.sparse as sparse

        H, f, A, b, Ci, li, ui, lb, ub = split(p)
        M = sparse.csc_matrix(np.vstack([A, Ci, np.eye(n)]))
        lo = np.maximum(np.concatenate([b, li, lb]), -1e20)
        hi = np.minimum(np.concatenate([b, ui, ub]), 1e20)
        solver = osqp.OSQP()
        solver.setup(sparse.csc_matrix(np.triu(H)), f, M, lo, hi, verbose=False, eps_abs=1e-8, eps_rel=1e-8)
        return np.asarray(solver.solve().x)

    candidates: dict[str, Callable[[tuple[np.ndarray, ...]], np.ndarray]] = {
        "daqp Model (update + solve; wb's)": daqp_model(),
        "daqp.solve (set-up each call)": daqp_fresh,
    }
    for name, fn, module in (("proxsuite dense (init + solve)", proxsuite_dense, "proxsuite"),
                             ("osqp (setup + solve)", osqp_solve, "osqp")):  # fmt: skip
        try:
            __import__(module)
            candidates[name] = fn
        except ImportError:
            note(f"{module} not installed: left out (pip install naoteleop[qp])")
    reference = [daqp_fresh(p) for p in problems]
    out: dict[str, Any] = {"problems": count, "variables": n, "constraint_rows": problems[0][2].shape[0]}
    clock = time.perf_counter_ns
    for name, fn in candidates.items():
        fn(problems[0])
        times, worst = [], 0.0
        for p, ref in zip(problems, reference, strict=True):
            t0 = clock()
            x = fn(p)
            times.append((clock() - t0) / 1e3)
            worst = max(worst, float(np.max(np.abs(x - ref))))
        out[name] = {
            "median_us": med(times),
            "p99_us": float(np.percentile(times, 99)),
            "max_diff_rad": worst,
        }
        note(f"{name}: {out[name]['median_us']:.1f} us")
    return out


def one_run(name: str, solver: str) -> dict[str, Any]:
    """``controller.run`` of motion ``name`` (a synthetic motion or a corpus clip) on the MuJoCo NAO."""
    from naoteleop.robots.mujoco_sim import MujocoRobot

    path = REPO / "data" / "corpus" / f"{name}.bvh"
    motion = sources.load(path) if path.is_file() else sources.synthetic(name)
    note(f"{name} {solver} (MuJoCo)")
    log = controller.run(motion, MujocoRobot(), controller.ControllerConfig(solver=solver))
    meta = log.meta
    errors = meta.get("imitation_error", {})
    rms = [e["rms_error_m"] for e in errors.values()]
    worst = [e["max_error_m"] for e in errors.values()]
    margins = np.asarray(log.com_margin_m, dtype=float)
    margins = margins[np.isfinite(margins)]
    return {
        "motion": name,
        "solver": solver,
        "fell": bool(meta["fell"]),
        "arm_rms_mm": 1e3 * float(np.sqrt(np.mean(np.square(rms)))) if rms else float("nan"),
        "arm_max_mm": 1e3 * max(worst) if worst else float("nan"),
        "com_margin_min_mm": 1e3 * float(margins.min()) if len(margins) else float("nan"),
        "one_foot_s": sum(s != "double" for s in log.support) * float(meta["dt"]),
        "tick_median_us": med(log.tick_us),
        "limit_violations": int(meta["limit_violations"]),
        "velocity_violations": int(meta["velocity_violations"]),
        "interventions": int(meta.get("safety_interventions", 0)),
    }


def solver_runs() -> list[dict[str, Any]]:
    names = [*SEED_MOTIONS, *(c for c in CORPUS_CLIPS if (REPO / "data" / "corpus" / f"{c}.bvh").is_file())]
    return [one_run(name, solver) for name in names for solver in ("matrix", "dq", "wb")]


def corpus_runs(jobs: int = 2) -> list[dict[str, Any]]:
    from concurrent.futures import ProcessPoolExecutor

    index = json.loads((REPO / "data" / "corpus" / "corpus.json").read_text())["clips"]
    pairs = [(clip["name"], solver) for clip in index for solver in ("dq", "wb")]
    with ProcessPoolExecutor(max(1, min(jobs, 2))) as pool:
        futures = [pool.submit(one_run, name, solver) for name, solver in pairs]
        return [f.result() for f in futures]


def markdown(result: dict[str, Any]) -> str:
    m = result["machine"]
    lines = [f"Measured {m['date']}, {m['cpus']} shared cores, load {m['load_average']}; medians.", ""]
    k = result["kinematics"]
    lines += [
        "| kinematics pass (frames, Jacobians, CoM) | median [us] | p99 [us] |",
        "| --- | --- | --- |",
        f"| MuJoCo C functions (wb's) | {k['mujoco']['median_us']:.1f} | {k['mujoco']['p99_us']:.0f} |",
        f"| numpy (joint_frames + cross products) | {k['numpy']['median_us']:.1f} "
        f"| {k['numpy']['p99_us']:.0f} |",
        "",
    ]
    qp = result["qp"]
    lines += [
        f"| QP solver on wb's QPs ({qp['problems']} problems, {qp['variables']} variables, "
        f"{qp['constraint_rows']} rows + bounds) | median [us] | p99 [us] | max diff to DAQP [rad] |",
        "| --- | --- | --- | --- |",
    ]
    for name, row in qp.items():
        if isinstance(row, dict):
            lines.append(
                f"| {name} | {row['median_us']:.1f} | {row['p99_us']:.0f} | {row['max_diff_rad']:.1e} |"
            )
    if result.get("runs"):
        lines += [
            "",
            "| motion (MuJoCo) | solver | fell | arm imitation error RMS / max [mm] | lowest CoM margin [mm] "
            "| on one foot [s] | tick median [us] |",
            "| --- | --- | --- | --- | --- | --- | --- |",
        ]
        for r in result["runs"]:
            lines.append(
                f"| {r['motion']} | {r['solver']} | {'**yes**' if r['fell'] else 'no'} | "
                f"{r['arm_rms_mm']:.1f} / {r['arm_max_mm']:.1f} | {r['com_margin_min_mm']:.1f} | "
                f"{r['one_foot_s']:.1f} | {r['tick_median_us']:.0f} |"
            )
    corpus = result.get("corpus")
    if corpus:
        by = {(r["motion"], r["solver"]): r for r in corpus}
        names = sorted({r["motion"] for r in corpus})
        falls = {s: sum(by[(n, s)]["fell"] for n in names if (n, s) in by) for s in ("dq", "wb")}
        lines += [
            "",
            f"Every corpus clip ({len(names)}) on the MuJoCo NAO: dq fell in {falls['dq']}, "
            f"wb in {falls['wb']}.",
            "",
            "| clip | dq: fell, arm RMS [mm], one foot [s], CoM margin min [mm] "
            "| wb: fell, arm RMS [mm], one foot [s], CoM margin min [mm] |",
            "| --- | --- | --- |",
        ]
        for n in names:
            cells = []
            for s in ("dq", "wb"):
                r = by.get((n, s))
                cells.append(
                    "-"
                    if r is None
                    else f"{'**fell**' if r['fell'] else 'no'}, {r['arm_rms_mm']:.1f}, "
                    f"{r['one_foot_s']:.1f}, {r['com_margin_min_mm']:.1f}"
                )
            lines.append(f"| {n} | {cells[0]} | {cells[1]} |")
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    parser.add_argument("--write", action="store_true", help="write bench/results/wb_bench.{json,md}")
    parser.add_argument("--calls", type=int, default=3000, help="kinematics calls per block (default 3000)")
    parser.add_argument("--qps", type=int, default=500, help="QPs recorded and solved (default 500)")
    parser.add_argument("--no-runs", action="store_true", help="skip the MuJoCo runs of the three solvers")
    parser.add_argument(
        "--corpus", action="store_true", help="also every corpus clip with dq and wb (MuJoCo)"
    )
    args = parser.parse_args()
    result: dict[str, Any] = {
        "machine": {
            "date": datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%d %H:%M UTC"),
            "cpus": os.cpu_count(),
            "load_average": [round(v, 2) for v in os.getloadavg()],
            "python": platform.python_version(),
        }
    }
    note("kinematics")
    result["kinematics"] = kinematics_bench(args.calls)
    note("QP solvers")
    result["qp"] = qp_bench(args.qps)
    if not args.no_runs:
        result["runs"] = solver_runs()
    if args.corpus:
        result["corpus"] = corpus_runs()
    text = markdown(result)
    print(text)
    if args.write:
        RESULTS.mkdir(parents=True, exist_ok=True)
        (RESULTS / "wb_bench.json").write_text(json.dumps(result, indent=1) + "\n")
        (RESULTS / "wb_bench.md").write_text(text)
        note(f"wrote {RESULTS / 'wb_bench.md'}")


if __name__ == "__main__":
    main()

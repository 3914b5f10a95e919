"""How closely can any arm motion within NAO's joint speed limits follow the arms' reference?

    .venv/bin/python bench/arm_speed_bound.py [--write] [--clips NAME ...] [--windows 3]

Issue 9 asks for an arm tracking error below 50 mm (kinematic backend) and 80 mm (MuJoCo) on
every corpus clip, against the closest reachable point of the independent reference
(``tests/reach_reference.py``: URDF kinematics, a dense grid refined by scipy). That reference
is a point per frame; it knows the joint limits but not the joints' speed. This script measures
how much of the error the speed limits alone force, with nothing of naoteleop but the clip
loading and the retargeting:

* the reference point of every frame, held over the ticks (100 Hz) as the bench compares;
* a *greedy follower*: each tick, the arm posture within one tick's joint travel (the URDF's
  velocity limits, in full) of the last that is closest to the reference point
  (``scipy.optimize.least_squares`` with those bounds). Its largest error gives the windows to
  look at, its error a figure an on-line controller can reach;
* around each of the greedy follower's ``--windows`` worst moments per arm (0.3 s before to
  0.1 s after), a *clairvoyant* trajectory: the joint angles of all 40 ticks at once that
  minimise the window's largest error, the speed limits as constraints, knowing the motion in
  advance and free to start anywhere (SLSQP from two starts: the greedy follower forward, and
  the greedy follower run backward from the window's end). Its value is the least largest
  error found for any speed-feasible arm motion: a controller cannot do better there, only the
  optimiser might (it finds local optima).

Writes ``bench/results/arm_speed_bound.{json,md}`` with ``--write``, beside the controller's
errors of ``bench/results/real_motion.json`` where that has the clip.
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
DT = 0.01  # [s] the controller's tick
BEFORE_S, AFTER_S = 0.3, 0.1  # the clairvoyant window around a greedy peak [s]


def speed_limits(chain: str) -> np.ndarray:
    """(5,) the URDF's velocity limits [rad/s] of the arm's revolute joints, base first."""
    import reach_reference as ref
    import urdf_reference as urdf

    joints, _ = urdf.load()
    return np.array([joints[n].velocity for n in ref.arm_path(chain).names])


def greedy(chain: str, goals: np.ndarray, q0: np.ndarray, step: np.ndarray) -> np.ndarray:
    """(K, 5) postures: each within ``step`` (5,) [rad] of the last, closest to its goal (K, 3)."""
    import reach_reference as ref
    from scipy.optimize import least_squares

    path = ref.arm_path(chain)
    q = np.clip(q0, path.lower, path.upper)
    out = np.empty((len(goals), 5))
    for k, goal in enumerate(goals):
        lo = np.maximum(path.lower, q - step)
        hi = np.maximum(np.minimum(path.upper, q + step), lo + 1e-12)
        res = least_squares(
            lambda x, g=goal: ref.gripper_positions(chain, x)[0] - g, np.clip(q, lo, hi),
            jac=lambda x: ref.gripper_jacobian(chain, x), bounds=(lo, hi), max_nfev=20, xtol=1e-9, ftol=1e-9,
        )  # fmt: skip
        q = res.x
        out[k] = q
    return out


def posture_of(chain: str, point: np.ndarray, near: np.ndarray) -> np.ndarray:
    """(5,) a posture reaching ``point`` (3,) (the reference's closest point), from ``near``."""
    import reach_reference as ref
    from scipy.optimize import least_squares

    path = ref.arm_path(chain)
    x0 = np.clip(near, path.lower + 1e-9, path.upper - 1e-9)
    res = least_squares(
        lambda x: ref.gripper_positions(chain, x)[0] - point, x0,
        jac=lambda x: ref.gripper_jacobian(chain, x), bounds=(path.lower, path.upper), max_nfev=60,
    )  # fmt: skip
    return np.asarray(res.x)


def clairvoyant(chain: str, goals: np.ndarray, starts: list[np.ndarray], step: np.ndarray) -> float:
    """The least largest distance [m] to ``goals`` (K, 3) that SLSQP finds for a trajectory of K
    postures each within ``step`` (5,) of the next and inside the joint limits, from ``starts``
    [(K, 5)]."""
    import reach_reference as ref
    from scipy.optimize import minimize

    path = ref.arm_path(chain)
    K = len(goals)
    n = 5 * K
    D = np.zeros((5 * (K - 1), n))  # Q[k+1] - Q[k], row-major over (k, joint)
    for k in range(K - 1):
        for j in range(5):
            D[5 * k + j, 5 * k + j] = -1.0
            D[5 * k + j, 5 * (k + 1) + j] = 1.0
    travel = np.tile(step, K - 1)

    def errors(x: np.ndarray) -> np.ndarray:
        return ref.gripper_positions(chain, x[:n].reshape(K, 5)) - goals

    def near(x: np.ndarray) -> np.ndarray:  # s^2 - |e_k|^2 >= 0
        e = errors(x)
        return np.asarray(x[n] ** 2 - np.sum(e * e, axis=1))

    def near_jac(x: np.ndarray) -> np.ndarray:
        Q, e = x[:n].reshape(K, 5), errors(x)
        J = np.zeros((K, n + 1))
        for k in range(K):
            J[k, 5 * k : 5 * k + 5] = -2.0 * e[k] @ ref.gripper_jacobian(chain, Q[k])
        J[:, n] = 2.0 * x[n]
        return J

    slow = np.hstack([D, np.zeros((len(D), 1))])
    constraints = [
        {"type": "ineq", "fun": near, "jac": near_jac},
        {"type": "ineq", "fun": lambda x: travel - D @ x[:n], "jac": lambda x: -slow},
        {"type": "ineq", "fun": lambda x: travel + D @ x[:n], "jac": lambda x: slow},
    ]
    bounds = [(lo, hi) for _ in range(K) for lo, hi in zip(path.lower, path.upper, strict=True)]
    bounds.append((0.0, None))
    best = math.inf
    for Q0 in starts:
        e0 = np.linalg.norm(ref.gripper_positions(chain, Q0) - goals, axis=1)
        best = min(best, float(e0.max()))  # a start is speed-feasible by construction
        x0 = np.append(Q0.reshape(-1), e0.max())
        res = minimize(
            lambda x: x[n], x0, jac=lambda x: np.eye(n + 1)[n], bounds=bounds, constraints=constraints,
            method="SLSQP", options={"maxiter": 200, "ftol": 1e-9},
        )  # fmt: skip
        Q = np.clip(res.x[:n].reshape(K, 5), path.lower, path.upper)
        if np.all(np.abs(np.diff(Q, axis=0)) <= step + 1e-6):  # keep only a feasible answer
            best = min(best, float(np.linalg.norm(ref.gripper_positions(chain, Q) - goals, axis=1).max()))
    return best


def _peaks(error: np.ndarray, times: np.ndarray, count: int, apart_s: float = 0.5) -> list[int]:
    out: list[int] = []
    for k in np.argsort(error)[::-1]:
        if all(abs(times[k] - times[j]) > apart_s for j in out):
            out.append(int(k))
        if len(out) == count:
            break
    return out


def run_clip(clip: dict[str, Any], windows: int) -> dict[str, Any]:
    import reach_reference as ref

    from naoteleop import controller, retarget, sources

    motion = sources.load(str(CORPUS / clip["file"]))
    motion = motion[controller.continuous_start(motion) :]
    targets = retarget.retarget(motion)
    frame_t = np.asarray(motion.times) - float(motion.times[0])
    ticks = np.arange(0.0, frame_t[-1], DT)
    fi = np.clip(np.searchsorted(frame_t, ticks + 1e-9, side="right") - 1, 0, len(frame_t) - 1)
    out: dict[str, Any] = {"clip": clip["name"], "rig": clip["rig"], "held_out": clip["held_out"], "arms": {}}
    t0 = time.perf_counter()
    for chain in ARMS:
        step = speed_limits(chain) * DT
        goals = ref.closest_reachable_series(chain, targets.points[chain])[fi]
        path = ref.arm_path(chain)
        q0 = posture_of(chain, goals[0], 0.5 * (path.lower + path.upper))
        follow = greedy(chain, goals, q0, step)
        e_greedy = np.linalg.norm(ref.gripper_positions(chain, follow) - goals, axis=1)
        found = []
        for k in _peaks(e_greedy, ticks, windows):
            a = max(0, k - round(BEFORE_S / DT))
            b = min(len(ticks), k + round(AFTER_S / DT) + 1)
            window = goals[a:b]
            forward = follow[a:b]
            end = posture_of(chain, window[-1], follow[b - 1])
            backward = greedy(chain, window[::-1], end, step)[::-1]
            best = clairvoyant(chain, window, [forward, backward], step)
            found.append({"t_s": float(ticks[k]), "greedy_m": float(e_greedy[k]), "clairvoyant_m": best})
        out["arms"][chain] = {
            "greedy_rms_m": float(np.sqrt(np.mean(e_greedy**2))),
            "greedy_max_m": float(e_greedy.max()),
            "windows": found,
            "bound_m": max((w["clairvoyant_m"] for w in found), default=0.0),
        }
        bound = out["arms"][chain]["bound_m"]
        note = f"{clip['name']} {chain}: greedy max {1000 * e_greedy.max():.0f} mm"
        note += f", clairvoyant {1000 * bound:.0f} mm"
        print(note, file=sys.stderr, flush=True)
    out["wall_s"] = time.perf_counter() - t0
    return out


def _controller_max(runs: list[dict[str, Any]], clip: str, backend: str) -> str:
    rows = [r for r in runs if (r["clip"], r["backend"]) == (clip, backend)]
    rows = [r for r in rows if r["solver"] in ("dq", "matrix")]
    if not rows:
        return "-"
    rows.sort(key=lambda r: r["solver"])
    return " / ".join(f"{1000 * (r['arm_ref_max_m'] or 0):.0f}" for r in rows)


def table(results: list[dict[str, Any]]) -> str:
    runs_path = RESULTS / "real_motion.json"
    runs = json.loads(runs_path.read_text())["runs"] if runs_path.exists() else []
    lines = [
        "| clip | greedy follower max [mm] | clairvoyant bound [mm] (at [s]) "
        "| controller max, kinematic dq / matrix [mm] | controller max, MuJoCo dq / matrix [mm] |",
        "|---|---|---|---|---|",
    ]
    for r in results:
        greedy_max = max(a["greedy_max_m"] for a in r["arms"].values())
        arm, info = max(r["arms"].items(), key=lambda kv: kv[1]["bound_m"])
        at = max(info["windows"], key=lambda w: w["clairvoyant_m"])["t_s"] if info["windows"] else math.nan
        lines.append(
            f"| {r['clip']}{' (held out)' if r['held_out'] else ''} | {1000 * greedy_max:.0f} "
            f"| {1000 * info['bound_m']:.0f} ({arm} {at:.2f}) "
            f"| {_controller_max(runs, r['clip'], 'kinematic')} "
            f"| {_controller_max(runs, r['clip'], 'mujoco')} |"
        )
    return "\n".join(lines) + "\n"


HEADING = (
    "Arm error against the independent reference that NAO's joint speed limits (URDF, in full) "
    "leave, per clip: the worst of both arms. The controller's maxima are from "
    "`bench/results/real_motion.json`.\n\n"
)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--write", action="store_true", help="write bench/results/arm_speed_bound.{json,md}")
    parser.add_argument("--clips", nargs="*", help="corpus clip names (default: all)")
    parser.add_argument("--windows", type=int, default=3, help="clairvoyant windows per arm")
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument(
        "--table-only", action="store_true",
        help="rebuild the table from bench/results/arm_speed_bound.json and the current real_motion.json",
    )  # fmt: skip
    args = parser.parse_args()
    if args.table_only:
        results = json.loads((RESULTS / "arm_speed_bound.json").read_text())["clips"]
        md = HEADING + table(results)
        print(md)
        if args.write:
            (RESULTS / "arm_speed_bound.md").write_text(md)
        return
    index = json.loads((CORPUS / "corpus.json").read_text())["clips"]
    clips = [c for c in index if not args.clips or c["name"] in args.clips]
    t0 = time.perf_counter()
    with ProcessPoolExecutor(max(1, min(args.jobs, 2))) as pool:
        results = list(pool.map(run_clip, clips, [args.windows] * len(clips)))
    md = HEADING + table(results)
    print(md)
    if args.write:
        meta = {
            "date": datetime.now(UTC).isoformat(timespec="seconds"),
            "machine": f"{platform.machine()}, {platform.python_version()}, 2 shared cores",
            "wall_s": time.perf_counter() - t0, "dt_s": DT, "window_s": [BEFORE_S, AFTER_S],
        }  # fmt: skip
        RESULTS.mkdir(parents=True, exist_ok=True)
        report = json.dumps({"meta": meta, "clips": results}, indent=1) + "\n"
        (RESULTS / "arm_speed_bound.json").write_text(report)
        (RESULTS / "arm_speed_bound.md").write_text(md)


if __name__ == "__main__":
    main()

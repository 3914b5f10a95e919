"""The whole-body QP solver ``wb`` (naoteleop.wholebody): its kinematics against the project's own
FK, the QP's KKT conditions at random states, every constraint active with the expected outcome,
the HipYawPitch pair, support switches, and the controller running it."""

from __future__ import annotations

import itertools
import json
from pathlib import Path

import numpy as np
import pytest

from naoteleop import controller, kinematics, nao, sources
from naoteleop import wholebody as wbm
from naoteleop.errors import InvalidInputError, UnknownNameError
from naoteleop.robots.kinematic import KinematicRobot

Q0 = np.array([nao.STAND_INIT[n] for n in wbm.JOINT_NAMES])
LOWER = np.array([nao.JOINTS[n].lower for n in wbm.JOINT_NAMES])
UPPER = np.array([nao.JOINTS[n].upper for n in wbm.JOINT_NAMES])
SPEED = np.array([nao.JOINTS[n].velocity for n in wbm.JOINT_NAMES])


def random_posture(rng: np.random.Generator, spread: float = 0.25) -> np.ndarray:
    q = np.clip(Q0 + rng.uniform(-spread, spread, Q0.shape), LOWER, UPPER)
    q[wbm.HIP_R] = q[wbm.HIP_L]
    return q


def chain_q(q: np.ndarray, chain: str) -> np.ndarray:
    return np.array([q[wbm.JOINT_NAMES.index(n)] for n in nao.joint_names(chain)])


@pytest.mark.parametrize("kind", ["mujoco", "numpy"])
def test_kinematics_agree_with_the_project_fk_and_finite_differences(kind: str) -> None:
    kin = wbm.make_kinematics(kind)
    rng = np.random.default_rng(1)
    for _ in range(5):
        q = random_posture(rng, 0.6)
        body = kin(q)
        positions = body.positions.copy()
        for i, chain in enumerate(nao.CHAINS):
            T = kinematics.fk_matrix(chain, chain_q(q, chain))
            np.testing.assert_allclose(positions[i], T[:3, 3], atol=1e-12)
            np.testing.assert_allclose(body.rotations[i], T[:3, :3], atol=1e-12)
        np.testing.assert_allclose(
            body.com, kinematics.com(dict(zip(wbm.JOINT_NAMES, q, strict=True))), atol=1e-12
        )
        J = body.J.copy()
        eps = 1e-6
        for j in rng.choice(wbm.N_JOINTS, 6, replace=False):
            dq = np.zeros(wbm.N_JOINTS)
            dq[j] = eps
            plus = kin(q + dq)
            p_plus, com_plus = plus.positions.copy(), plus.com.copy()
            minus = kin(q - dq)
            p_minus, com_minus = minus.positions.copy(), minus.com.copy()
            numeric = (p_plus - p_minus) / (2 * eps)
            for i in range(4):
                row = 3 * i if i < 2 else 6 + 6 * (i - 2)
                np.testing.assert_allclose(J[row : row + 3, j], numeric[i], atol=1e-7)
            np.testing.assert_allclose(
                J[wbm.ROW_COM : wbm.ROW_COM + 3, j], (com_plus - com_minus) / (2 * eps), atol=1e-7
            )


def check_kkt(solver: wbm.WholeBody, tol: float = 1e-7) -> None:
    """The last QP's KKT conditions: stationarity, primal and dual feasibility, complementarity."""
    assert solver.last_qp is not None
    H, f, C, lower, upper, sense, x, lam = (np.array(v, copy=True) for v in solver.last_qp)
    A = np.vstack([np.eye(wbm.N_VARS), C])
    ax = A @ x
    np.testing.assert_allclose(H @ x + f + A.T @ lam, 0.0, atol=tol)
    assert np.all(ax >= lower - 1e-9) and np.all(ax <= upper + 1e-9)
    equality = sense == 5
    free = ~equality
    # lam > 0 only at an active upper bound, lam < 0 only at an active lower bound
    assert np.all((lam[free] <= 1e-12) | (np.abs(ax - upper)[free] < 1e-8))
    assert np.all((lam[free] >= -1e-12) | (np.abs(ax - lower)[free] < 1e-8))


def test_kkt_and_constraints_at_random_states() -> None:
    rng = np.random.default_rng(7)
    for trial in range(12):
        q = random_posture(rng)
        solver = wbm.WholeBody(q)
        targets = {c: rng.uniform([-0.05, -0.3, -0.2], [0.3, 0.3, 0.3]) for c in ("LArm", "RArm")}
        support = ("double", "left", "right")[trial % 3]
        for _ in range(rng.integers(1, 40)):
            out = solver.step(q, targets, requested_support=support, swing_offset=[0.02, 0.0, 0.03])
            assert out.status == 1
            check_kkt(solver)
            step = out.q - q
            assert np.all(np.abs(step) <= SPEED * 0.9 * 0.01 + 1e-12)
            assert np.all(out.q >= LOWER) and np.all(out.q <= UPPER)
            assert out.q[wbm.HIP_L] == out.q[wbm.HIP_R]
            assert np.all(np.isfinite(out.q))
            q = out.q


def world_sole_offset(q: np.ndarray) -> np.ndarray:
    """(6,) pose of the right sole relative to the left one (position, rotation vector)."""
    T_l = kinematics.fk_matrix("LLeg", chain_q(q, "LLeg"))
    T_r = kinematics.fk_matrix("RLeg", chain_q(q, "RLeg"))
    T = np.linalg.inv(T_l) @ T_r
    return np.concatenate([T[:3, 3], wbm.rotation_error(T[:3, :3], np.eye(3))])


def test_double_support_keeps_both_soles_and_the_com_inside() -> None:
    solver = wbm.WholeBody(Q0)
    q = Q0.copy()
    start = world_sole_offset(q)
    shrink = solver.config.shrink_m
    for k in range(150):
        phase = 0.04 * k
        targets = {
            "LArm": [0.15 + 0.08 * np.sin(phase), 0.15, 0.05 + 0.1 * np.cos(phase)],
            "RArm": [0.2, -0.1 - 0.05 * np.sin(phase), 0.1],
        }
        out = solver.step(q, targets)
        q = out.q
        assert out.com_margin_m >= shrink - 1e-9
        np.testing.assert_allclose(world_sole_offset(q), start, atol=2e-4)


def test_target_out_of_reach_stretches_toward_it() -> None:
    solver = wbm.WholeBody(Q0)
    q = Q0.copy()
    shoulder = nao.chain("LArm").base_in_torso
    target = shoulder + np.array([1.0, 0.3, 0.2])
    distances = []
    for _ in range(300):
        q = solver.step(q, {"LArm": target}).q
        distances.append(
            float(np.linalg.norm(kinematics.fk_matrix("LArm", chain_q(q, "LArm"))[:3, 3] - target))
        )
    assert all(b <= a + 1e-6 for a, b in itertools.pairwise(distances))
    hand = kinematics.fk_matrix("LArm", chain_q(q, "LArm"))[:3, 3]
    direction = (target - shoulder) / np.linalg.norm(target - shoulder)
    reach = hand - shoulder
    assert reach @ direction / np.linalg.norm(reach) > 0.99  # pointing at the target
    assert np.linalg.norm(reach) > 0.2  # stretched (upper arm + forearm + hand: 0.218 m)


def test_joint_at_its_limit_and_speed_cap() -> None:
    """A hand target far to the side needs more ShoulderRoll than NAO has: the joint stops exactly
    at its limit; on the way, the fastest joint moves exactly at the speed bound."""
    solver = wbm.WholeBody(Q0)
    q = Q0.copy()
    roll = wbm.JOINT_NAMES.index("LShoulderRoll")
    target = nao.chain("LArm").base_in_torso + np.array([0.0, 0.4, 0.05])
    speed_capped = False
    cap = SPEED * 0.9 * 0.01
    for _ in range(200):
        out = solver.step(q, {"LArm": target})
        speed_capped |= bool(np.any(np.abs(np.abs(out.q - q) - cap) < 1e-6 * cap))
        q = out.q
    assert speed_capped
    assert q[roll] == pytest.approx(UPPER[roll], abs=1e-9)


def test_com_constraint_holds_when_the_arms_push_the_com_out() -> None:
    """Both arms reaching back pull the CoM back (toward the rear edge); with the CoM task off and
    the polygon shrunk by 25 mm (StandInit: 31 mm), the constraint holds the CoM at the shrunk
    edge. The same task without the constraint (shrink -1 m) goes past that edge."""
    shrink = 0.025

    def lowest_margin(config_shrink: float) -> float:
        config = wbm.WholeBodyConfig(shrink_m=config_shrink, com_weight=1e-9)
        solver = wbm.WholeBody(Q0, config)
        q = Q0.copy()
        lowest = np.inf
        targets = {"LArm": [-0.15, 0.12, -0.05], "RArm": [-0.15, -0.12, -0.05]}
        for _ in range(200):
            out = solver.step(q, targets)
            q = out.q
            lowest = min(lowest, out.com_margin_m)
        return lowest

    assert lowest_margin(-1.0) < shrink - 0.005
    assert lowest_margin(shrink) == pytest.approx(shrink, abs=1e-6)  # active: at the edge


def test_one_leg_stand_and_back() -> None:
    solver = wbm.WholeBody(Q0)
    q = Q0.copy()
    phases = []
    lifted = 0.0
    for k in range(600):
        request = "right" if k < 400 else "double"
        out = solver.step(q, None, requested_support=request, swing_offset=[0.03, 0.0, 0.04])
        q = out.q
        phases.append(out.phase)
        left = kinematics.fk_matrix("LLeg", chain_q(q, "LLeg"))
        right = kinematics.fk_matrix("RLeg", chain_q(q, "RLeg"))
        height = (np.linalg.inv(right) @ left)[2, 3]  # the left sole above the right one's plane
        lifted = max(lifted, height)
        assert out.com_margin_m >= solver.config.shrink_m - 1e-9
    assert "single" in phases and phases[-1] in ("recenter", "stand")
    assert lifted == pytest.approx(0.04, abs=2e-3)
    assert out.support == "double"


def test_numpy_and_mujoco_kinematics_give_the_same_steps() -> None:
    a = wbm.WholeBody(Q0, wbm.WholeBodyConfig(kinematics="mujoco"))
    b = wbm.WholeBody(Q0, wbm.WholeBodyConfig(kinematics="numpy"))
    qa = qb = Q0.copy()
    for _ in range(20):
        targets = {"LArm": [0.2, 0.1, 0.1], "RArm": [0.15, -0.2, 0.0]}
        qa = a.step(qa, targets, requested_support="left").q
        qb = b.step(qb, targets, requested_support="left").q
    np.testing.assert_allclose(qa, qb, atol=1e-9)


def test_bad_input_names_the_problem() -> None:
    solver = wbm.WholeBody(Q0)
    with pytest.raises(UnknownNameError, match="support"):
        solver.step(Q0, None, requested_support="both")
    bad = Q0.copy()
    bad[3] = np.nan
    with pytest.raises(InvalidInputError, match="finite"):
        solver.step(bad)
    with pytest.raises(InvalidInputError, match="swing_offset"):
        solver.step(Q0, None, requested_support="left", swing_offset=[0.0, np.inf, 0.0])


def test_controller_runs_wb_on_a_leg_raise() -> None:
    motion = sources.synthetic("left-leg-raise")
    log = controller.run(motion, KinematicRobot(), controller.ControllerConfig(solver="wb"))
    meta = log.meta
    assert meta["solver"] == "wb"
    assert meta["limit_violations"] == 0 and meta["velocity_violations"] == 0
    assert meta["safety_interventions"] == 0  # the QP already respects the limits
    assert "right" in log.support  # stood on the right foot, the left one lifted
    assert meta["max_foot_clearance_m"] > 0.02
    assert np.all(np.isfinite(log.commanded))
    hip = [controller.JOINT_NAMES.index(n) for n in ("LHipYawPitch", "RHipYawPitch")]
    np.testing.assert_array_equal(log.commanded[:, hip[0]], log.commanded[:, hip[1]])
    margins = log.com_margin_m[np.isfinite(log.com_margin_m)]
    assert margins.min() >= wbm.WholeBodyConfig().shrink_m - 1e-9


def test_solver_choices_agree() -> None:
    from naoteleop import cli

    assert set(cli.SOLVERS) == set(controller.SOLVERS)
    assert "wb" in cli.DEMO_SOLVERS
    with pytest.raises(UnknownNameError, match="wb"):
        controller.ControllerConfig(solver="qp")


def test_cli_runs_wb_on_the_mujoco_nao(tmp_path: Path) -> None:
    """`naoteleop run --solver wb` on the physics NAO: a one-leg stand, no fall, no violation."""
    from naoteleop import cli

    out = tmp_path / "run"
    code = cli.main(
        ["run", "--source", "synthetic:left-leg-raise", "--backend", "mujoco", "--solver", "wb",
         "--out", str(out), "--quiet"]
    )  # fmt: skip
    assert code == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["solver"] == "wb"
    assert metrics["fell"] is False
    assert metrics["limit_violations"] == 0 and metrics["velocity_violations"] == 0
    assert metrics["max_foot_clearance_m"] > 0.015


def test_experiment_right_leg_raise_with_wb_on_mujoco(tmp_path: Path) -> None:
    """The scripted balance experiment through WholeBodyBalancer: the physics CoM stays inside the
    support sole, the swing sole 3 cm up for 1.5 s, the seed's phases in order."""
    from naoteleop.experiments import run_experiment

    m = run_experiment("right-leg-raise", backend="mujoco", solver="wb", out_dir=tmp_path)
    assert not m["fell"]
    assert m["swing_above_3cm_s"] >= 1.5 and m["single_support_s"] >= 1.5
    assert m["min_com_margin_m"] > 0.005  # the simulator's CoM against the world contact polygon
    assert m["max_torso_tilt_deg"] < 10.0
    assert m["limit_violations"] == 0 and m["rate_violations"] == 0
    assert m["phases"] == ["stand", "shift", "single", "land", "recenter", "stand"]

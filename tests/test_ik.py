"""Both IK solvers: convergence on reachable targets, limits and finiteness on any target, the
closest point on unreachable ones, fixed joints, and the control step's feed-forward term."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from naoteleop import ik, kinematics, nao
from naoteleop.errors import InvalidInputError, UnknownNameError

RNG_SEED = 7


def reachable_targets(chain: str, count: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    lower, upper = nao.limits(chain)
    return np.array([kinematics.fk_matrix(chain, rng.uniform(lower, upper))[:3, 3] for _ in range(count)])


def assert_safe(chain: str, q: np.ndarray) -> None:
    lower, upper = nao.limits(chain)
    assert np.all(np.isfinite(q))
    assert np.all(q >= lower) and np.all(q <= upper)


@pytest.mark.parametrize(("method", "required"), [("dq", 0.95), ("matrix", 0.80)])
@pytest.mark.parametrize("chain", nao.CHAINS)
def test_reaches_random_reachable_targets_from_one_fixed_start(
    chain: str, method: str, required: float
) -> None:
    targets = reachable_targets(chain, 150, RNG_SEED)
    converged = 0
    for target in targets:
        result = ik.solve(chain, target, method=method, tolerance_m=1e-3, restarts=0)
        assert_safe(chain, result.q)
        # the reported error is the real one (checked with the other FK)
        reached = kinematics.fk(chain, result.q, method="dq" if method == "matrix" else "matrix")[:3, 3]
        assert abs(np.linalg.norm(reached - target) - result.error_m) < 1e-9
        converged += result.converged
    assert converged / len(targets) >= required


@settings(max_examples=80, deadline=None)
@given(
    st.sampled_from(nao.CHAINS),
    st.sampled_from(ik.SOLVERS),
    st.tuples(*[st.floats(-1e3, 1e3, allow_nan=False) for _ in range(3)]),
)
def test_any_target_gives_a_safe_configuration(chain: str, method: str, target: tuple[float, ...]) -> None:
    result = ik.solve(chain, target, method=method, max_iterations=60)
    assert_safe(chain, result.q)
    assert np.isfinite(result.error_m)
    q_step = ik.step(chain, ik.default_start(chain), target, method=method, gain=1e4)
    assert_safe(chain, q_step)


@pytest.mark.parametrize("method", ik.SOLVERS)
@pytest.mark.parametrize("chain", nao.CHAINS)
def test_adversarial_targets(chain: str, method: str) -> None:
    base = nao.chain(chain).base_in_torso
    for target in (base, base + 1e-9, np.zeros(3), np.full(3, 1e9), -np.full(3, 1e-300)):
        result = ik.solve(chain, target, method=method)
        assert_safe(chain, result.q)
        for q0 in (np.zeros(nao.chain(chain).dof), *nao.limits(chain)):  # zero is outside elbow-roll limits
            assert_safe(chain, ik.step(chain, q0, target, method=method))


@pytest.mark.parametrize("method", ik.SOLVERS)
@pytest.mark.parametrize("chain", ["LArm", "RLeg"])
def test_unreachable_target_gives_the_closest_reachable_point(chain: str, method: str) -> None:
    # Reference: the nearest of many sampled reachable points (an upper bound on the true minimum).
    samples = reachable_targets(chain, 20000, RNG_SEED + 1)
    base = nao.chain(chain).base_in_torso
    rng = np.random.default_rng(RNG_SEED + 2)
    for _ in range(5):
        direction = rng.normal(size=3)
        target = base + 0.6 * direction / np.linalg.norm(direction)  # well out of reach (< 0.35 m)
        result = ik.solve(chain, target, method=method, max_iterations=500)
        assert not result.converged
        sampled_best = float(np.min(np.linalg.norm(samples - target, axis=1)))
        assert result.error_m <= sampled_best + 0.005


def test_fixed_joint_is_held_and_others_compensate() -> None:
    target = kinematics.fk_matrix("LLeg", [-0.3, 0.1, -0.4, 0.8, -0.4, -0.05])[:3, 3]
    for method in ik.SOLVERS:
        result = ik.solve("LLeg", target, method=method, fixed={"LHipYawPitch": -0.3}, tolerance_m=1e-4)
        assert result.q[0] == -0.3
        assert result.converged
    with pytest.raises(UnknownNameError, match="LHipYawPitch"):
        ik.solve("LLeg", target, fixed={"RHipYawPitch": 0.0})


def test_step_follows_a_moving_target_and_feed_forward_removes_the_lag() -> None:
    dt, gain = 0.01, 10.0
    center = kinematics.fk_matrix("RArm", [0.3, -0.3, 1.0, 0.6, 0.0])[:3, 3]
    omega, radius = 2 * np.pi * 0.5, 0.03  # a 6 cm circle once every 2 s

    def target(t: float) -> np.ndarray:
        return center + radius * np.array([0.0, np.cos(omega * t), np.sin(omega * t)])

    def velocity(t: float) -> np.ndarray:
        return radius * omega * np.array([0.0, -np.sin(omega * t), np.cos(omega * t)])

    errors = {}
    for feed_forward in (False, True):
        for method in ik.SOLVERS:
            q = ik.solve("RArm", target(0.0), method=method).q
            tracking = []
            for k in range(1, 400):
                t = k * dt
                v = velocity(t) if feed_forward else None
                q = ik.step("RArm", q, target(t), method=method, gain=gain, dt=dt, target_velocity=v)
                assert_safe("RArm", q)
                tracking.append(np.linalg.norm(kinematics.fk_matrix("RArm", q)[:3, 3] - target(t)))
            errors[feed_forward, method] = float(np.mean(tracking[100:]))
    for method in ik.SOLVERS:
        lag = radius * omega / gain  # first-order lag of a proportional law: speed / K
        assert errors[False, method] == pytest.approx(lag, rel=0.3)
        assert errors[True, method] < 0.2 * errors[False, method]


def test_bad_arguments() -> None:
    with pytest.raises(InvalidInputError, match="not finite"):
        ik.solve("LArm", [0.1, float("nan"), 0.0])
    with pytest.raises(InvalidInputError, match="RArm"):
        ik.step("RArm", [0.0] * 5, [0.1, 0.0])
    with pytest.raises(UnknownNameError, match="dq, matrix"):
        ik.solve("LArm", [0.1, 0.1, 0.1], method="jacobian-transpose")
    with pytest.raises(UnknownNameError, match="tolerance_m"):
        ik.solve("LArm", [0.1, 0.1, 0.1], tolerence=1e-3)


def test_inputs_are_not_mutated() -> None:
    q0 = ik.default_start("LArm")
    target = np.array([0.15, 0.15, 0.05])
    q0_before, target_before = q0.copy(), target.copy()
    ik.solve("LArm", target, q0=q0)
    ik.step("LArm", q0, target)
    np.testing.assert_array_equal(q0, q0_before)
    np.testing.assert_array_equal(target, target_before)


@settings(max_examples=40, deadline=None)
@given(st.sampled_from(nao.CHAINS), st.integers(0, 2**32 - 1), st.booleans())
def test_dq_step_is_algorithm_1(chain: str, seed: int, feed_forward: bool) -> None:
    """The dq step equals the seed's law written out with numpy and the matrix Jacobian."""
    rng = np.random.default_rng(seed)
    lower, upper = nao.limits(chain)
    q = rng.uniform(lower, upper)
    target = kinematics.fk_matrix(chain, rng.uniform(lower, upper))[:3, 3]
    v_d = rng.normal(scale=0.1, size=3) if feed_forward else np.zeros(3)
    gain, damping, dt = 10.0, 0.05, 0.01
    J = kinematics.geometric_jacobian(chain, q)[:3]
    error = target - kinematics.fk_matrix(chain, q)[:3, 3]
    delta = J.T @ np.linalg.solve(J @ J.T + damping**2 * np.eye(3), v_d + gain * error)
    expected = np.clip(q + dt * delta, lower, upper)
    ours = ik.step(
        chain,
        q,
        target,
        "dq",
        gain=gain,
        damping=damping,
        dt=dt,
        target_velocity=v_d if feed_forward else None,
    )
    np.testing.assert_allclose(ours, expected, atol=1e-12)
    # DQRobotics' own controller (the same law in C++) gives the same step: a parity check
    from dqrobotics.robot_control import ControlObjective, DQ_PseudoinverseController

    peer = DQ_PseudoinverseController(kinematics.dq_robot(chain))
    peer.set_control_objective(ControlObjective.Translation)
    peer.set_gain(gain)
    peer.set_damping(damping)
    reference = np.array([0.0, *target])
    if feed_forward:
        velocity = peer.compute_tracking_control_signal(q, reference, np.array([0.0, *v_d]))
    else:
        velocity = peer.compute_setpoint_control_signal(q, reference)
    np.testing.assert_allclose(ours, np.clip(q + dt * np.asarray(velocity), lower, upper), rtol=0, atol=1e-12)
    # held joints leave the Jacobian
    first = nao.joint_names(chain)[0]
    held = ik.step(
        chain, q, target, "dq", gain=gain, damping=damping, dt=dt, fixed={first: q[0]},
        target_velocity=v_d if feed_forward else None,
    )  # fmt: skip
    J_held = J.copy()
    J_held[:, 0] = 0.0
    delta_held = J_held.T @ np.linalg.solve(J_held @ J_held.T + damping**2 * np.eye(3), v_d + gain * error)
    np.testing.assert_allclose(held, np.clip(q + dt * delta_held, lower, upper), atol=1e-12)


def test_matrix_law_is_continuous_where_a_singular_value_crosses_one_percent() -> None:
    """The matrix law's inverse (singular values damped relative to the largest) changes little when
    a singular value passes 1 % of the largest (numpy's rcond = 1e-2 truncation, the law before,
    jumped from 1/s to 0 there); far from singular it is the Moore-Penrose inverse, and ratio 0 is
    numpy's pure pseudo-inverse."""
    rng = np.random.default_rng(4)
    U, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    V, _ = np.linalg.qr(rng.normal(size=(5, 5)))
    v = rng.normal(size=3)

    def jacobian(s3: float) -> np.ndarray:
        return U @ np.diag([0.2, 0.1, s3]) @ V[:3]

    below, above = jacobian(0.2 * 0.0099), jacobian(0.2 * 0.0101)
    jump = np.linalg.norm(ik._moore_penrose_times(above, v) - ik._moore_penrose_times(below, v))
    truncated = np.linalg.norm(np.linalg.pinv(above, rcond=1e-2) @ v - np.linalg.pinv(below, rcond=1e-2) @ v)
    assert truncated > 100.0 * jump  # the old law jumped; this one does not
    assert jump < 0.02 * np.linalg.norm(ik._moore_penrose_times(above, v))
    regular = U @ np.diag([0.2, 0.19, 0.18]) @ V[:3]  # s_min = 18 r s_max: within 1 / (1 + 18^2)
    pure_regular = np.linalg.pinv(regular) @ v
    difference = np.linalg.norm(ik._moore_penrose_times(regular, v) - pure_regular)
    assert ik.MATRIX_DAMPING_RATIO <= 0.05 and difference < 4e-3 * np.linalg.norm(pure_regular)
    np.testing.assert_allclose(ik._moore_penrose_times(above, v, 0.0), np.linalg.pinv(above) @ v)
    q = ik.default_start("LArm")
    pure = ik.step("LArm", q, [0.1, 0.2, 0.0], "matrix", pinv_ratio=0.0)
    J = ik.position_and_jacobian("LArm", q, "matrix")[1]
    p = ik.position_and_jacobian("LArm", q, "matrix")[0]
    expected = q + ik.DEFAULT_DT * np.linalg.pinv(J) @ (ik.DEFAULT_GAIN * (np.array([0.1, 0.2, 0.0]) - p))
    np.testing.assert_allclose(pure, np.clip(expected, *nao.limits("LArm")), atol=1e-12)

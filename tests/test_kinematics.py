"""Forward kinematics (matrix and dual quaternion), Jacobians and CoM against independent references:
the URDF, finite differences, and each other."""

from __future__ import annotations

import numpy as np
import pytest
import urdf_reference as urdf
from hypothesis import given, settings
from hypothesis import strategies as st

from naoteleop import kinematics, nao
from naoteleop.errors import InvalidInputError, UnknownNameError

EFFECTOR_LINK = {"LArm": "l_gripper", "RArm": "r_gripper", "LLeg": "l_sole", "RLeg": "r_sole", "Head": "Head"}
RNG_SEED = 20140612


def random_angles(rng: np.random.Generator) -> dict[str, float]:
    return {name: rng.uniform(nao.JOINTS[name].lower, nao.JOINTS[name].upper) for name in nao.BODY_JOINTS}


def random_q(chain: str, rng: np.random.Generator) -> np.ndarray:
    lower, upper = nao.limits(chain)
    return rng.uniform(lower, upper)


@pytest.mark.parametrize("method", kinematics.METHODS)
@pytest.mark.parametrize("chain", nao.ALL_CHAINS)
def test_fk_matches_urdf(chain: str, method: str) -> None:
    rng = np.random.default_rng(RNG_SEED)
    for _ in range(100):
        q = random_q(chain, rng)
        angles = dict(zip(nao.joint_names(chain), q, strict=True))
        reference = urdf.link_pose(EFFECTOR_LINK[chain], angles)
        ours = kinematics.fk(chain, q, method=method)
        # measured: 3e-16 m, 1e-15 in the rotation (both methods); the bound leaves rounding room
        np.testing.assert_allclose(ours[:3, 3], reference[:3, 3], rtol=0, atol=1e-12)
        np.testing.assert_allclose(ours[:3, :3], reference[:3, :3], rtol=0, atol=1e-12)
        np.testing.assert_array_equal(ours[3], [0, 0, 0, 1])


@pytest.mark.parametrize("chain", nao.CHAINS)
def test_joint_frames_put_each_axis_on_the_urdf_joint(chain: str) -> None:
    joints, _ = urdf.load()
    rng = np.random.default_rng(RNG_SEED + 1)
    q = random_q(chain, rng)
    angles = dict(zip(nao.joint_names(chain), q, strict=True))
    frames = kinematics.joint_frames(chain, q)
    for i, name in enumerate(nao.joint_names(chain)):
        child_pose = urdf.link_pose(joints[name].child, angles)
        axis_in_torso = child_pose[:3, :3] @ joints[name].axis / np.linalg.norm(joints[name].axis)
        np.testing.assert_allclose(frames[i, :3, 3], child_pose[:3, 3], atol=1e-9)
        np.testing.assert_allclose(frames[i, :3, 2], axis_in_torso, atol=1e-9)


@settings(max_examples=60, deadline=None)
@given(st.sampled_from(nao.ALL_CHAINS), st.integers(0, 2**32 - 1))
def test_matrix_and_dual_quaternion_agree_and_stay_unit(chain: str, seed: int) -> None:
    q = random_q(chain, np.random.default_rng(seed))
    x = kinematics.fk_dq(chain, q)
    assert abs(x.norm().vec8()[0] - 1.0) < 1e-12
    assert np.linalg.norm(x.norm().vec8()[1:]) < 1e-12
    np.testing.assert_allclose(kinematics.matrix_from_dq(x), kinematics.fk_matrix(chain, q), atol=1e-12)


@settings(max_examples=60, deadline=None)
@given(
    st.floats(-np.pi, np.pi), st.floats(-1, 1), st.floats(-1, 1), st.floats(-1, 1), st.integers(0, 2**32 - 1)
)
def test_dual_quaternion_round_trip(angle: float, tx: float, ty: float, tz: float, seed: int) -> None:
    axis = np.random.default_rng(seed).normal(size=3)
    axis /= np.linalg.norm(axis)
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    T = np.eye(4)
    T[:3, :3] = np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K
    T[:3, 3] = (tx, ty, tz)
    x = kinematics.dq_from_matrix(T)
    np.testing.assert_allclose(x.translation().vec3(), T[:3, 3], atol=1e-12)
    np.testing.assert_allclose(kinematics.matrix_from_dq(x), T, atol=1e-12)
    quat = kinematics.quaternion_from_matrix(T[:3, :3])
    assert quat[0] >= 0 and abs(np.linalg.norm(quat) - 1) < 1e-12


@pytest.mark.parametrize("method", kinematics.METHODS)
@pytest.mark.parametrize("chain", nao.ALL_CHAINS)
def test_translation_jacobian_matches_finite_differences(chain: str, method: str) -> None:
    rng = np.random.default_rng(RNG_SEED + 2)
    h = 1e-6
    for _ in range(20):
        q = random_q(chain, rng)
        J = kinematics.translation_jacobian(chain, q, method=method)
        numeric = np.empty_like(J)
        for j in range(len(q)):
            dq = np.zeros_like(q)
            dq[j] = h
            numeric[:, j] = (
                kinematics.fk_matrix(chain, q + dq)[:3, 3] - kinematics.fk_matrix(chain, q - dq)[:3, 3]
            ) / (2 * h)
        np.testing.assert_allclose(J, numeric, atol=1e-8)


def test_com_matches_urdf_at_random_configurations() -> None:
    rng = np.random.default_rng(RNG_SEED + 3)
    for _ in range(50):
        angles = {
            name: rng.uniform(j.lower, j.upper) for name, j in nao.JOINTS.items() if name in nao.BODY_JOINTS
        }
        ours = kinematics.com(angles)
        reference = urdf.com(angles)
        # observed 1.6e-6 m: the URDF's finger and sensor frames carry 2 mg placeholder masses
        assert np.linalg.norm(ours - reference) < 1e-5
    np.testing.assert_allclose(kinematics.com({}), [0.0212, 0.0, -0.0356], atol=1e-4)  # DESIGN.md


def test_body_fk_puts_every_frame_and_the_com_where_the_urdf_does() -> None:
    joints, _ = urdf.load()
    rng = np.random.default_rng(RNG_SEED + 5)
    for trial in range(25):
        angles = random_angles(rng)
        if trial % 3 == 0:  # a missing joint counts as 0
            for name in rng.choice(sorted(angles), size=5, replace=False):
                del angles[name]
        full = {name: angles.get(name, 0.0) for name in nao.BODY_JOINTS}
        body = kinematics.body_fk(angles)
        for chain in nao.ALL_CHAINS:
            frames = body.chain_frames(chain)
            assert frames.shape == (nao.chain(chain).dof + 1, 4, 4)
            for i, name in enumerate(nao.joint_names(chain)):
                child = urdf.link_pose(joints[name].child, full)
                axis = child[:3, :3] @ joints[name].axis / np.linalg.norm(joints[name].axis)
                np.testing.assert_allclose(frames[i, :3, 3], child[:3, 3], rtol=0, atol=1e-12)
                np.testing.assert_allclose(frames[i, :3, 2], axis, rtol=0, atol=1e-12)
            reference = urdf.link_pose(EFFECTOR_LINK[chain], full)
            np.testing.assert_allclose(body.effector(chain), reference, rtol=0, atol=1e-12)
            np.testing.assert_array_equal(frames[-1], body.effector(chain))
        assert np.linalg.norm(body.com - urdf.com(full)) < 1e-5
    # whole chains replaced: the same as those angles given by name
    legs = {chain: random_q(chain, rng) for chain in ("LLeg", "RLeg")}
    merged = {**angles, **{n: v for c, q in legs.items() for n, v in zip(nao.joint_names(c), q, strict=True)}}
    np.testing.assert_array_equal(kinematics.body_fk(angles, legs).com, kinematics.body_fk(merged).com)


def test_body_fk_refuses_bad_input_naming_it() -> None:
    with pytest.raises(UnknownNameError, match="LKnee"):
        kinematics.body_fk({"LKnee": 0.1})
    with pytest.raises(InvalidInputError, match=r"LArm.*LElbowRoll"):
        kinematics.body_fk({"LElbowRoll": float("nan")})
    with pytest.raises(InvalidInputError, match="RLeg"):
        kinematics.body_fk({}, {"RLeg": [0.0, 0.0, np.inf, 0.0, 0.0, 0.0]})
    with pytest.raises(UnknownNameError, match="LArm"):
        kinematics.body_fk({}).effector("Arm")


@pytest.mark.parametrize("chain", nao.ALL_CHAINS)
def test_com_jacobian_matches_finite_differences(chain: str) -> None:
    rng = np.random.default_rng(RNG_SEED + 4)
    angles = {
        name: rng.uniform(j.lower, j.upper) for name, j in nao.JOINTS.items() if name in nao.BODY_JOINTS
    }
    J = kinematics.com_jacobian(chain, angles)
    h = 1e-6
    for j, name in enumerate(nao.joint_names(chain)):
        plus, minus = dict(angles), dict(angles)
        plus[name] += h
        minus[name] -= h
        numeric = (kinematics.com(plus) - kinematics.com(minus)) / (2 * h)
        np.testing.assert_allclose(J[:, j], numeric, atol=1e-8)


def test_bad_input_is_refused_clearly() -> None:
    with pytest.raises(InvalidInputError, match="LElbowRoll"):
        kinematics.fk("LArm", [0.1, 0.1, 0.1, float("nan"), 0.1])
    with pytest.raises(InvalidInputError, match="expected 6 joint angles"):
        kinematics.fk("LLeg", np.zeros(5), method="dq")
    with pytest.raises(UnknownNameError, match="matrix, dq"):
        kinematics.fk("LLeg", np.zeros(6), method="quaternion")  # type: ignore[arg-type]
    with pytest.raises(UnknownNameError, match="LShoulderPitch"):
        kinematics.com({"LShoulderPich": 0.0})


def test_inputs_are_not_mutated() -> None:
    q = np.array([0.1, 0.2, 0.3, -0.4, 0.5])
    before = q.copy()
    kinematics.fk("LArm", q)
    kinematics.fk("LArm", q, method="dq")
    kinematics.translation_jacobian("LArm", q, method="dq")
    np.testing.assert_array_equal(q, before)


@pytest.mark.parametrize("chain", ["LArm", "RArm"])
def test_batched_effector_positions_match_the_urdf(chain: str) -> None:
    """kinematics.effector_positions (M postures at once; ArmReach's workspace table) against the
    URDF's own kinematics (tests/reach_reference.py), at random postures inside the limits."""
    import reach_reference

    lower, upper = nao.limits(chain)
    q = np.random.default_rng(7).uniform(lower, upper, size=(200, len(lower)))
    np.testing.assert_allclose(
        kinematics.effector_positions(chain, q), reach_reference.gripper_positions(chain, q), atol=1e-6
    )

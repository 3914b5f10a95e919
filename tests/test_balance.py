"""Balance: polygon, margin, the support state machine, CoM shifting (kinematic, no MuJoCo)."""

from __future__ import annotations

import numpy as np
import pytest
import urdf_reference as urdf
from scipy.spatial import ConvexHull

from naoteleop import balance, kinematics, nao, rotations
from naoteleop.balance.ankle import _flat_ankle
from naoteleop.errors import InvalidInputError, UnknownNameError
from naoteleop.experiments import START_POSTURE


def test_convex_hull_matches_scipy() -> None:
    rng = np.random.default_rng(1)
    for _ in range(20):
        pts = rng.normal(size=(int(rng.integers(4, 30)), 2))
        hull = balance.convex_hull(pts)
        ref = ConvexHull(pts)
        assert set(map(tuple, hull)) == set(map(tuple, pts[ref.vertices]))
        x, y = hull[:, 0], hull[:, 1]
        area = 0.5 * np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y)
        assert area == pytest.approx(ref.volume)  # positive: counter-clockwise


def test_signed_margin_against_rectangle_geometry() -> None:
    rect = np.array([[0.0, 0.0], [0.1, 0.0], [0.1, 0.05], [0.0, 0.05]])
    rng = np.random.default_rng(2)
    for p in rng.uniform([-0.1, -0.1], [0.2, 0.15], size=(200, 2)):
        dx = max(0.0 - p[0], 0.0, p[0] - 0.1)
        dy = max(0.0 - p[1], 0.0, p[1] - 0.05)
        expected = min(p[0], 0.1 - p[0], p[1], 0.05 - p[1]) if dx == 0.0 and dy == 0.0 else -np.hypot(dx, dy)
        assert balance.signed_margin(p, rect) == pytest.approx(expected, abs=1e-12)


def test_margin_gradient_points_into_the_rectangle_from_its_nearest_edge() -> None:
    """Inside: the inward normal of the nearest edge; outside: toward the nearest point of the
    rectangle (both worked out from the rectangle, not from the margin's code)."""
    from naoteleop import geometry

    rect = np.array([[0.0, 0.0], [0.1, 0.0], [0.1, 0.05], [0.0, 0.05]])
    cases = {
        (0.09, 0.02): (-1.0, 0.0),  # nearest edge x = 0.1
        (0.05, 0.004): (0.0, 1.0),  # nearest edge y = 0
        (0.13, 0.02): (-1.0, 0.0),  # outside, beyond x = 0.1
        (0.13, 0.09): (-0.6, -0.8),  # outside, beyond the corner (0.1, 0.05): (0.03, 0.04) away
    }
    for point, expected in cases.items():
        np.testing.assert_allclose(geometry.margin_gradient(point, rect), expected, atol=1e-6)


def test_double_support_polygon_is_hull_of_both_soles() -> None:
    angles = dict(nao.STAND_INIT)
    st = balance.stability(angles, "double")
    points = []
    for side, chain in (("left", "LLeg"), ("right", "RLeg")):
        T = kinematics.fk(chain, [angles[n] for n in nao.joint_names(chain)], method="dq")
        points.append(balance.contact_points_in_torso(side, T))
    pts = np.vstack(points)
    ref = ConvexHull(pts[:, :2])  # the soles are coplanar; area is rotation-invariant up to the tilt
    x, y = st.polygon[:, 0], st.polygon[:, 1]
    area = 0.5 * np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y)
    lean = -sum(angles[f"L{j}Pitch"] for j in ("Hip", "Knee", "Ankle"))  # torso pitch, soles flat
    assert area == pytest.approx(ref.volume / np.cos(lean), rel=1e-3)
    # independent reference: the URDF's eight FSR frames, in the ground frame of the left sole
    fsr = np.array(
        [urdf.link_pose(f"{s}Fsr{c}_frame", angles)[:3, 3] for s in "LR" for c in ("FL", "FR", "RL", "RR")]
    )
    ground = (fsr - st.origin_in_torso) @ st.R_ground_torso.T
    np.testing.assert_allclose(ground[:, 2], 0.0, atol=1e-9)  # every FSR on the floor
    hull = ground[ConvexHull(ground[:, :2]).vertices, :2]
    _assert_same_polygon(st.polygon, hull, tolerance_m=1e-9)
    assert st.margin_m > 0.02
    left = balance.stability(angles, "left")
    assert left.margin_m < 0  # the CoM is between the feet, outside one foot's polygon


def test_unknown_support_raises() -> None:
    with pytest.raises(UnknownNameError):
        balance.stability(dict(nao.STAND_INIT), "both")


class _Loop:
    """The balancer on an ideal robot: the commanded legs are the measured ones."""

    def __init__(self, solver: str = "dq") -> None:
        self.angles = dict(START_POSTURE)
        self.b = balance.Balancer(solver=solver)
        self.b.reset(self.angles)
        self.trace: list[tuple[str, str]] = []
        self.outputs: list[balance.BalanceOutput] = []
        self.prev = {n: self.angles[n] for n in self.b._names["left"] + self.b._names["right"]}

    def run(self, request: str, ticks: int, offset=(0.0, 0.0, 0.04)) -> balance.BalanceOutput:
        out = None
        for _ in range(ticks):
            out = self.b.update(self.angles, request, offset)
            for n, v in out.leg_angles.items():
                j = nao.JOINTS[n]
                assert j.lower <= v <= j.upper
                assert abs(v - self.prev[n]) <= j.velocity * self.b.dt + 1e-12
            assert out.leg_angles["LHipYawPitch"] == out.leg_angles["RHipYawPitch"]
            self.prev = dict(out.leg_angles)
            self.angles.update(out.leg_angles)
            self.trace.append((out.support, out.phase))
            self.outputs.append(out)
        assert out is not None
        return out

    def phases(self) -> list[tuple[str, str]]:
        compact: list[tuple[str, str]] = []
        for item in self.trace:
            if not compact or compact[-1] != item:
                compact.append(item)
        return compact


@pytest.mark.parametrize("side", ["left", "right"])
def test_full_cycle_shift_lift_land_recenter(side: str) -> None:
    loop = _Loop()
    loop.run("double", 20)
    out = loop.run(side, 300)
    assert (out.support, out.phase) == (side, "single")
    # the CoM was over the support foot before the swing foot left the floor
    first_single = loop.trace.index((side, "single"))
    assert loop.trace[first_single - 1] == ("double", "shift")
    st = balance.stability(loop.angles, side)
    assert st.margin_m >= loop.b.min_margin_m - 1e-3
    np.testing.assert_allclose(out.swing_offset, [0, 0, 0.04], atol=1e-9)
    # the swing sole is 4 cm above the support sole's plane, both soles flat
    poses = balance.sole_poses(loop.angles)
    swing = balance.OTHER_SIDE[side]
    R_ground_torso = poses[side][:3, :3].T
    rel = R_ground_torso @ (poses[swing][:3, 3] - poses[side][:3, 3])
    assert rel[2] == pytest.approx(0.04, abs=2e-3)
    np.testing.assert_allclose(poses[side][:3, 2], loop.b.R_torso_sole0[:, 2], atol=1e-6)  # flat
    assert poses[side][:3, 2] @ poses[swing][:3, 2] > np.cos(np.deg2rad(4.0))  # swing near-flat
    out = loop.run("double", 400)
    assert (out.support, out.phase) == ("double", "stand")
    assert loop.phases() == [
        ("double", "stand"),
        ("double", "shift"),
        (side, "single"),
        (side, "land"),
        ("double", "recenter"),
        ("double", "stand"),
    ]
    assert out.com_margin_m > 0.02
    # the swing foot was back at its nominal place before the CoM started back to the middle
    first_recenter = loop.trace.index(("double", "recenter"))
    np.testing.assert_allclose(loop.outputs[first_recenter].swing_offset, 0.0, atol=1e-12)
    landing = [o for o in loop.outputs if o.phase == "land"]
    assert all(o.support == side for o in landing)
    z = [o.swing_offset[2] for o in landing]
    assert z == sorted(z, reverse=True)  # it only went down
    # while landing the CoM is still driven over the support foot's centre
    centre = balance.polygon_centroid(landing[0].polygon)
    np.testing.assert_allclose(landing[-1].com_target_xy, centre, atol=2e-3)


def test_left_to_right_is_refused_and_goes_through_double() -> None:
    loop = _Loop()
    loop.run("left", 300)
    assert loop.trace[-1] == ("left", "single")
    out = loop.run("right", 1)
    assert out.support == "left" and out.phase == "land"  # refused: the left foot still carries
    loop.run("right", 600)
    supports = [s for s, _ in loop.phases()]
    i_left = max(i for i, s in enumerate(supports) if s == "left")
    i_right = supports.index("right")
    assert i_right > i_left and "double" in supports[i_left:i_right]
    assert loop.trace[-1] == ("right", "single")


def test_cancel_during_shift_and_resume_during_land() -> None:
    loop = _Loop()
    loop.run("left", 5)
    assert loop.trace[-1] == ("double", "shift")
    out = loop.run("double", 1)
    assert (out.support, out.phase) == ("double", "recenter")
    loop.run("double", 300)
    assert loop.trace[-1] == ("double", "stand")
    loop.run("right", 300)
    assert loop.trace[-1] == ("right", "single")
    out = loop.run("double", 3)
    assert out.phase == "land"
    out = loop.run("right", 1)
    assert (out.support, out.phase) == ("right", "single")


def test_matrix_solver_cycle() -> None:
    loop = _Loop("matrix")
    out = loop.run("right", 300)
    assert (out.support, out.phase) == ("right", "single")
    assert balance.stability(loop.angles, "right").margin_m > 0.01


def test_bad_inputs_raise() -> None:
    b = balance.Balancer()
    b.reset(dict(START_POSTURE))
    with pytest.raises(UnknownNameError):
        b.update(dict(START_POSTURE), "hop")
    with pytest.raises(InvalidInputError):
        b.update(dict(START_POSTURE), "left", (0.0, float("nan"), 0.0))
    with pytest.raises(InvalidInputError):
        b.update(dict(START_POSTURE), "left", None, float("nan"), 0.0)
    with pytest.raises(UnknownNameError):
        balance.Balancer(solver="qp")


def test_flat_ankle_cancels_the_leg_orientation() -> None:
    rng = np.random.default_rng(7)
    checked = 0
    for side, chain in (("left", "LLeg"), ("right", "RLeg")):
        lower, upper = nao.limits(chain)
        for _ in range(30):
            q = rng.uniform(lower, upper)
            q[0] = rng.uniform(-0.3, 0.3)
            goal = balance.rotation_from_tilt(*rng.uniform(-0.15, 0.15, 2)).T
            pitch, roll = _flat_ankle(side, q, goal)
            if min(pitch - lower[4], upper[4] - pitch, roll - lower[5], upper[5] - roll) < 1e-9:
                continue  # clipped at a limit: the sole cannot be flat
            q[4], q[5] = pitch, roll
            T = kinematics.fk(chain, q, method="dq")
            np.testing.assert_allclose(T[:3, 2], goal[:, 2], atol=1e-9)
            checked += 1
    assert checked >= 10


def test_tilt_rotations_against_scipy() -> None:
    """AngleX/AngleY are the X and Y angles of an intrinsic Z-Y-X rotation (yaw, pitch, roll)."""
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(12)
    for _ in range(20):
        yaw, ay, ax = rng.uniform(-0.5, 0.5, 3)
        R = Rotation.from_euler("ZYX", [yaw, ay, ax]).as_matrix()
        np.testing.assert_allclose(rotations.tilt_from_rotation(R), (ax, ay), rtol=0, atol=1e-12)
        no_yaw = Rotation.from_euler("ZYX", [0.0, ay, ax]).as_matrix()
        np.testing.assert_allclose(rotations.rotation_from_tilt(ax, ay), no_yaw, rtol=0, atol=1e-15)
        np.testing.assert_allclose(rotations.heading_free(R), no_yaw, rtol=0, atol=1e-12)
        T = np.eye(4)
        T[:3, :3] = R.T  # a sole's orientation in the torso frame, the torso being R in the world
        rows = rotations.heading_free_rows_of_transpose(T.tolist())
        np.testing.assert_allclose(np.array(rows), no_yaw, rtol=0, atol=1e-12)


@pytest.mark.parametrize("tilt", [None, (0.004, -0.003)])
def test_update_outputs_match_stability_and_the_target_formula(tilt: tuple[float, float] | None) -> None:
    """Each tick's CoM, polygon and margin are :func:`balance.stability` of the measured posture
    (a straightforward FK + kinematics.com + convex_hull + signed_margin), and the sole targets
    are ``R_goal^T (R_ground_torso0 nominal + shift [+ swing offset])``."""
    b = balance.Balancer()
    angles = dict(START_POSTURE)
    b.reset(angles)
    # a measured inclination a little off the reset one (the correction integrates the difference)
    tx, ty = (None, None) if tilt is None else (b.tilt0[0] + tilt[0], b.tilt0[1] + tilt[1])
    rng = np.random.default_rng(13)
    support_before = b.support
    checked = 0
    seen: set[tuple[str, str]] = set()
    for request, ticks in (("double", 5), ("left", 250), ("double", 60)):
        for _ in range(ticks):
            measured = dict(angles)
            measured["LShoulderPitch"] = measured.get("LShoulderPitch", 0.0) + float(rng.normal(0, 0.05))
            out = b.update(measured, request, (0.01, 0.0, 0.03), tx, ty)
            if out.support == support_before:  # the frame of this tick's support was used
                st = balance.stability(measured, out.support, tx, ty)
                np.testing.assert_allclose(out.com_xy, st.com_xy, rtol=0, atol=1e-12)
                assert out.com_margin_m == pytest.approx(st.margin_m, abs=1e-12)
                _assert_same_polygon(out.polygon, st.polygon)
                checked += 1
            support_before = out.support
            R_goal = balance.rotation_from_tilt(*b.tilt_correction) @ b.R_ground_torso0
            for side in ("left", "right"):
                v = b.R_ground_torso0 @ b.nominal[side] + np.array([*b.foot_shift, 0.0])
                if out.support == balance.OTHER_SIDE[side]:
                    v = v + out.swing_offset
                np.testing.assert_allclose(out.sole_targets[side], R_goal.T @ v, rtol=0, atol=1e-12)
            angles.update(measured)
            angles.update(out.leg_angles)
            seen.add((out.support, out.phase))
    assert checked > 250
    assert {("left", "single"), ("double", "recenter")} <= seen


def _area(polygon: np.ndarray) -> float:
    x, y = polygon[:, 0], polygon[:, 1]
    return float(0.5 * np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


def _assert_same_polygon(a: np.ndarray, b: np.ndarray, tolerance_m: float = 1e-12) -> None:
    """The same convex region: each one's vertices on the other's boundary, equal areas (a vertex
    on a straight edge, kept or dropped by rounding, does not count)."""
    for p, poly in [(p, b) for p in a] + [(p, a) for p in b]:
        assert abs(balance.signed_margin(p, poly)) < tolerance_m
    assert _area(a) == pytest.approx(_area(b), abs=100 * tolerance_m**2 + 1e-14)


def test_the_feet_follow_the_arms_fast_com_motion_and_let_the_slow_part_go() -> None:
    """``"capture"``: a step of both arms' commanded joints (``arm_angles``) moves the feet
    (:attr:`Balancer.momentum_shift`, ground axes, no tilt measured) by ``momentum_gain`` times
    the whole-body CoM's change (``kinematics.com`` at the two postures: the body's FK, not the
    per-chain share the balancer sums), and the shift fades with ``momentum_filter_s`` (below
    2 % of it after 2 s); the seed's ``"static"`` balance moves nothing for it."""
    start = dict(START_POSTURE)
    raised = dict(start)  # both arms forward (mirrored: the rolls and elbow yaws change sign)
    raised.update(LShoulderPitch=-0.6, LShoulderRoll=0.1, LElbowYaw=-1.0, LElbowRoll=-0.9)
    raised.update(RShoulderPitch=-0.6, RShoulderRoll=-0.1, RElbowYaw=1.0, RElbowRoll=0.9)
    arms = {n: raised[n] for c in ("LArm", "RArm") for n in nao.joint_names(c)}
    expected = kinematics.com(raised) - kinematics.com(start)
    for method in ("capture", "static"):
        b = balance.Balancer("dq", 0.01, method=method)
        b.reset(start)
        for _ in range(20):
            b.update(start, "double")
        b.update(start, "double", arm_angles=arms)
        if method == "static":
            assert np.allclose(b.momentum_shift, 0.0)
            continue
        R = np.asarray(b.R_ground_torso0)
        want = b.momentum_gain * (R @ expected)[:2] * (1.0 - 0.01 / (0.01 + b.momentum_filter_s))
        np.testing.assert_allclose(b.momentum_shift, want, rtol=0.02, atol=1e-5)
        assert np.linalg.norm(want) > 0.003  # the arms' raise moves the CoM by millimetres
        for _ in range(200):
            b.update(start, "double", arm_angles=arms)
        assert np.linalg.norm(b.momentum_shift) < 0.02 * np.linalg.norm(want)
        # a NaN command (the safety layer holds it) counts as the measured angle: no error, no NaN
        out = b.update(start, "double", arm_angles={**arms, "LShoulderPitch": float("nan")})
        assert np.all(np.isfinite(b.momentum_shift))
        assert all(np.isfinite(v) for v in out.leg_angles.values())
        assert np.linalg.norm(b.momentum_shift) > 0.5 * np.linalg.norm(want)  # the arm back down

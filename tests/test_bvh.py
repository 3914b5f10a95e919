"""BVH source: the real CMU clips, generated rigs of other naming styles / units / axes whose true
joint positions are computed here with scipy's rotations (independent of the loader's FK), bad
files, and a hypothesis fuzz of the parser."""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from naoteleop.errors import FileFormatError, UnknownNameError
from naoteleop.skeleton import OPENNI_JOINTS
from naoteleop.sources import load
from naoteleop.sources.bvh import MAX_JOINTS, load_bvh, name_side, parse_bvh

MOCAP = Path(__file__).resolve().parents[1] / "data" / "mocap"
CLIPS = ("01_01.bvh", "131_01.bvh", "131_03.bvh")


def _frames_count(path: Path) -> int:
    match = re.search(r"Frames:\s*(\d+)", path.read_text())
    assert match
    return int(match.group(1))


# --- Real clips ---------------------------------------------------------------------------------


@pytest.mark.parametrize("clip", CLIPS)
def test_real_clip_loads_with_no_options(clip: str) -> None:
    path = MOCAP / clip
    m = load(path)
    assert len(m) == _frames_count(path)
    assert 1.2 <= m.standing_height() <= 2.1
    assert m.meta["units"] == "cmu"  # the README: CMU length units
    assert np.all(np.isfinite(m.positions))
    assert m.valid.all()
    assert m.fps == pytest.approx(120.0, rel=1e-3)
    # z is up: head above the hips above the ankles in (almost) every frame
    head, feet = m.joint("head")[:, 2], np.maximum(m.joint("left_foot")[:, 2], m.joint("right_foot")[:, 2])
    hips = 0.5 * (m.joint("left_hip")[:, 2] + m.joint("right_hip")[:, 2])
    assert np.mean((head > hips) & (hips > feet)) > 0.95
    # facing +x at the first frame: the left hip is at +y of the right one
    d = m.joint("left_hip")[0] - m.joint("right_hip")[0]
    assert d[1] > 0.1 and abs(d[0]) < 0.03
    # the person's left is their left: seen from above, forward x left = up
    shoulder_left = m.joint("left_shoulder")[0] - m.joint("right_shoulder")[0]
    assert shoulder_left[1] > 0.2


def test_real_clips_two_naming_styles_map_to_the_same_anatomy() -> None:
    a = load(MOCAP / "01_01.bvh")
    b = load(MOCAP / "131_01.bvh")
    assert a.meta["mapping"]["left_elbow"] == ["LeftForeArm"]
    assert b.meta["mapping"]["left_elbow"] == ["LeftElbow"]
    assert b.meta["mapping"]["left_shoulder"] == ["LeftShoulder"]
    assert a.meta["mapping"]["left_shoulder"] == ["LeftArm"]
    for m in (a, b):
        # human proportions: upper arm 0.15-0.35 m, thigh 0.3-0.55 m, forearm shorter than upper arm + 5 cm
        ua = m.segment_length("left_shoulder", "left_elbow")
        fa = m.segment_length("left_elbow", "left_hand")
        th = m.segment_length("left_hip", "left_knee")
        assert 0.15 < ua < 0.35 and 0.15 < fa < ua + 0.05 and 0.3 < th < 0.55


def test_units_override() -> None:
    auto = load(MOCAP / "131_03.bvh")
    cm = load(MOCAP / "131_03.bvh", units="cm")
    scaled = load(MOCAP / "131_03.bvh", scale=0.02)
    ratio = auto.meta["metres_per_unit"]
    assert cm.standing_height() == pytest.approx(auto.standing_height() * 0.01 / ratio, rel=1e-9)
    assert scaled.standing_height() == pytest.approx(auto.standing_height() * 0.02 / ratio, rel=1e-9)
    with pytest.raises(UnknownNameError):
        load(MOCAP / "131_03.bvh", units="furlong")


# --- Generated rigs -----------------------------------------------------------------------------

# Keys of a generic humanoid, offsets [m] in a Y-up rest pose facing +z with the left at +x.
_BASE: list[tuple[str, str | None, tuple[float, float, float]]] = [
    ("hips", None, (0.0, 0.95, 0.0)),
    ("l_hipjoint", "hips", (0.0, 0.0, 0.0)),
    ("l_hip", "l_hipjoint", (0.09, -0.06, 0.0)),
    ("l_knee", "l_hip", (0.0, -0.42, 0.02)),
    ("l_ankle", "l_knee", (0.0, -0.41, -0.03)),
    ("l_toe", "l_ankle", (0.0, -0.05, 0.13)),
    ("l_toe_end", "l_toe", (0.0, 0.0, 0.05)),
    ("r_hipjoint", "hips", (0.0, 0.0, 0.0)),
    ("r_hip", "r_hipjoint", (-0.09, -0.06, 0.0)),
    ("r_knee", "r_hip", (0.0, -0.42, 0.02)),
    ("r_ankle", "r_knee", (0.0, -0.41, -0.03)),
    ("r_toe", "r_ankle", (0.0, -0.05, 0.13)),
    ("r_toe_end", "r_toe", (0.0, 0.0, 0.05)),
    ("spine", "hips", (0.0, 0.12, 0.0)),
    ("chest", "spine", (0.0, 0.25, 0.0)),
    ("neck", "chest", (0.0, 0.13, 0.0)),
    ("head", "neck", (0.0, 0.10, 0.02)),
    ("head_end", "head", (0.0, 0.18, 0.0)),
    ("l_clav", "chest", (0.03, 0.08, 0.0)),
    ("l_shoulder", "l_clav", (0.14, 0.02, 0.0)),
    ("l_elbow", "l_shoulder", (0.0, -0.30, 0.0)),
    ("l_wrist", "l_elbow", (0.0, -0.26, 0.0)),
    ("l_finger", "l_wrist", (0.0, -0.09, 0.0)),
    ("l_finger_end", "l_finger", (0.0, -0.04, 0.0)),
    ("l_thumb", "l_wrist", (0.0, -0.03, 0.03)),
    ("l_thumb_end", "l_thumb", (0.0, -0.03, 0.0)),
    ("r_clav", "chest", (-0.03, 0.08, 0.0)),
    ("r_shoulder", "r_clav", (-0.14, 0.02, 0.0)),
    ("r_elbow", "r_shoulder", (0.0, -0.30, 0.0)),
    ("r_wrist", "r_elbow", (0.0, -0.26, 0.0)),
    ("r_finger", "r_wrist", (0.0, -0.09, 0.0)),
    ("r_finger_end", "r_finger", (0.0, -0.04, 0.0)),
    ("r_thumb", "r_wrist", (0.0, -0.03, -0.03)),
    ("r_thumb_end", "r_thumb", (0.0, -0.03, 0.0)),
]

_EXPECTED = {
    "neck": ("neck",),
    "head": ("head", "head_end"),
    "left_shoulder": ("l_shoulder",),
    "left_elbow": ("l_elbow",),
    "left_hand": ("l_wrist",),
    "right_shoulder": ("r_shoulder",),
    "right_elbow": ("r_elbow",),
    "right_hand": ("r_wrist",),
    "left_hip": ("l_hip",),
    "left_knee": ("l_knee",),
    "left_foot": ("l_ankle",),
    "right_hip": ("r_hip",),
    "right_knee": ("r_knee",),
    "right_foot": ("r_ankle",),
}


def _side_names(pattern: str, names: dict[str, str]) -> dict[str, str]:
    out = {}
    for key, base in names.items():
        if "{S}" in base or "{s}" in base:
            out["l_" + key] = base.replace("{S}", "Left" if pattern == "word" else "L").replace("{s}", "l")
            out["r_" + key] = base.replace("{S}", "Right" if pattern == "word" else "R").replace("{s}", "r")
        else:
            out[key] = base
    return out


STYLES: dict[str, dict[str, object]] = {
    # mixamo: namespace prefix, Left/Right words, cm, Y-up, ZXY rotations
    "mixamo-cm-yup": {
        "names": {
            "hips": "mixamorig:Hips",
            "hipjoint": None,  # dropped: mixamo has no hip joint node
            "hip": "mixamorig:{S}UpLeg",
            "knee": "mixamorig:{S}Leg",
            "ankle": "mixamorig:{S}Foot",
            "toe": "mixamorig:{S}ToeBase",
            "toe_end": "mixamorig:{S}Toe_End",
            "spine": "mixamorig:Spine",
            "chest": "mixamorig:Spine2",
            "neck": "mixamorig:Neck",
            "head": "mixamorig:Head",
            "head_end": "mixamorig:HeadTop_End",
            "clav": "mixamorig:{S}Shoulder",
            "shoulder": "mixamorig:{S}Arm",
            "elbow": "mixamorig:{S}ForeArm",
            "wrist": "mixamorig:{S}Hand",
            "finger": "mixamorig:{S}HandMiddle1",
            "finger_end": "mixamorig:{S}HandMiddle4",
            "thumb": "mixamorig:{S}HandThumb1",
            "thumb_end": "mixamorig:{S}HandThumb4",
        },
        "side": "word",
        "scale": 100.0,
        "up": "y",
        "order": "ZXY",
        "positions_everywhere": False,
    },
    # _L/_R suffixes, metres, Z-up, XYZ rotations, position channels on every joint
    "suffix-m-zup": {
        "names": {
            "hips": "Pelvis",
            "hipjoint": "Hip_{s}_joint",
            "hip": "UpperLeg_{S}",
            "knee": "LowerLeg_{S}",
            "ankle": "Foot_{S}",
            "toe": "Toes_{S}",
            "toe_end": "Toes_{S}_end",
            "spine": "Spine",
            "chest": "Chest",
            "neck": "Neck",
            "head": "Head",
            "head_end": "Head_top",
            "clav": "Clavicle_{S}",
            "shoulder": "UpperArm_{S}",
            "elbow": "LowerArm_{S}",
            "wrist": "Hand_{S}",
            "finger": "Finger_{S}",
            "finger_end": "Finger_{S}_end",
            "thumb": "Thumb_{S}",
            "thumb_end": "Thumb_{S}_end",
        },
        "side": "letter",
        "scale": 1.0,
        "up": "z",
        "order": "XYZ",
        "positions_everywhere": True,
    },
    # l_/r_ prefixes (lower case), mm, Y-up, YXZ rotations; Shoulder/Elbow/Wrist after a collar
    "prefix-mm-yup": {
        "names": {
            "hips": "root",
            "hipjoint": None,
            "hip": "{s}_hip",
            "knee": "{s}_knee",
            "ankle": "{s}_ankle",
            "toe": "{s}_toes",
            "toe_end": "{s}_toes_tip",
            "spine": "lower_back",
            "chest": "upper_back",
            "neck": "neck_base",
            "head": "skull",
            "head_end": "skull_top",
            "clav": "{s}_collar",
            "shoulder": "{s}_shoulder",
            "elbow": "{s}_elbow",
            "wrist": "{s}_wrist",
            "finger": "{s}_middle",
            "finger_end": "{s}_middle_tip",
            "thumb": "{s}_thumb",
            "thumb_end": "{s}_thumb_tip",
        },
        "side": "letter",
        "scale": 1000.0,
        "up": "y",
        "order": "YXZ",
        "positions_everywhere": False,
    },
    # 3ds Max Biped: lone L/R words, legs hanging from the spine (not the pelvis), inches, Z-up
    "biped-in-zup": {
        "names": {
            "hips": "Bip01 Pelvis",
            "hipjoint": None,
            "hip": "Bip01 {S} Thigh",
            "knee": "Bip01 {S} Calf",
            "ankle": "Bip01 {S} Foot",
            "toe": "Bip01 {S} Toe0",
            "toe_end": "Bip01 {S} Toe0Nub",
            "spine": "Bip01 Spine",
            "chest": "Bip01 Spine1",
            "neck": "Bip01 Neck",
            "head": "Bip01 Head",
            "head_end": "Bip01 HeadNub",
            "clav": "Bip01 {S} Clavicle",
            "shoulder": "Bip01 {S} UpperArm",
            "elbow": "Bip01 {S} Forearm",
            "wrist": "Bip01 {S} Hand",
            "finger": "Bip01 {S} Finger2",
            "finger_end": "Bip01 {S} Finger2Nub",
            "thumb": "Bip01 {S} Finger0",
            "thumb_end": "Bip01 {S} Finger0Nub",
        },
        "side": "letter",
        "scale": 1.0 / 0.0254,
        "up": "z",
        "order": "ZXY",
        "positions_everywhere": False,
        "legs_parent": "spine",
    },
    # anonymous names (sides from the rest pose: the toes point forward), inches, Y-up
    "anonymous-in-yup": {
        "names": {
            k: f"J{i}"
            for i, k in enumerate(
                [
                    *("hips", "hipjoint", "hip", "knee", "ankle", "toe", "toe_end", "spine", "chest", "neck"),
                    *("head", "head_end", "clav", "shoulder", "elbow", "wrist", "finger", "finger_end"),
                    *("thumb", "thumb_end"),
                ]
            )
        },
        "side": "anon",
        "scale": 1.0 / 0.0254,
        "up": "y",
        "order": "ZYX",
        "positions_everywhere": False,
    },
}


@dataclass
class Rig:
    text: str
    expected_world: dict[str, np.ndarray]  # key -> (N, 3) metres, in the rig's axes
    names: dict[str, str]
    n_frames: int


def _rig_names(style: dict[str, object]) -> dict[str, str | None]:
    names: dict[str, str | None] = {}
    base: dict[str, str | None] = style["names"]  # type: ignore[assignment]
    for key, _, _ in _BASE:
        part = key[2:] if key[:2] in ("l_", "r_") else key
        template = base[part]
        if template is None:
            names[key] = None
            continue
        if style["side"] == "anon":
            names[key] = f"{template}{'a' if key.startswith('l_') else 'b' if key.startswith('r_') else ''}"
            continue
        left = key.startswith("l_")
        word = "Left" if left else "Right"
        letter = "L" if left else "R"
        names[key] = template.replace("{S}", word if style["side"] == "word" else letter).replace(
            "{s}", "l" if left else "r"
        )
    return names


def make_rig(style_name: str, n_frames: int = 30, seed: int = 1) -> Rig:
    """A BVH text of the generic humanoid in one style, with random motion, and the true world
    positions of its nodes computed with scipy (metres, in the rig's own axes)."""
    style = STYLES[style_name]
    names = _rig_names(style)
    scale = float(style["scale"])  # type: ignore[arg-type]
    order = str(style["order"])
    # the rig's axes: Y-up as defined, or Z-up (x left, -y forward... we map (x, y, z)_yup -> (x, -z, y))
    to_rig = np.eye(3) if style["up"] == "y" else np.array([[1.0, 0, 0], [0, 0, -1.0], [0, 1.0, 0]])
    # resolve dropped nodes (their children hang from the dropped node's parent)
    parent_of: dict[str, str | None] = {}
    offset_of: dict[str, np.ndarray] = {}
    spine_offset = np.asarray(next(o for k, _, o in _BASE if k == "spine"))
    for key, parent, off in _BASE:
        p = parent
        extra = np.zeros(3)
        if key in ("l_hipjoint", "r_hipjoint") and style.get("legs_parent") == "spine":
            p = "spine"  # same world positions, hung from the spine
            extra = -spine_offset
        while p is not None and names[p] is None:
            extra += offset_of.get(p, np.zeros(3))
            p = parent_of[p]
        parent_of[key] = p
        offset_of[key] = np.asarray(off) + extra
    keys = [k for k, _, _ in _BASE if names[k] is not None]
    children = {k: [c for c in keys if parent_of[c] == k] for k in keys}
    order_dfs: list[str] = []
    stack = [keys[0]]
    while stack:  # parents before children
        k = stack.pop()
        order_dfs.append(k)
        stack.extend(reversed(children[k]))
    keys = order_dfs
    ends = {k for k in keys if not children[k]}
    rng = np.random.default_rng(seed)
    t = np.linspace(0, 1, n_frames)
    # smooth random angles per joint (degrees), root translation and yaw
    angles = {
        k: np.stack(
            [
                a * np.sin(2 * np.pi * (f * t + ph))
                for a, f, ph in rng.uniform([0, 0.3, 0], [25, 1.2, 1], (3, 3))
            ],
            axis=1,
        )
        for k in keys
    }
    root_pos = np.stack([0.3 * t, 0.95 + 0.02 * np.sin(4 * t), 0.2 * t], axis=1)  # Y-up metres
    angles[keys[0]][:, 1] += 40.0 * t  # a turn about the vertical (Y in the Y-up rest frame)
    # world positions with scipy (Y-up metres), then in the rig's axes
    world_R: dict[str, np.ndarray] = {}
    world_p: dict[str, np.ndarray] = {}
    for k in keys:
        R = Rotation.from_euler(
            order, angles[k][:, ["XYZ".index(c) for c in order]], degrees=True
        ).as_matrix()
        if k in ends:
            R = np.broadcast_to(np.eye(3), (n_frames, 3, 3))
        if parent_of[k] is None:
            world_p[k] = root_pos
            world_R[k] = R
        else:
            pk = parent_of[k]
            assert pk is not None
            world_p[k] = world_p[pk] + np.einsum("nij,j->ni", world_R[pk], offset_of[k])
            world_R[k] = world_R[pk] @ R
    # the rig's axes: conjugate everything by to_rig (offsets, angles' axes) - simplest is to
    # write the file in Y-up and rotate the *root* by to_rig... instead we express offsets and
    # rotations in rig axes: R_rig = A R A^T, offset_rig = A offset.
    A = to_rig
    lines = ["HIERARCHY"]
    channel_cols: list[np.ndarray] = []

    def rig_angles(k: str) -> np.ndarray:
        # Euler angles of A R A^T in the same order (rotations about rig axes)
        R = Rotation.from_euler(
            order, angles[k][:, ["XYZ".index(c) for c in order]], degrees=True
        ).as_matrix()
        return Rotation.from_matrix(A @ R @ A.T).as_euler(order, degrees=True)

    def emit(k: str, depth: int) -> None:
        ind = "  " * depth
        off = A @ offset_of[k] * scale
        if k in ends:
            lines.append(f"{ind}End Site")
            lines.append(f"{ind}{{")
            lines.append(f"{ind}  OFFSET {off[0]:.9f} {off[1]:.9f} {off[2]:.9f}")
            lines.append(f"{ind}}}")
            return
        head = "ROOT" if parent_of[k] is None else "JOINT"
        lines.append(f"{ind}{head} {names[k]}")
        lines.append(f"{ind}{{")
        lines.append(f"{ind}  OFFSET {off[0]:.9f} {off[1]:.9f} {off[2]:.9f}")
        rot_names = [f"{c}rotation" for c in order]
        if parent_of[k] is None or style["positions_everywhere"]:
            lines.append(f"{ind}  CHANNELS 6 Xposition Yposition Zposition {' '.join(rot_names)}")
            pos = (A @ root_pos.T).T * scale if parent_of[k] is None else np.broadcast_to(off, (n_frames, 3))
            channel_cols.append(pos)
        else:
            lines.append(f"{ind}  CHANNELS 3 {' '.join(rot_names)}")
        channel_cols.append(rig_angles(k))
        for c in children[k]:
            emit(c, depth + 1)
        lines.append(f"{ind}}}")

    emit(keys[0], 0)
    data = np.concatenate(channel_cols, axis=1)
    lines += ["MOTION", f"Frames: {n_frames}", "Frame Time: 0.0333333"]
    lines += [" ".join(f"{v:.9f}" for v in row) for row in data]
    expected = {k: (A @ world_p[k].T).T for k in keys}
    return Rig("\n".join(lines) + "\n", expected, {k: v for k, v in names.items() if v}, n_frames)


def _expected_openni(rig: Rig) -> dict[str, np.ndarray]:
    out = {j: np.mean([rig.expected_world[k] for k in keys], axis=0) for j, keys in _EXPECTED.items()}
    out["torso"] = 0.5 * (out["neck"] + 0.5 * (out["left_hip"] + out["right_hip"]))
    return out


def _up_matrix(style: str) -> np.ndarray:
    # what the loader must apply: Y-up -> z-up by +90 deg about x; Z-up unchanged
    return np.array([[1.0, 0, 0], [0, 0, -1.0], [0, 1.0, 0]]) if STYLES[style]["up"] == "y" else np.eye(3)


@pytest.mark.parametrize("style", list(STYLES))
def test_generated_rig_positions_recovered(style: str, tmp_path: Path) -> None:
    rig = make_rig(style)
    path = tmp_path / f"{style}.bvh"
    path.write_text(rig.text)
    m = load_bvh(path, face_forward_x=False)
    assert len(m) == rig.n_frames
    assert m.meta["units"] in ("m", "cm", "mm", "in")
    assert m.meta["metres_per_unit"] == pytest.approx(1.0 / float(STYLES[style]["scale"]))  # type: ignore[arg-type]
    U = _up_matrix(style)
    for joint, expected in _expected_openni(rig).items():
        np.testing.assert_allclose(m.joint(joint), expected @ U.T, atol=1e-6, err_msg=f"{style} {joint}")
    assert 1.6 < m.standing_height() < 1.9


@pytest.mark.parametrize("style", list(STYLES))
def test_generated_rig_faces_x_and_left_is_left(style: str, tmp_path: Path) -> None:
    rig = make_rig(style)
    path = tmp_path / f"{style}.bvh"
    path.write_text(rig.text)
    m = load(path)
    # the heading is defined by hips + shoulders together: their left vector is along +y
    left = (
        m.joint("left_hip") - m.joint("right_hip") + m.joint("left_shoulder") - m.joint("right_shoulder")
    )[0]
    assert left[1] > 0.3 and abs(left[0]) < 1e-9
    assert m.joint("head")[0, 2] > m.joint("left_hip")[0, 2] > m.joint("left_foot")[0, 2]
    # a rigid motion of the truth: pairwise distances are preserved
    exp = _expected_openni(rig)
    for a, b in (("left_hand", "right_foot"), ("head", "left_knee"), ("neck", "right_elbow")):
        d_true = np.linalg.norm(exp[a] - exp[b], axis=1)
        d_got = np.linalg.norm(m.joint(a) - m.joint(b), axis=1)
        np.testing.assert_allclose(d_got, d_true, atol=1e-6)


def test_joint_map_overrides(tmp_path: Path) -> None:
    rig = make_rig("suffix-m-zup", n_frames=5)
    path = tmp_path / "rig.bvh"
    path.write_text(rig.text)
    m = load_bvh(path, face_forward_x=False, joint_map={"left_elbow": "Hand_L"})
    np.testing.assert_allclose(m.joint("left_elbow"), rig.expected_world["l_wrist"], atol=1e-6)
    with pytest.raises(UnknownNameError):
        load_bvh(path, joint_map={"left_elbow": "NoSuchJoint"})
    with pytest.raises(UnknownNameError):
        load_bvh(path, joint_map={"left_pinky": "Hand_L"})


@pytest.mark.parametrize(
    ("name", "side"),
    [
        ("LeftArm", "left"),
        ("mixamorig:RightForeArm", "right"),
        ("UpperArm_L", "left"),
        ("lowerarm_r", "right"),
        ("l_shoulder", "left"),
        ("LHipJoint", "left"),
        ("RThumb", "right"),
        ("Hand.R", "right"),
        ("Bip01 L Thigh", "left"),
        ("Bip01 R Forearm", "right"),
        ("Hip_l_joint", "left"),
        ("Spine1", None),
        ("LowerBack", None),
        ("Root", None),
    ],
)
def test_name_side(name: str, side: str | None) -> None:
    assert name_side(name) == side


def _write(tmp_path: Path, text: str, name: str = "x.bvh") -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


# --- Bad files ------------------------------------------------------------------------------------


def _small_text() -> str:
    return make_rig("mixamo-cm-yup", n_frames=4).text


def test_truncated_file_names_file_and_frames(tmp_path: Path) -> None:
    text = _small_text()
    lines = text.splitlines()
    p = _write(tmp_path, "\n".join(lines[:-2]) + "\n", "trunc.bvh")
    with pytest.raises(FileFormatError, match=r"trunc\.bvh.*expected 4 frames.*found 2"):
        load(p)


def test_bad_number_names_line(tmp_path: Path) -> None:
    lines = _small_text().splitlines()
    k = len(lines) - 2
    toks = lines[k].split()
    toks[3] = "abc"
    lines[k] = " ".join(toks)
    p = _write(tmp_path, "\n".join(lines) + "\n", "bad.bvh")
    with pytest.raises(FileFormatError, match=rf"bad\.bvh: line {k + 1}: expected a number, found 'abc'"):
        load(p)


def test_hierarchy_errors(tmp_path: Path) -> None:
    text = _small_text()
    with pytest.raises(FileFormatError, match=r"line 4: expected 'OFFSET', found 'OFFSTE'"):
        load(_write(tmp_path, text.replace("OFFSET", "OFFSTE", 1)))
    with pytest.raises(FileFormatError, match=r"expected 'HIERARCHY'"):
        load(_write(tmp_path, ""))
    with pytest.raises(FileFormatError, match=r"expected 'MOTION'"):
        load(_write(tmp_path, text.split("MOTION")[0]))
    with pytest.raises(FileFormatError, match=r"channel"):
        load(_write(tmp_path, text.replace("Zrotation", "Wrotation", 1)))
    with pytest.raises(FileFormatError, match="humanoid"):
        load(
            _write(
                tmp_path,
                "HIERARCHY\nROOT a\n{\nOFFSET 0 0 0\nCHANNELS 3 Xposition Yposition Zposition\n"
                "End Site\n{\nOFFSET 0 1 0\n}\n}\nMOTION\nFrames: 1\nFrame Time: 0.1\n0 0 0\n",
            )
        )
    with pytest.raises(FileFormatError, match=r"nan|finite"):
        lines = text.splitlines()
        toks = lines[-1].split()
        toks[0] = "nan"
        lines[-1] = " ".join(toks)
        load(_write(tmp_path, "\n".join(lines)))


_FUZZ_BASE = make_rig("prefix-mm-yup", n_frames=3).text


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    st.lists(
        st.tuples(
            st.sampled_from(["delete", "insert", "replace", "truncate", "dup"]),
            st.floats(0, 1),
            st.integers(1, 40),
            st.text(alphabet="{} \n\t0123456789.-eE+naifJOINTEndSiteCHANLSXYZrotaipsfMOTION:", max_size=12),
        ),
        min_size=1,
        max_size=3,
    )
)
def test_fuzz_loads_or_raises_file_format_error(
    tmp_path: Path, edits: list[tuple[str, float, int, str]]
) -> None:
    text = _FUZZ_BASE
    for kind, where, length, chunk in edits:
        i = int(where * len(text))
        if kind == "delete":
            text = text[:i] + text[i + length :]
        elif kind == "insert":
            text = text[:i] + chunk + text[i:]
        elif kind == "replace":
            text = text[:i] + chunk + text[i + len(chunk) :]
        elif kind == "truncate":
            text = text[:i]
        else:
            text = text[:i] + text[i : i + length] + text[i:]
    _assert_loads_or_names_the_file(tmp_path / "fuzz.bvh", text)


def _assert_loads_or_names_the_file(p: Path, text: str) -> None:
    """``text`` as a BVH file either loads to a finite Motion with the OpenNI joints or raises a
    FileFormatError that names the file: never another exception, never NaN."""
    p.write_text(text)
    try:
        m = load(p)
    except FileFormatError as exc:
        assert p.name in str(exc)
        return
    assert np.all(np.isfinite(m.positions)) and np.all(np.isfinite(m.times))
    assert set(OPENNI_JOINTS) <= set(m.joint_names)


_NUMBER = re.compile(r"-?\d+\.?\d*(?:e[-+]?\d+)?")


@settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    st.lists(
        st.tuples(
            st.floats(0, 1),
            st.one_of(
                st.sampled_from(["0", "-0", "1e308", "-1e308", "1e-320", "inf", "nan", "1e30", "360000"]),
                st.floats(allow_nan=False, allow_infinity=False).map(repr),
            ),
        ),
        min_size=1,
        max_size=4,
    )
)
def test_fuzz_numbers_load_or_raise(tmp_path: Path, edits: list[tuple[float, str]]) -> None:
    """Any number in the file (offsets, frame count, frame time, channels) replaced by odd values."""
    text = _FUZZ_BASE
    for where, value in edits:
        spans = [m.span() for m in _NUMBER.finditer(text)]
        a, b = spans[int(where * (len(spans) - 1))]
        text = text[:a] + value + text[b:]
    _assert_loads_or_names_the_file(tmp_path / "fuzzn.bvh", text)


# --- Hostile files (issue 14): linear time in the joints, memory a small multiple of the file ------


def _same_name_chain(n_joints: int) -> str:
    """A chain of ``n_joints`` nested joints all called ``a`` (plus an End Site)."""
    joint = "JOINT a\n{\nOFFSET 0 1 0\nCHANNELS 3 Zrotation Xrotation Yrotation\n"
    return (
        "HIERARCHY\nROOT a\n{\nOFFSET 0 0 0\nCHANNELS 6 Xposition Yposition Zposition Zrotation"
        " Xrotation Yrotation\n"
        + joint * (n_joints - 1)
        + "End Site\n{\nOFFSET 0 1 0\n}\n"
        + "}\n" * n_joints
        + "MOTION\nFrames: 1\nFrame Time: 0.01\n"
        + " ".join(["0"] * (3 * n_joints + 3))
        + "\n"
    )


def _same_name_star(n_children: int) -> str:
    """A root with ``n_children`` children all called ``a``, each with an End Site."""
    child = "JOINT a\n{\nOFFSET 1 0 0\nCHANNELS 1 Zrotation\nEnd Site\n{\nOFFSET 0 1 0\n}\n}\n"
    return (
        "HIERARCHY\nROOT a\n{\nOFFSET 0 0 0\nCHANNELS 3 Xposition Yposition Zposition\n"
        + child * n_children
        + "}\nMOTION\nFrames: 2\nFrame Time: 0.01\n"
        + (" ".join(["0"] * (3 + n_children)) + "\n") * 2
    )


@pytest.mark.parametrize("shape", ["chain", "star"])
def test_ten_thousand_joints_of_one_name(tmp_path: Path, shape: str) -> None:
    """Distinct names for 10,000 nodes of one name, with the total name length linear in their
    number (the old renaming appended one "_" per earlier copy: 50 million characters, 55 s);
    the load fails with the hierarchy named, it does not hang."""
    text = _same_name_chain(MAX_JOINTS - 1) if shape == "chain" else _same_name_star((MAX_JOINTS - 1) // 2)
    p = _write(tmp_path, text, f"{shape}.bvh")
    bvh = parse_bvh(p)
    names = [j.name for j in bvh.joints]
    assert len(names) in (MAX_JOINTS, MAX_JOINTS - 1) and len(set(names)) == len(names)
    assert [n for n in names if not n.endswith("_end")][:3] == ["a", "a~2", "a~3"]
    assert sum(len(n) for n in names) < 12 * len(names)
    with pytest.raises(FileFormatError, match=rf"{shape}\.bvh: .*humanoid|{shape}\.bvh: .*(leg|arm|spine)"):
        load(p)
    with pytest.raises(FileFormatError, match=rf"line \d+: expected at most {MAX_JOINTS} joints"):
        parse_bvh(_write(tmp_path, _same_name_chain(MAX_JOINTS + 1), "over.bvh"))


def test_duplicate_names_keep_the_mapping(tmp_path: Path) -> None:
    """Two joints with one name (as in the wild): the second becomes ``Name~2`` and the naming
    rules read through the mark, so the clip maps as before."""
    rig = make_rig("mixamo-cm-yup", n_frames=3)
    clean = load(_write(tmp_path, rig.text, "clean.bvh"))
    spine = "mixamorig:Spine"
    assert f"JOINT {spine}\n" in rig.text and f"JOINT {spine}2\n" in rig.text
    dup = rig.text.replace(f"JOINT {spine}2\n", f"JOINT {spine}\n")
    m = load(_write(tmp_path, dup, "dup.bvh"))
    renamed = {k: [n.replace(f"{spine}~2", f"{spine}2") for n in v] for k, v in m.meta["mapping"].items()}
    assert renamed == clean.meta["mapping"]
    np.testing.assert_allclose(m.positions, clean.positions, atol=1e-12)
    assert name_side("mixamorig:LeftLeg~2") == "left" and name_side("Hand_R~3") == "right"


def test_memory_is_a_small_multiple_of_the_file(tmp_path: Path) -> None:
    """The MOTION section streams into one preallocated array: parsing a 2 MB clip peaks at about
    the size of its (N, C) float64 array; loading it at a few times the file (a genuine 62 MB
    BVH took 907 MB before, 15 times its size)."""
    import tracemalloc

    p = MOCAP / "01_01.bvh"
    size = p.stat().st_size
    tracemalloc.start()
    try:
        bvh = parse_bvh(p)
        parse_peak = tracemalloc.get_traced_memory()[1]
        del bvh
        tracemalloc.reset_peak()
        m = load(p)
        load_peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert len(m) == _frames_count(p)
    assert parse_peak < 1.5 * size, f"parse peak {parse_peak / size:.2f} x the file"
    assert load_peak < 3.0 * size, f"load peak {load_peak / size:.2f} x the file"


def test_frame_count_larger_than_the_file_can_hold(tmp_path: Path) -> None:
    """``Frames: 10**12`` is not allocated: the array is bounded by the bytes left in the file,
    and the count is reported as a truncation."""
    text = _small_text()
    big = re.sub(r"Frames:\s*\d+", "Frames: 1000000000000", text)
    with pytest.raises(FileFormatError, match=r"expected 1000000000000 frames.*found 4"):
        load(_write(tmp_path, big, "huge.bvh"))

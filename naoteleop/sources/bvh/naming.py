"""Which BVH nodes are the OpenNI joints (:func:`map_joints`), by the hierarchy helped by names.

* the spine leaves the root as the child subtree with the most end sites; the legs are the other
  long branches of the root; the arms are the two longest branches at the first spine joint with
  three or more long branches, the head the remaining one most in line with the spine;
* in each limb the knee / elbow is the joint whose name says so (``Leg`` but not ``UpLeg``,
  ``Knee``, ``Shin``, ``Calf``, ``LowerLeg``; ``ForeArm``, ``LowerArm``, ``Elbow``...) or, failing
  that, the middle of the two longest consecutive bones (after a clavicle when the arm has
  three long bones); hip / shoulder and ankle / wrist are the ends of its two bones (twist or roll
  bones are skipped);
* the side comes from the names (``Left``/``Right``, ``L``/``R`` prefixes, ``_l``/``_r``, ``.L``
  suffixes, a lone ``L``/``R`` word as in ``Bip01 L Thigh``...) or, failing that, from the rest
  pose: forward is where the toes point, left = up x forward (and if there are no toes, the BVH
  convention that the character's left is +x);
* ``head`` is the middle of the head joint and its end site (the top of the skull) when there is
  one, ``neck`` the first joint of the head branch, ``torso`` the middle of neck and mid-hip.

Names are read without namespace prefixes (``mixamorig:``, ``Armature|``) and without the
``~N`` mark the parser gives duplicate names. ``joint_map={"left_elbow": "MyElbowL", ...}``
overrides any of these with a named BVH node (or an End Site, named ``"<parent>_end"``).

Cost: linear in the number of nodes (one bottom-up pass for the branch lengths, a few walks
down the longest paths).
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from naoteleop.errors import FileFormatError, UnknownNameError
from naoteleop.skeleton import OPENNI_JOINTS, FloatArray
from naoteleop.sources.bvh.fk import rest_positions
from naoteleop.sources.bvh.parser import DUPLICATE_MARK, BvhData

_DUPLICATE = re.compile(re.escape(DUPLICATE_MARK) + r"\d+$")


_SIDE_WORDS = re.compile(r"(left|right)")


def _base_name(name: str) -> str:
    """Name without namespace prefixes (``mixamorig:``, ``Armature|``) and duplicate mark (``~2``)."""
    return re.split(r"[:|]", _DUPLICATE.sub("", name))[-1]


def name_side(name: str) -> str | None:
    """``"left"``, ``"right"`` or None from a joint name (Left/Right words, L/R prefixes, _l/_r,
    .L/.R or ' L' suffixes)."""
    base = _base_name(name)
    low = base.lower()
    if "left" in low and "right" not in low:
        return "left"
    if "right" in low and "left" not in low:
        return "right"
    if re.match(r"^[Ll](?=[A-Z_.\- ]|$)", base) or re.match(r"^l[_.\- ]", base):
        return "left"
    if re.match(r"^[Rr](?=[A-Z_.\- ]|$)", base) or re.match(r"^r[_.\- ]", base):
        return "right"
    if re.search(r"[_.\- ][Ll]\d*$", base) or re.search(r"[a-z][L]$", base):
        return "left"
    if re.search(r"[_.\- ][Rr]\d*$", base) or re.search(r"[a-z][R]$", base):
        return "right"
    tokens = re.split(r"[ _.\-]+", base.lower())  # 3ds Max Biped: "Bip01 L Thigh", "Hip_l_joint"
    if "l" in tokens and "r" not in tokens:
        return "left"
    if "r" in tokens and "l" not in tokens:
        return "right"
    return None


def _part_name(name: str) -> str:
    """Lower-case name without namespace, side markers and separators (``LeftForeArm`` -> ``forearm``)."""
    base = _base_name(name)
    base = re.sub(r"^(?:[Ll]|[Rr])(?=[A-Z_.\- ])", "", base)
    base = re.sub(r"[_.\- ](?:[LlRr])\d*$", "", base)
    base = re.sub(r"(?<=[a-z])[LR]$", "", base)
    low = _SIDE_WORDS.sub("", base.lower())
    return re.sub(r"[^a-z0-9]", "", low)


def _is_twist(name: str) -> bool:
    low = name.lower()
    return "twist" in low or "roll" in low


def _is_knee(name: str) -> bool:
    part = _part_name(name)
    if any(w in part for w in ("knee", "shin", "calf", "lowerleg", "loleg", "tibia", "crus")):
        return True
    return part.endswith("leg") and not any(w in part for w in ("up", "thigh", "hip"))


def _is_elbow(name: str) -> bool:
    part = _part_name(name)
    return any(w in part for w in ("forearm", "lowerarm", "loarm", "elbow", "radius", "ulna"))


class _Tree:
    def __init__(self, bvh: BvhData) -> None:
        self.bvh = bvh
        self.rest = rest_positions(bvh)
        K = len(bvh.joints)
        self.children = [list(j.children) for j in bvh.joints]
        self.bone = np.array([np.linalg.norm(j.offset) if j.parent >= 0 else 0.0 for j in bvh.joints])
        self.reach = np.zeros(K)  # longest bone-length path from the node's parent to a leaf below
        self.leaves = np.zeros(K, dtype=int)
        for k in range(K - 1, -1, -1):
            kids = self.children[k]
            self.reach[k] = self.bone[k] + (max(self.reach[c] for c in kids) if kids else 0.0)
            self.leaves[k] = sum(self.leaves[c] for c in kids) if kids else 1

    def name(self, k: int) -> str:
        return self.bvh.joints[k].name

    def deepest_path(self, start: int) -> list[int]:
        path = [start]
        while self.children[path[-1]]:
            path.append(max(self.children[path[-1]], key=lambda c: self.reach[c]))
        return path


def _limb_joints(tree: _Tree, path: list[int], middle_test: object) -> tuple[int, int, int] | None:
    """(base, middle, end) node indices of a 2-bone limb along ``path`` (the path from the branch
    point outwards). Bones of zero length and twist bones are skipped."""
    # distinct points: drop zero-length and twist nodes (keep the first node as branch point)
    pts: list[int] = [path[0]]
    for k in path[1:]:
        if tree.bone[k] < 1e-9 * max(1.0, float(tree.reach.max())):
            continue
        if _is_twist(tree.name(k)) and k != path[-1]:
            continue
        pts.append(k)
    if len(pts) < 3:
        return None
    seg = [float(np.linalg.norm(tree.rest[pts[i + 1]] - tree.rest[pts[i]])) for i in range(len(pts) - 1)]
    assert callable(middle_test)
    # By name: the node whose name says knee/elbow; the node on the path with that name may sit at
    # a zero-length offset from the real joint point, so look along the whole path.
    named = [k for k in path[1:] if middle_test(tree.name(k)) and not _is_twist(tree.name(k))]
    if named:
        target = tree.rest[named[0]]
        m = int(np.argmin([np.linalg.norm(tree.rest[k] - target) for k in pts]))
        if 0 < m < len(pts) - 1:
            return pts[m - 1], pts[m], pts[m + 1]
    longest = max(seg)
    long_bones = [i for i, s in enumerate(seg) if s >= 0.5 * longest]
    if len(long_bones) >= 3 and long_bones[0] == 0:
        m = 2  # the first long bone is a clavicle / pelvis bone
    else:
        pairs = [seg[i] + seg[i + 1] for i in range(len(seg) - 1)]
        m = int(np.argmax(pairs)) + 1
    if m + 1 >= len(pts):
        return None
    return pts[m - 1], pts[m], pts[m + 1]


@dataclass(frozen=True)
class JointMapping:
    """Which BVH node(s) each OpenNI joint comes from (a position is the mean of its nodes)."""

    nodes: dict[str, tuple[int, ...]]
    names: dict[str, tuple[str, ...]]
    notes: tuple[str, ...] = ()


def map_joints(bvh: BvhData, joint_map: Mapping[str, str] | None = None) -> JointMapping:
    """Map the BVH hierarchy to the OpenNI joints (see the module docstring); ``joint_map``
    names BVH nodes for any of them. Raises :class:`FileFormatError` if the skeleton is not a
    humanoid and ``joint_map`` does not fill the gaps."""
    explicit: dict[str, tuple[int, ...]] = {}
    for key, value in (joint_map or {}).items():
        if key not in OPENNI_JOINTS:
            raise UnknownNameError("OpenNI joint", key, OPENNI_JOINTS)
        explicit[key] = (bvh.index(value),)
    nodes: dict[str, tuple[int, ...]] = {}
    notes: list[str] = []
    try:
        nodes, notes = _auto_map(bvh)
    except FileFormatError as exc:
        if not all(j in explicit for j in OPENNI_JOINTS if j != "torso"):
            missing = [j for j in OPENNI_JOINTS if j not in explicit and j != "torso"]
            raise FileFormatError(f"{exc}; pass joint_map= for {', '.join(missing)}") from None
        notes.append(f"automatic mapping failed ({exc}); using joint_map")
    nodes.update(explicit)
    if "torso" not in nodes:
        nodes["torso"] = ()  # computed from neck and hips
    names = {k: tuple(bvh.joints[i].name for i in v) for k, v in nodes.items()}
    return JointMapping(nodes, names, tuple(notes))


def _auto_map(bvh: BvhData) -> tuple[dict[str, tuple[int, ...]], list[str]]:
    tree = _Tree(bvh)
    path = bvh.path
    notes: list[str] = []
    # The pelvis: descend from the root while there is a single child.
    root = 0
    while len(tree.children[root]) == 1:
        root = tree.children[root][0]
    kids = tree.children[root]
    if len(kids) < 3:
        raise FileFormatError(f"{path}: not a humanoid hierarchy: no joint with a spine and two legs")
    spine = max(kids, key=lambda c: (tree.leaves[c], tree.reach[c]))
    legs = sorted((c for c in kids if c != spine), key=lambda c: -tree.reach[c])[:2]
    leg_len = []
    leg_joints = []
    for c in legs:
        limb = _limb_joints(tree, [root, *tree.deepest_path(c)], _is_knee)
        if limb is None:
            raise FileFormatError(f"{path}: leg from {tree.name(c)!r} has no hip-knee-ankle chain")
        leg_joints.append(limb)
        leg_len.append(
            float(np.linalg.norm(tree.rest[limb[1]] - tree.rest[limb[0]]))
            + float(np.linalg.norm(tree.rest[limb[2]] - tree.rest[limb[1]]))
        )
    leg = float(np.mean(leg_len))
    if leg <= 0:
        raise FileFormatError(f"{path}: legs of zero length")
    # Walk up the spine to the arm branch point.
    node = spine
    arms: list[int] = []
    head_branch: int | None = None
    spine_nodes = [root]
    while True:
        spine_nodes.append(node)
        majors = [c for c in tree.children[node] if tree.reach[c] > 0.2 * leg]
        if len(majors) >= 3:
            by_reach = sorted(majors, key=lambda c: -tree.reach[c])
            arms = by_reach[:2]
            rest = by_reach[2:]
            up = tree.rest[node] - tree.rest[root]
            up = up / (np.linalg.norm(up) + 1e-12)

            tips = [tree.rest[tree.deepest_path(c)[-1]] - tree.rest[node] for c in rest]
            align = [float(up @ tip / (np.linalg.norm(tip) + 1e-12)) for tip in tips]
            head_branch = rest[int(np.argmax(align))]
            break
        if len(majors) == 2 and not arms:
            # an asymmetric rig: one arm here, the spine goes on in the branch with more leaves
            cont = max(majors, key=lambda c: tree.leaves[c])
            other = min(majors, key=lambda c: tree.leaves[c])
            if tree.leaves[other] == tree.leaves[cont]:
                raise FileFormatError(f"{path}: cannot tell the spine from an arm at {tree.name(node)!r}")
            arms.append(other)
            node = cont
            continue
        if len(majors) == 2 and len(arms) == 1:
            by_reach = sorted(majors, key=lambda c: -tree.reach[c])
            arms.append(by_reach[0])
            head_branch = by_reach[1]
            break
        if not majors:
            raise FileFormatError(f"{path}: spine ends at {tree.name(node)!r} without arms and head")
        node = majors[0]
    arm_joints = []
    for c in arms:
        parent = bvh.joints[c].parent
        limb = _limb_joints(tree, [parent, *tree.deepest_path(c)], _is_elbow)
        if limb is None:
            raise FileFormatError(f"{path}: arm from {tree.name(c)!r} has no shoulder-elbow-wrist chain")
        arm_joints.append(limb)
    # Head and neck.
    assert head_branch is not None
    head_path = tree.deepest_path(head_branch)
    neck_candidates = [k for k in head_path if "neck" in tree.name(k).lower()]
    neck = neck_candidates[0] if neck_candidates else head_path[0]
    if bvh.joints[head_path[-1]].end_site and len(head_path) >= 2:
        head: tuple[int, ...] = (head_path[-2], head_path[-1])
    else:
        head = (head_path[-1],)
    # Sides.
    leg_sides = _sides(tree, [limb[0] for limb in leg_joints])
    arm_sides = _sides(tree, [limb[0] for limb in arm_joints])
    if leg_sides is None or arm_sides is None:
        left_dir = _rest_left(tree, leg_joints, root, spine_nodes[-1])
        notes.append("sides from the rest pose (names did not tell)")
        if leg_sides is None:
            leg_sides = _geom_sides(tree, [limb[0] for limb in leg_joints], left_dir)
        if arm_sides is None:
            arm_sides = _geom_sides(tree, [limb[0] for limb in arm_joints], left_dir)
    nodes: dict[str, tuple[int, ...]] = {"head": head, "neck": (neck,)}
    for side, limb in zip(leg_sides, leg_joints, strict=True):
        nodes[f"{side}_hip"], nodes[f"{side}_knee"], nodes[f"{side}_foot"] = ((k,) for k in limb)
    for side, limb in zip(arm_sides, arm_joints, strict=True):
        nodes[f"{side}_shoulder"], nodes[f"{side}_elbow"], nodes[f"{side}_hand"] = ((k,) for k in limb)
    return nodes, notes


def _sides(tree: _Tree, bases: list[int]) -> tuple[str, str] | None:
    """Sides of two limbs from the names along their paths from the root, or None."""
    votes = []
    for base in bases:
        score = 0
        k = base
        # the limb's own nodes: walk down the deepest path and up to the branch
        for node in tree.deepest_path(base):
            s = name_side(tree.name(node))
            score += 1 if s == "left" else -1 if s == "right" else 0
        while (
            k >= 0 and tree.bvh.joints[k].parent >= 0 and len(tree.children[tree.bvh.joints[k].parent]) == 1
        ):
            k = tree.bvh.joints[k].parent
            s = name_side(tree.name(k))
            score += 1 if s == "left" else -1 if s == "right" else 0
        votes.append(score)
    if votes[0] > 0 > votes[1]:
        return ("left", "right")
    if votes[0] < 0 < votes[1]:
        return ("right", "left")
    return None


def _rest_left(tree: _Tree, leg_joints: list[tuple[int, int, int]], root: int, chest: int) -> FloatArray:
    up = tree.rest[chest] - tree.rest[root]
    up /= np.linalg.norm(up) + 1e-12
    fwd = np.zeros(3)
    for limb in leg_joints:
        ankle = limb[2]
        below = tree.deepest_path(ankle)
        if len(below) > 1:
            v = tree.rest[below[-1]] - tree.rest[ankle]
            fwd += v - (v @ up) * up
    if np.linalg.norm(fwd) > 1e-9:
        fwd /= np.linalg.norm(fwd)
        return np.asarray(np.cross(up, fwd), dtype=float)
    return np.array([1.0, 0.0, 0.0])  # BVH convention: the character's left is +x


def _geom_sides(tree: _Tree, bases: list[int], left_dir: FloatArray) -> tuple[str, str]:
    a, b = (float(tree.rest[k] @ left_dir) for k in bases)
    return ("left", "right") if a >= b else ("right", "left")

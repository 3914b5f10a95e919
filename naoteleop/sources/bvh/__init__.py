"""BVH motion capture files from any common rig -> :class:`~naoteleop.skeleton.Motion`.

One job per module:

* :mod:`~naoteleop.sources.bvh.parser`: :func:`parse_bvh` reads the file into :class:`BvhData`
  in one streaming pass (linear time; memory about the size of the motion array);
* :mod:`~naoteleop.sources.bvh.fk`: :func:`forward_kinematics` / :func:`node_positions`, numpy,
  vectorised over frames;
* :mod:`~naoteleop.sources.bvh.naming`: :func:`map_joints` finds the OpenNI joints by the
  hierarchy helped by names (:func:`name_side`);
* :mod:`~naoteleop.sources.bvh.load`: :func:`load_bvh` puts them together with units and axes.

Each module's docstring gives its conventions.
"""

from __future__ import annotations

from naoteleop.sources.bvh.fk import forward_kinematics, node_positions, rest_positions
from naoteleop.sources.bvh.load import UNITS, infer_scale, load_bvh
from naoteleop.sources.bvh.naming import JointMapping, map_joints, name_side
from naoteleop.sources.bvh.parser import (
    DUPLICATE_MARK,
    MAX_JOINTS,
    MAX_VALUE,
    BvhData,
    BvhJoint,
    parse_bvh,
    parse_bvh_text,
)

__all__ = [
    "DUPLICATE_MARK",
    "MAX_JOINTS",
    "MAX_VALUE",
    "UNITS",
    "BvhData",
    "BvhJoint",
    "JointMapping",
    "forward_kinematics",
    "infer_scale",
    "load_bvh",
    "map_joints",
    "name_side",
    "node_positions",
    "parse_bvh",
    "parse_bvh_text",
    "rest_positions",
]

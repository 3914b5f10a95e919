"""Static balance of the NAO: support polygon, CoM margin, support state machine, CoM shifting.

* :mod:`naoteleop.balance.stability`: the ground frame, support polygon, CoM projection and margin
  of a posture (seed sections 2.5 and 3.4.6);
* :mod:`naoteleop.balance.support`: the support state machine (seed figure 3.10), a pure
  :func:`~naoteleop.balance.support.next_phase`;
* :mod:`naoteleop.balance.balancer`: :class:`Balancer`, the tick that shifts the CoM over the
  support foot, moves the swing foot and corrects the torso's tilt.

The names below are the package's public interface (``from naoteleop import balance;
balance.Balancer(...)``). Plane geometry lives in :mod:`naoteleop.geometry`, tilt rotations in
:mod:`naoteleop.rotations`; both are re-exported here under their old names.
"""

from naoteleop.balance.balancer import METHODS, BalanceOutput, Balancer
from naoteleop.balance.stability import (
    LEG_OF_SIDE,
    OTHER_SIDE,
    FootGeometry,
    Stability,
    check_support,
    contact_points_in_torso,
    ground_rotation,
    leg_q,
    sole_clearances,
    sole_poses,
    stability,
)
from naoteleop.balance.support import PHASES, Phase, SupportState, next_phase
from naoteleop.geometry import convex_hull, polygon_centroid, signed_margin
from naoteleop.nao import SUPPORTS, Support
from naoteleop.rotations import rotation_from_tilt, tilt_from_rotation

__all__ = [
    "LEG_OF_SIDE",
    "METHODS",
    "OTHER_SIDE",
    "PHASES",
    "SUPPORTS",
    "BalanceOutput",
    "Balancer",
    "FootGeometry",
    "Phase",
    "Stability",
    "Support",
    "SupportState",
    "check_support",
    "contact_points_in_torso",
    "convex_hull",
    "ground_rotation",
    "leg_q",
    "next_phase",
    "polygon_centroid",
    "rotation_from_tilt",
    "signed_margin",
    "sole_clearances",
    "sole_poses",
    "stability",
    "tilt_from_rotation",
]

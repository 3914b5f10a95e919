"""The balancer's support state machine (seed figure 3.10) as a pure function.

``support`` is one of :data:`naoteleop.nao.SUPPORTS` (``"left"`` = standing on the left foot,
the right foot lifted) and ``phase`` one of :data:`PHASES`:

* ``"stand"`` (support ``"double"``): CoM held over the centre of the two-feet polygon;
* ``"shift"`` (support ``"double"``): a single support was requested; the CoM moves over the
  centre of the future support foot. Only when its margin to that foot's polygon is at least
  ``min_margin_m`` and it is within ``shift_tolerance_m`` of the foot's centre does the support
  switch and the swing foot lift;
* ``"single"`` (support ``"left"``/``"right"``): the swing sole follows its requested offset,
  the CoM is kept over the support foot;
* ``"land"`` (support ``"left"``/``"right"``): a different support was requested; the swing sole
  is brought back to its nominal place on the floor (horizontally first, then down);
* ``"recenter"`` (support ``"double"``): both feet down; the CoM returns to the middle.

A switch from one foot to the other is never direct: ``"left"`` with a request ``"right"`` lands,
recentres through ``"double"`` and then shifts to the right foot.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

from naoteleop import geometry
from naoteleop.balance.stability import FootGeometry
from naoteleop.nao import Side, Support

Phase = Literal["stand", "shift", "single", "land", "recenter"]
PHASES: tuple[Phase, ...] = ("stand", "shift", "single", "land", "recenter")

LANDED_M = 1e-4
"""The swing sole counts as back on its nominal place when its offset is below this [m]."""


@dataclass(frozen=True)
class SupportState:
    """Where the state machine is.

    Attributes:
        support: the feet that carry the robot now.
        phase: one of :data:`PHASES`.
        target_side: the foot the CoM is being shifted over (phase ``"shift"``), else ``None``.
    """

    support: Support = "double"
    phase: Phase = "stand"
    target_side: Side | None = None


def next_phase(
    state: SupportState,
    request: Support,
    geo: FootGeometry,
    swing_offset_m: float,
    *,
    min_margin_m: float,
    shift_tolerance_m: float,
    capture_margin_m: float | None = None,
    min_capture_margin_m: float = 0.0,
    swing_down: bool = True,
) -> SupportState:
    """The state after one tick.

    Args:
        state: the state before the tick.
        request: the requested support.
        geo: this tick's measured geometry (CoM relative to each sole, the feet's polygons).
        swing_offset_m: length of the swing sole's offset from its nominal place [m].
        min_margin_m: CoM margin to the future support foot required before the switch [m].
        shift_tolerance_m: distance of the CoM to that foot's centre required as well [m].
        capture_margin_m: the capture point's margin to the future support foot [m], or
            ``None`` (the static test). Given, the switch needs it to be at least
            ``min_capture_margin_m`` (and the CoM margin ``min_margin_m``) instead of the CoM
            being near the foot's centre: the CoM may still be moving, toward the centre.
        swing_down: the swing sole is measured on the floor (a landing ends only then, not
            when its command is back in place: a robot rolled onto one sole's edge still
            holds the other foot in the air).
    """
    phase = state.phase
    if phase in ("stand", "recenter"):
        if request == "left" or request == "right":
            return SupportState(state.support, "shift", request)
        if phase == "recenter":
            tx, ty = geometry.centroid(geo.double_polygon("left"))
            cx, cy = geo.com_rel["left"]
            dx, dy = tx - cx, ty - cy
            if math.sqrt(dx * dx + dy * dy) <= shift_tolerance_m:
                return SupportState(state.support, "stand", state.target_side)
        return state
    if phase == "shift":
        foot = state.target_side
        if foot is None or request != foot:
            if request == "left" or request == "right":  # the other foot: shift toward it instead
                return SupportState(state.support, "shift", request)
            return SupportState(state.support, "recenter", None)
        polygon = geo.foot_polygon(foot)
        cx, cy = geo.com_rel[foot]
        px, py = geometry.centroid(polygon)
        dx, dy = px - cx, py - cy
        if capture_margin_m is None:
            near = math.sqrt(dx * dx + dy * dy) <= shift_tolerance_m
        else:
            near = capture_margin_m >= min_capture_margin_m
        if geometry.margin(cx, cy, polygon) >= min_margin_m and near:
            return SupportState(foot, "single", foot)
        return state
    if phase == "single":
        return SupportState(state.support, "land", state.target_side) if request != state.support else state
    # land
    if request == state.support:
        return SupportState(state.support, "single", state.target_side)
    if swing_offset_m < LANDED_M and swing_down:
        return SupportState("double", "recenter", None)
    return state

"""Lift latency: how long after the person lifts a foot the robot's swing sole leaves the floor.

:class:`LiftMeter` watches a run tick by tick. A *one-leg period* is a stretch of the retargeted
support request (``TargetFrame.support``) on one foot; periods shorter than ``min_period_s``
are not counted (a glitch, a foot brushing the floor). The person's lift is the first time,
from ``lead_s`` before the period starts, at which the person's swing ankle is ``person_rise``
leg lengths above the support ankle (world z of the skeleton's feet over the person's leg
length, :attr:`LiftMeter.person_dz`); the robot's lift
is the first tick from then until ``late_s`` after the period ends at which its swing sole is
``robot_rise_m`` above the floor (FK of the measured joints, the support sole flat; the same
measure as ``bench/real_motion.py``). ``lift_latency_s`` is the difference per period (``None``:
no lift, counted in ``refused_lifts`` together with the balancer's own refusals).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

from naoteleop.balance.stability import OTHER_SIDE


@dataclass
class _Period:
    side: str  # the support foot
    start: float
    end: float
    person_lift: float | None = None
    robot_lift: float | None = None


@dataclass
class LiftMeter:
    """See the module docstring. ``person_dz``: the person's (left - right, right - left) ankle
    heights over their leg length, the latest measured."""

    person_dz: tuple[float, float] = (0.0, 0.0)
    min_period_s: float = 0.3
    lead_s: float = 0.3
    late_s: float = 0.5
    person_rise: float = 0.05
    robot_rise_m: float = 0.01
    periods: list[_Period] = field(default_factory=list)
    _history: list[tuple[float, float, float]] = field(default_factory=list)  # (t, left dz, right dz)

    def add(
        self,
        t: float,
        request: str,
        person_dz: tuple[float, float],
        clearance: Callable[[str], dict[str, float]],
    ) -> None:
        """One tick at run time ``t`` [s]: the support request, the person's (left - right,
        right - left) ankle heights [leg lengths] and ``clearance(support)``, the robot's
        sole clearances {"left", "right": [m]} with that sole flat (called only when needed)."""
        self._history.append((t, person_dz[0], person_dz[1]))
        self._history = [h for h in self._history if h[0] >= t - self.lead_s]
        current = self.periods[-1] if self.periods else None
        if request in ("left", "right"):
            if current is None or current.side != request or current.end < t - 1.5e-2:
                current = _Period(request, t, t)
                self.periods.append(current)
                for ht, left_dz, right_dz in self._history:  # the person may have lifted already
                    if self._person_up(request, left_dz, right_dz):
                        current.person_lift = ht
                        break
            current.end = t
        for period in self.periods[-2:]:
            if (
                period.person_lift is None
                and period.end >= t - 1e-9
                and self._person_up(period.side, *person_dz)
            ):
                period.person_lift = t
            if (
                period.person_lift is not None
                and period.robot_lift is None
                and t <= period.end + self.late_s
                and clearance(period.side)[OTHER_SIDE[period.side]] > self.robot_rise_m
            ):
                period.robot_lift = t

    def _person_up(self, side: str, left_dz: float, right_dz: float) -> bool:
        swing_dz = right_dz if side == "left" else left_dz
        return swing_dz > self.person_rise

    def counted(self) -> list[_Period]:
        """The one-leg periods long enough to count."""
        return [p for p in self.periods if p.end - p.start >= self.min_period_s - 1e-9]

    def latencies(self) -> list[float | None]:
        """``lift_latency_s`` per counted period [s] (``None``: the robot did not lift)."""
        out: list[float | None] = []
        for p in self.counted():
            if p.robot_lift is None:
                out.append(None)
            else:
                start = p.person_lift if p.person_lift is not None else p.start
                out.append(max(p.robot_lift - start, 0.0))
        return out

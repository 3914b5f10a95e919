"""The dynamic side of the balance: a planned CoM shift and the capture point.

The seed's balance is static: it moves the CoM over the support foot slowly enough that the
ground projection of the CoM tells whether the robot stands. At a person's tempo (a one-leg
stand of 0.8 s) that is too slow, and arms swung at human speed rock the robot over its toes
while the static CoM margin is still positive. Two pieces on floats (the balancer's tick):

* :class:`ShiftPlan`: a trajectory of the CoM (ground plane, relative to a sole) from where it
  is to over the future support foot: accelerate, then decelerate to rest. A CoM acceleration
  ``a`` needs the ZMP ``a h / g`` behind the CoM (h = 0.27 m). Toward a foot, the acceleration
  can push off the other foot (the ZMP up to ~80 mm away: ~2.9 m/s^2), but the deceleration
  must come from the future support sole alone, whose outer edge is ~25 mm beyond its centre
  (at most ~0.9 m/s^2). So the plan accelerates hard and decelerates gently (2.0 and 0.7 m/s^2
  by default: 54 mm in 0.46 s, the CoM 80 % of the way after 0.28 s); a recentring the other
  way round. (A symmetric minimum-jerk shift of 0.4 s decelerates at 2 m/s^2: in MuJoCo the
  CoM overshot the support sole's outer edge and the NAO rolled over it.)
* :class:`CapturePoint`: the linear inverted pendulum's instantaneous capture point
  ``xi = c + v / omega`` (``omega = sqrt(g / h)``, Pratt et al. 2006) from the measured CoM and
  its low-pass filtered velocity. While ``xi`` lies inside the support polygon the robot can
  stop without a step; the balancer lifts a foot only with ``xi`` (and the CoM) inside the
  future support sole with a margin, lands it again when ``xi`` leaves that sole, and the
  controller slows the arms while ``xi`` is near the polygon's edge.
"""

from __future__ import annotations

import math

from naoteleop.geometry import Point

GRAVITY_MPS2 = 9.81


class ShiftPlan:
    """A CoM trajectory in the ground plane along the straight line from ``start`` to ``goal``:
    constant acceleration ``accel`` up to a peak speed (at most ``max_speed`` [m/s], then held),
    then constant deceleration ``decel`` to rest at the goal (the fastest such motion; see the
    module docstring for why the two differ).

    Args:
        start, goal: (x, y) [m], relative to one sole (ground axes).
        t0: the plan's start time [s].
        accel, decel: [m/s^2] (> 0).
    """

    __slots__ = (
        "accel",
        "decel",
        "direction",
        "distance",
        "goal",
        "peak",
        "start",
        "t0",
        "t_accel",
        "t_cruise",
        "t_decel",
    )

    def __init__(
        self, start: Point, goal: Point, t0: float, accel: float, decel: float, max_speed: float = 0.2
    ) -> None:
        self.start, self.goal, self.t0 = start, goal, t0
        self.accel, self.decel = max(accel, 1e-6), max(decel, 1e-6)
        dx, dy = goal[0] - start[0], goal[1] - start[1]
        self.distance = math.sqrt(dx * dx + dy * dy)
        self.direction = (dx / self.distance, dy / self.distance) if self.distance > 1e-12 else (0.0, 0.0)
        # d = v^2 / (2 accel) + v^2 / (2 decel)
        self.peak = min(math.sqrt(2.0 * self.distance / (1.0 / self.accel + 1.0 / self.decel)), max_speed)
        self.t_accel, self.t_decel = self.peak / self.accel, self.peak / self.decel
        cruise = self.distance - 0.5 * self.peak * (self.t_accel + self.t_decel)
        self.t_cruise = max(cruise, 0.0) / self.peak if self.peak > 0.0 else 0.0

    @property
    def duration(self) -> float:
        """The plan's length [s]."""
        return self.t_accel + self.t_cruise + self.t_decel

    def at(self, t: float) -> tuple[float, float, float, float]:
        """(x, y [m], vx, vy [m/s]) of the plan at time ``t`` [s] (held at the ends)."""
        tau = t - self.t0
        if tau <= 0.0:
            s = v = 0.0
        elif tau < self.t_accel:
            s, v = 0.5 * self.accel * tau * tau, self.accel * tau
        elif tau < self.t_accel + self.t_cruise:
            s, v = 0.5 * self.peak * self.t_accel + self.peak * (tau - self.t_accel), self.peak
        elif tau < self.duration:
            late = tau - self.t_accel - self.t_cruise
            s0 = 0.5 * self.peak * self.t_accel + self.peak * self.t_cruise
            s = s0 + self.peak * late - 0.5 * self.decel * late * late
            v = self.peak - self.decel * late
        else:
            s, v = self.distance, 0.0
        ux, uy = self.direction
        return self.start[0] + s * ux, self.start[1] + s * uy, v * ux, v * uy

    def done(self, t: float) -> bool:
        """The plan has reached its goal at time ``t``."""
        return t - self.t0 >= self.duration


class CapturePoint:
    """The CoM's velocity (low-pass filtered finite differences) and capture point, per sole.

    The CoM is given relative to each sole in ground axes; a sole that stands still on the floor
    gives the CoM's velocity in the world. Each sole keeps its own estimate (the frame sole
    changes when the support does).

    Args:
        dt: tick period [s]; filter_s: time constant of the velocity's low-pass filter [s].
        height_m: CoM height above the soles for ``omega`` [m] (NAO's StandInit: 0.27 m).
    """

    def __init__(self, dt: float, filter_s: float = 0.03, height_m: float = 0.27) -> None:
        self.dt = dt
        self.alpha = dt / (dt + filter_s)
        self.omega = math.sqrt(GRAVITY_MPS2 / height_m)  # [1/s]
        self._last: dict[str, Point] = {}
        self._velocity: dict[str, Point] = {}

    def reset(self) -> None:
        """Forget the history (the next velocity is 0)."""
        self._last.clear()
        self._velocity.clear()

    def update(self, com_rel: dict[str, Point]) -> None:
        """Take this tick's CoM relative to each sole {side: (x, y) [m]}."""
        a = self.alpha
        for side, (x, y) in com_rel.items():
            last = self._last.get(side)
            vx, vy = self._velocity.get(side, (0.0, 0.0))
            if last is not None:
                rx, ry = (x - last[0]) / self.dt, (y - last[1]) / self.dt
                vx, vy = vx + a * (rx - vx), vy + a * (ry - vy)
            self._last[side] = (x, y)
            self._velocity[side] = (vx, vy)

    def velocity(self, side: str) -> Point:
        """The CoM's filtered velocity relative to sole ``side`` (ground axes) [m/s]."""
        return self._velocity.get(side, (0.0, 0.0))

    def point(self, side: str) -> Point:
        """The capture point ``c + v / omega`` relative to sole ``side`` (ground axes) [m]."""
        x, y = self._last.get(side, (0.0, 0.0))
        vx, vy = self.velocity(side)
        return x + vx / self.omega, y + vy / self.omega

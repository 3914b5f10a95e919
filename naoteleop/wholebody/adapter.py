"""The whole-body QP behind the balance's tick API, for the scripted balance experiments."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from naoteleop import nao
from naoteleop.wholebody.body import JOINT_NAMES
from naoteleop.wholebody.config import WholeBodyConfig
from naoteleop.wholebody.solver import WholeBody


class WholeBodyBalancer:
    """:class:`WholeBody` behind :class:`naoteleop.balance.Balancer`'s tick API (``reset``,
    ``update`` -> :class:`~naoteleop.balance.BalanceOutput`), for the scripted balance experiments:
    no hand targets, the arms held by the posture regulariser, the legs' 12 angles returned.

    The QP runs on its own last command (the soles assumed flat), not on the measured angles; the
    measured torso inclination is not used.
    """

    def __init__(self, dt: float = 0.01, *, gain: float | None = None, swing_speed_mps: float = 0.08) -> None:
        self.config = WholeBodyConfig(dt=dt, swing_speed_mps=swing_speed_mps)
        self.gain = self.config.hand_gain if gain is None else float(gain)
        self.damping = self.config.damping
        self._solver: WholeBody | None = None
        self._leg_names = nao.joint_names("LLeg") + nao.joint_names("RLeg")
        self._leg_index = np.array([JOINT_NAMES.index(n) for n in self._leg_names])

    def reset(self, angles: Mapping[str, float]) -> None:
        q = np.array([float(angles.get(n, nao.STAND_INIT[n])) for n in JOINT_NAMES])
        self._solver = WholeBody(q, self.config)
        self.q = self._solver.q.copy()

    @property
    def support(self) -> str:
        return "double" if self._solver is None else self._solver.support

    @property
    def phase(self) -> str:
        return "stand" if self._solver is None else self._solver.phase

    def update(
        self,
        angles: Mapping[str, float],
        requested_support: str,
        swing_foot_offset: ArrayLike | None = None,
        torso_angle_x: float | None = None,
        torso_angle_y: float | None = None,
    ) -> Any:
        from naoteleop.balance import BalanceOutput

        if self._solver is None:
            self.reset(angles)
        assert self._solver is not None
        out = self._solver.step(self.q, None, None, requested_support, swing_foot_offset)
        self.q = out.q
        return BalanceOutput(
            leg_angles=dict(zip(self._leg_names, out.q[self._leg_index].tolist(), strict=True)),
            support=out.support,
            phase=out.phase,
            com_xy=out.com_xy,
            polygon=out.polygon,
            com_margin_m=out.com_margin_m,
            com_target_xy=self._solver._com_goal(),
            swing_offset=self._solver.swing_offset.copy(),
            sole_targets=out.sole_targets,
        )

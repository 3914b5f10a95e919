"""A live 3-D view of a run in the browser, and a player of finished runs (the ``view`` extra).

* ``naoteleop run ... --view [HOST:]PORT`` (also ``replay``, ``demo``, ``experiment``) serves a page
  on http://127.0.0.1:PORT showing the NAO (links from :mod:`naoteleop.kinematics` frames, soles,
  and MuJoCo's geoms on that backend), the person's skeleton in the robot's frame, the four
  targets (and the arms' unprojected ones where they differ), the support polygon, the CoM and
  its ground projection, and a panel with run time, tick time, per-chain error, safety
  interventions and the tracking and support states.
* ``naoteleop view RUN_DIR_OR_BAG`` plays a finished run back with a time slider and play/pause.

Modules: :mod:`~naoteleop.view.scene` (the geometry, numpy only), :mod:`~naoteleop.view.capture`
(snapshots, ``view.npz``, reading runs and bags), :mod:`~naoteleop.view.drawing` (the scene's
viser handles, the panel), :mod:`~naoteleop.view.server` (the live view's process, the player).
This package imports viser only when a server starts: ``pip install naoteleop[view]``.
"""

from __future__ import annotations

from naoteleop.errors import InvalidInputError
from naoteleop.loopback import is_loopback as is_loopback  # re-exported: cli uses view.is_loopback

DEFAULT_HOST = "127.0.0.1"


def parse_address(spec: str) -> tuple[str, int]:
    """``"PORT"`` or ``"HOST:PORT"`` -> (host, port); the host defaults to 127.0.0.1.

    Port 0 asks for any free port. Raises :class:`InvalidInputError` naming the expected form."""
    text = str(spec).strip()
    host, _, port_text = text.rpartition(":")
    host = host.strip("[]") or DEFAULT_HOST
    try:
        port = int(port_text)
    except ValueError:
        raise InvalidInputError(f"--view {spec!r}: expected PORT or HOST:PORT (e.g. 8080)") from None
    if not 0 <= port <= 65535:
        raise InvalidInputError(f"--view {spec!r}: PORT must be in 0..65535")
    return host, port

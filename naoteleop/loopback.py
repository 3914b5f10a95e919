"""Whether an address stays on this machine: the servers the project starts (the virtual NAO, the
browser view) listen on loopback unless the user asks for another address."""

from __future__ import annotations

import ipaddress


def is_loopback(host: str) -> bool:
    """True for ``localhost``, 127.0.0.0/8 and ::1."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False

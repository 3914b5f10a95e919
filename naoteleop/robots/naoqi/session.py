"""A libqi session to NAOqi: importing ``qi`` (lazily), the URL's default ports, NAOqi 2.9's
user/token authenticator, connecting with a bounded wait and the one-line errors that say what to
check. :class:`QiFuture` names the part of ``qi.Future`` the client uses."""

from __future__ import annotations

import time
from typing import Any, Protocol
from urllib.parse import urlsplit

from naoteleop.errors import BackendError, DependencyMissingError, InvalidInputError

DEFAULT_PORT = {"tcp": 9559, "tcps": 9503}
QI_SETTLE_S = 0.1  # [s] libqi's asynchronous teardown after Session.close


class QiFuture(Protocol):
    """What naoteleop calls on a ``qi.Future`` (libqi ships no type stubs)."""

    def isFinished(self) -> bool: ...
    def wait(self, timeout_ms: int) -> Any: ...
    def hasError(self) -> bool: ...
    def error(self) -> str: ...
    def value(self) -> Any: ...
    def addCallback(self, callback: Any) -> Any: ...
    def isCancelable(self) -> bool: ...
    def cancel(self) -> Any: ...


CHECKLIST = (
    "check that the robot is switched on and NAOqi has finished booting (press the chest button: "
    "NAO says its IP address), that this computer is on the robot's network, that the IP and port "
    "are right (tcp://IP:9559; tcps://IP:9503 with user and token on NAOqi 2.9), and pass them with "
    "--url; to try without a robot, run `naoteleop virtual-nao` and use --url tcp://127.0.0.1:9559"
)


def import_qi() -> Any:
    try:
        import qi
        import qi.logging
    except ImportError as exc:  # pragma: no cover - qi is in the dev environment
        raise DependencyMissingError(
            "the NAOqi backend needs libqi's Python package: pip install 'naoteleop[naoqi]'"
        ) from exc
    # libqi warns on every Session that no qi.Application exists; that is expected here
    qi.logging.setFilters("-qi.path.sdklayout")
    return qi


def normalize_url(url: str) -> str:
    """``tcp://HOST[:PORT]`` or ``tcps://HOST[:PORT]`` with NAOqi's default port filled in.

    Raises :class:`InvalidInputError` for anything else (e.g. a bare IP or ``http://``)."""
    parts = urlsplit(url)
    if parts.scheme not in DEFAULT_PORT or not parts.hostname:
        raise InvalidInputError(
            f"NAOqi URL {url!r} is not tcp://HOST:PORT or tcps://HOST:PORT (e.g. tcp://192.168.1.10:9559)"
        )
    try:
        port = parts.port
    except ValueError as exc:
        raise InvalidInputError(f"NAOqi URL {url!r} has a bad port: {exc}") from None
    host = parts.hostname if ":" not in parts.hostname else f"[{parts.hostname}]"
    return f"{parts.scheme}://{host}:{port if port is not None else DEFAULT_PORT[parts.scheme]}"


class _Authenticator:
    """libqi's client authenticator protocol: ``initialAuthData()`` returns user and token."""

    def __init__(self, user: str, token: str) -> None:
        self._data = {"user": user, "token": token}

    def initialAuthData(self) -> dict[str, str]:
        return dict(self._data)

    def _processAuth(self, data: object) -> dict[str, str]:  # a single round is enough for NAOqi 2.9
        return {}


class _AuthenticatorFactory:
    def __init__(self, user: str, token: str) -> None:
        self._user = user
        self._token = token

    def newAuthenticator(self) -> _Authenticator:
        return _Authenticator(self._user, self._token)

    def authVersionMajor(self) -> int:
        return 1

    def authVersionMinor(self) -> int:
        return 0


def first_line(error: object) -> str:
    """The first non-empty line of a libqi error (remote errors carry a Python traceback)."""
    lines = [line.strip() for line in str(error).splitlines() if line.strip()]
    return lines[0] if lines else "unknown error"


def wait(future: QiFuture, timeout_s: float) -> bool:
    """Wait for a qi.Future at most ``timeout_s`` in slices (so that Ctrl-C gets through);
    True when it finished."""
    deadline = time.monotonic() + timeout_s
    while not future.isFinished():
        left = deadline - time.monotonic()
        if left <= 0.0:
            return False
        future.wait(max(1, int(min(left, 0.1) * 1000)))
    return True


def connect(qi: Any, url: str, shown_url: str, user: str | None, token: str | None, timeout_s: float) -> Any:
    """A qi session connected to ``url`` (the robot, or the local TLS relay to it); errors name
    ``shown_url`` (the robot's address)."""
    session = qi.Session()
    if user is not None or token is not None:
        if not hasattr(session, "setClientAuthenticatorFactory"):
            raise BackendError(
                f"cannot log in to NAOqi at {shown_url}: this qi package has no "
                "Session.setClientAuthenticatorFactory (needed for user/token on NAOqi 2.9); "
                "install a newer qi (pip install -U qi)"
            )
        session.setClientAuthenticatorFactory(_AuthenticatorFactory(user or "nao", token or ""))
    future = session.connect(url, _async=True)
    if not wait(future, timeout_s):
        if future.isCancelable():
            future.cancel()
        session.close()
        raise BackendError(f"no answer from NAOqi at {shown_url} within {timeout_s:g} s: {CHECKLIST}")
    if future.hasError():
        error = first_line(future.error())
        session.close()
        hint = ""
        if shown_url.startswith("tcps://") and user is None:
            hint = " (tcps needs user and token)"
        raise BackendError(f"cannot connect to NAOqi at {shown_url}: {error}{hint}; {CHECKLIST}")
    return session

"""Credentials reach only the robot the user trusts: certificate pinning for NAOqi 2.9's ``tcps://``.

A NAOqi 2.9 robot presents a self-signed certificate, so a certificate authority cannot vouch for
it; the robot is recognised by its certificate's SHA-256 fingerprint instead, as SSH recognises a
host by its key (``known_hosts``):

* the first connection shows the fingerprint and stores it only when the user confirms it (an
  interactive terminal) or passes it (``--trust-fingerprint SHA256:..``); otherwise nothing is sent
  and the error says what to check and which option to pass;
* a robot whose certificate changed is refused with one line (nothing is sent);
* the pins live in a text file, one ``HOST:PORT SHA256:XX:XX:..`` per line:
  ``$NAOTELEOP_KNOWN_ROBOTS`` or ``~/.config/naoteleop/known_robots``.

libqi's Python binding offers no hook to check a certificate, so libqi never does the TLS itself:
:class:`PinnedRelay` makes each TLS connection to the robot in Python, checks the certificate
against the pin before a byte of the session goes out, and relays it to a plain socket on
127.0.0.1 that libqi connects to. The token therefore travels only inside a TLS connection to the
pinned robot. (A plain ``tcp://`` URL with a token is refused: :func:`check_credentials_url`.)
"""

from __future__ import annotations

import contextlib
import hashlib
import logging
import os
import socket
import ssl
import threading
from collections.abc import Callable
from pathlib import Path
from urllib.parse import urlsplit

from naoteleop.errors import BackendError, InvalidInputError

log = logging.getLogger(__name__)

KNOWN_ROBOTS_ENV = "NAOTELEOP_KNOWN_ROBOTS"
CONNECT_TIMEOUT_S = 5.0


def known_robots_path() -> Path:
    """The pin file: ``$NAOTELEOP_KNOWN_ROBOTS`` or ``~/.config/naoteleop/known_robots``."""
    env = os.environ.get(KNOWN_ROBOTS_ENV)
    return Path(env) if env else Path.home() / ".config" / "naoteleop" / "known_robots"


def fingerprint(der: bytes) -> str:
    """``SHA256:AB:CD:..`` of a DER certificate (the form ``openssl x509 -fingerprint -sha256`` shows)."""
    digest = hashlib.sha256(der).hexdigest().upper()
    return "SHA256:" + ":".join(digest[i : i + 2] for i in range(0, len(digest), 2))


def normalize_fingerprint(text: str) -> str:
    """A fingerprint as the user may type it (``sha256:abcd..``, with or without colons) in the
    canonical form; raises :class:`InvalidInputError` if it is not 32 hex bytes."""
    body = text.strip()
    if body.upper().startswith("SHA256:") or body.upper().startswith("SHA256="):
        body = body[7:]
    hexdigits = body.replace(":", "").replace(" ", "").upper()
    if len(hexdigits) != 64 or any(c not in "0123456789ABCDEF" for c in hexdigits):
        raise InvalidInputError(
            f"--trust-fingerprint {text!r} is not a SHA-256 fingerprint (SHA256: and 32 hex bytes)"
        )
    return "SHA256:" + ":".join(hexdigits[i : i + 2] for i in range(0, 64, 2))


def check_credentials_url(url: str, user: str | None, token: str | None) -> None:
    """A token or user never goes over plain ``tcp://`` (it would travel in clear text)."""
    if (user is not None or token is not None) and urlsplit(url).scheme != "tcps":
        raise InvalidInputError(
            f"refusing to send --user/--token over {url}: tcp:// is clear text; use tcps://HOST:9503 "
            "(NAOqi 2.9), or drop --user/--token for NAOqi 2.8 and earlier"
        )


class KnownRobots:
    """The pin file: {``HOST:PORT``: fingerprint}."""

    def __init__(self, path: Path | None = None) -> None:
        self.path = known_robots_path() if path is None else Path(path)

    def load(self) -> dict[str, str]:
        pins: dict[str, str] = {}
        if not self.path.exists():
            return pins
        for line in self.path.read_text(encoding="utf-8").splitlines():
            parts = line.split()
            if len(parts) >= 2 and not line.lstrip().startswith("#"):
                pins[parts[0]] = parts[1]
        return pins

    def get(self, address: str) -> str | None:
        return self.load().get(address)

    def store(self, address: str, pin: str) -> None:
        pins = self.load()
        pins[address] = pin
        self.path.parent.mkdir(parents=True, exist_ok=True)
        text = "".join(f"{a} {p}\n" for a, p in sorted(pins.items()))
        self.path.write_text(text, encoding="utf-8")


def _tls_context() -> ssl.SSLContext:
    context = ssl.SSLContext(ssl.PROTOCOL_TLS_CLIENT)
    context.check_hostname = False  # a self-signed robot certificate: the pin is the check
    context.verify_mode = ssl.CERT_NONE
    context.minimum_version = ssl.TLSVersion.TLSv1_2
    return context


def open_pinned(host: str, port: int, pin: str, timeout_s: float = CONNECT_TIMEOUT_S) -> ssl.SSLSocket:
    """A TLS connection to ``host:port`` whose certificate has fingerprint ``pin``; raises
    :class:`BackendError` (the connection closed, nothing sent) for any other certificate."""
    raw = socket.create_connection((host, port), timeout=timeout_s)
    try:
        tls = _tls_context().wrap_socket(raw, server_hostname=host)
    except (OSError, ssl.SSLError) as exc:
        raw.close()
        raise BackendError(f"TLS handshake with {host}:{port} failed: {exc}") from None
    der = tls.getpeercert(binary_form=True)
    seen = fingerprint(der) if der else "none"
    if seen != pin:
        tls.close()
        raise BackendError(
            f"the certificate of tcps://{host}:{port} changed (pinned {pin}, now {seen}): refusing to send "
            f"credentials; if the robot was reinstalled, check the new fingerprint on it and remove its line "
            f"from {known_robots_path()}"
        )
    tls.settimeout(None)
    return tls


def probe(host: str, port: int, timeout_s: float = CONNECT_TIMEOUT_S) -> str:
    """The fingerprint of the certificate ``host:port`` presents (the connection is closed at once)."""
    try:
        raw = socket.create_connection((host, port), timeout=timeout_s)
    except OSError as exc:
        raise BackendError(f"cannot reach tcps://{host}:{port}: {exc}") from None
    try:
        with _tls_context().wrap_socket(raw, server_hostname=host) as tls:
            der = tls.getpeercert(binary_form=True)
    except (OSError, ssl.SSLError) as exc:
        raise BackendError(f"TLS handshake with tcps://{host}:{port} failed: {exc}") from None
    finally:
        raw.close()
    if not der:
        raise BackendError(f"tcps://{host}:{port} presented no certificate")
    return fingerprint(der)


def trusted_pin(
    host: str,
    port: int,
    trust_fingerprint: str | None = None,
    known: KnownRobots | None = None,
    confirm: Callable[[str], bool] | None = None,
) -> str:
    """The fingerprint to require of ``host:port``: the stored pin; else, on first contact, the
    presented one once the user trusts it (``trust_fingerprint`` equal to it, or ``confirm``
    answering True), then stored. Raises :class:`BackendError` (one line) when it is not trusted."""
    known = known or KnownRobots()
    address = f"{host}:{port}"
    stored = known.get(address)
    if stored is not None:
        if trust_fingerprint is not None and normalize_fingerprint(trust_fingerprint) != stored:
            raise BackendError(
                f"--trust-fingerprint differs from the pin stored for {address} in {known.path} "
                f"({stored}): remove that line first if the robot was reinstalled"
            )
        return stored
    presented = probe(host, port)
    if trust_fingerprint is not None:
        wanted = normalize_fingerprint(trust_fingerprint)
        if wanted != presented:
            raise BackendError(
                f"tcps://{address} presents certificate {presented}, not the --trust-fingerprint given "
                f"({wanted}): refusing to send credentials"
            )
    elif confirm is None or not confirm(presented):
        raise BackendError(
            f"tcps://{address} is not a known robot: it presents certificate {presented}; check that "
            f"fingerprint on the robot, then pass --trust-fingerprint {presented} (stored in {known.path})"
        )
    known.store(address, presented)
    log.info("pinned %s: %s (in %s)", address, presented, known.path)
    return presented


def _pump(source: socket.socket, sink: socket.socket) -> None:
    try:
        while True:
            data = source.recv(65536)
            if not data:
                break
            sink.sendall(data)
    except OSError:
        pass
    finally:
        for s in (sink, source):
            with contextlib.suppress(OSError):
                s.shutdown(socket.SHUT_RDWR)


class PinnedRelay:
    """A plain socket on 127.0.0.1 for libqi; each connection to it is relayed through a fresh TLS
    connection to ``host:port`` whose certificate must match ``pin`` (else it is closed unused)."""

    def __init__(self, host: str, port: int, pin: str) -> None:
        self.host, self.port, self.pin = host, port, pin
        self._listener = socket.create_server(("127.0.0.1", 0))
        self._closed = threading.Event()
        self._sockets: list[socket.socket] = []
        self.refused: list[str] = []
        """Why relayed connections were refused (a changed certificate), oldest first."""
        # check now, before libqi sends anything: a changed certificate fails the connection here
        open_pinned(host, port, pin).close()
        self._thread = threading.Thread(target=self._accept, name="naoqi-tls-relay", daemon=True)
        self._thread.start()

    @property
    def url(self) -> str:
        return f"tcp://127.0.0.1:{self._listener.getsockname()[1]}"

    def _accept(self) -> None:
        while not self._closed.is_set():
            try:
                local, _ = self._listener.accept()
            except OSError:
                return
            try:
                remote = open_pinned(self.host, self.port, self.pin)
            except BackendError as exc:
                self.refused.append(str(exc))
                log.error("%s", exc)
                local.close()
                continue
            self._sockets += [local, remote]
            for a, b in ((local, remote), (remote, local)):
                threading.Thread(target=_pump, args=(a, b), daemon=True).start()

    def close(self) -> None:
        self._closed.set()
        with contextlib.suppress(OSError):
            self._listener.close()
        for s in self._sockets:
            with contextlib.suppress(OSError):
                s.close()

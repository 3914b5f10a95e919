"""Credentials reach only a pinned robot (tcps://, NAOqi 2.9): loopback TLS servers of our own
making, with certificates made here by openssl, record every byte a client sends after the TLS
handshake; a wrong or unknown certificate receives no token, the pinned one does; a token never
goes over tcp://."""

from __future__ import annotations

import hashlib
import socket
import ssl
import subprocess
import threading
from collections.abc import Iterator
from pathlib import Path

import pytest

qi = pytest.importorskip("qi")

from naoteleop.errors import BackendError, InvalidInputError  # noqa: E402
from naoteleop.robots.naoqi import NaoqiRobot  # noqa: E402
from naoteleop.robots.naoqi_tls import KnownRobots, fingerprint, normalize_fingerprint  # noqa: E402

TOKEN = "s3cret-token-4711"


def make_certificate(folder: Path, name: str) -> tuple[Path, Path]:
    """A self-signed certificate and its key (as a NAOqi 2.9 robot has), made by openssl."""
    cert, key = folder / f"{name}.pem", folder / f"{name}.key"
    subprocess.run(
        ["openssl", "req", "-x509", "-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1", "-nodes",
         "-keyout", str(key), "-out", str(cert), "-days", "1", "-subj", f"/CN={name}"],
        check=True, capture_output=True,
    )  # fmt: skip
    return cert, key


def openssl_fingerprint(cert: Path) -> str:
    """The fingerprint as openssl prints it (an independent reference for ours)."""
    out = subprocess.run(
        ["openssl", "x509", "-in", str(cert), "-noout", "-fingerprint", "-sha256"],
        check=True, capture_output=True, text=True,
    ).stdout  # fmt: skip
    return "SHA256:" + out.strip().split("=", 1)[1]


class RecordingTlsServer:
    """Accepts TLS connections on 127.0.0.1 and records what each client sends (a robot that is
    not one: it never answers, and hangs up once the token has come, so a qi client gives up as
    soon as its login has been delivered, not after a timeout that a loaded machine might beat)."""

    def __init__(self, cert: Path, key: Path) -> None:
        self.context = ssl.SSLContext(ssl.PROTOCOL_TLS_SERVER)
        self.context.load_cert_chain(str(cert), str(key))
        self.listener = socket.create_server(("127.0.0.1", 0))
        self.port = int(self.listener.getsockname()[1])
        self.received = bytearray()
        self.connections = 0
        self._stop = threading.Event()
        threading.Thread(target=self._serve, daemon=True).start()

    def _serve(self) -> None:
        while not self._stop.is_set():
            try:
                raw, _ = self.listener.accept()
            except OSError:
                return
            self.connections += 1
            threading.Thread(target=self._read, args=(raw,), daemon=True).start()

    def _read(self, raw: socket.socket) -> None:
        try:
            with self.context.wrap_socket(raw, server_side=True) as tls:
                tls.settimeout(10.0)
                mine = bytearray()
                while TOKEN.encode() not in mine and (data := tls.recv(65536)):
                    mine += data
                    self.received += data
        except (OSError, ssl.SSLError):
            pass

    def close(self) -> None:
        self._stop.set()
        self.listener.close()


@pytest.fixture
def certificates(tmp_path: Path) -> dict[str, tuple[Path, Path]]:
    return {name: make_certificate(tmp_path, name) for name in ("robot", "impostor")}


@pytest.fixture
def server(certificates: dict[str, tuple[Path, Path]]) -> Iterator[RecordingTlsServer]:
    s = RecordingTlsServer(*certificates["robot"])
    yield s
    s.close()


def connect(port: int, known: Path, trust: str | None = None) -> None:
    robot = NaoqiRobot(
        url=f"tcps://127.0.0.1:{port}", user="nao", token=TOKEN, trust_fingerprint=trust,
        known_robots=known, connect_timeout_s=30.0,  # the server hangs up at once after the login
    )  # fmt: skip
    robot.close()  # pragma: no cover - the recording server never lets it get this far


def test_fingerprint_matches_openssl(certificates: dict[str, tuple[Path, Path]]) -> None:
    cert = certificates["robot"][0]
    der = ssl.PEM_cert_to_DER_cert(cert.read_text())
    assert fingerprint(der) == openssl_fingerprint(cert)
    assert fingerprint(der) == "SHA256:" + ":".join(
        hashlib.sha256(der).hexdigest().upper()[i : i + 2] for i in range(0, 64, 2)
    )
    plain = hashlib.sha256(der).hexdigest()
    assert normalize_fingerprint(plain) == normalize_fingerprint("sha256:" + plain) == fingerprint(der)
    with pytest.raises(InvalidInputError, match="SHA-256"):
        normalize_fingerprint("SHA256:12:34")


def test_unknown_robot_gets_nothing_until_trusted(server: RecordingTlsServer, tmp_path: Path) -> None:
    known = tmp_path / "known_robots"
    with pytest.raises(BackendError, match="not a known robot") as info:
        connect(server.port, known)
    presented = openssl_fingerprint(tmp_path / "robot.pem")
    assert presented in str(info.value) and "--trust-fingerprint" in str(info.value)
    assert "\n" not in str(info.value)
    assert TOKEN.encode() not in server.received and not known.exists()


def test_pinned_robot_receives_the_token(server: RecordingTlsServer, tmp_path: Path) -> None:
    known = tmp_path / "known_robots"
    presented = openssl_fingerprint(tmp_path / "robot.pem")
    with pytest.raises(BackendError):  # it is not really a NAO: no answer after the login
        connect(server.port, known, trust=presented)
    assert TOKEN.encode() in server.received  # the token went to the robot, inside TLS
    assert KnownRobots(known).get(f"127.0.0.1:{server.port}") == presented  # and it is pinned now
    before = bytes(server.received)
    with pytest.raises(BackendError):  # the second time, the pin alone lets it through
        connect(server.port, known)
    assert server.received.count(TOKEN.encode()) > before.count(TOKEN.encode())


def test_changed_certificate_is_refused_and_gets_no_token(
    certificates: dict[str, tuple[Path, Path]], tmp_path: Path
) -> None:
    known = tmp_path / "known_robots"
    impostor = RecordingTlsServer(*certificates["impostor"])
    try:
        # the robot's certificate was pinned for this address; now another one answers there
        KnownRobots(known).store(f"127.0.0.1:{impostor.port}", openssl_fingerprint(certificates["robot"][0]))
        with pytest.raises(BackendError, match="changed") as info:
            connect(impostor.port, known)
        assert "\n" not in str(info.value)
        assert impostor.connections >= 1 and TOKEN.encode() not in impostor.received
        # a wrong --trust-fingerprint on first contact: refused too
        other = tmp_path / "other_known"
        with pytest.raises(BackendError, match="not the --trust-fingerprint"):
            connect(impostor.port, other, trust=openssl_fingerprint(certificates["robot"][0]))
        assert TOKEN.encode() not in impostor.received
    finally:
        impostor.close()


class TlsFrontedNao(RecordingTlsServer):
    """A virtual NAO behind TLS, as a NAOqi 2.9 robot is: TLS ends here and the session goes on
    to the virtual NAO's plain port (which accepts any credentials)."""

    def __init__(self, cert: Path, key: Path, backend_port: int) -> None:
        self.backend_port = backend_port
        super().__init__(cert, key)

    def _read(self, raw: socket.socket) -> None:
        try:
            tls = self.context.wrap_socket(raw, server_side=True)
        except (OSError, ssl.SSLError):
            return
        plain = socket.create_connection(("127.0.0.1", self.backend_port))

        def upstream() -> None:
            try:
                while data := tls.recv(65536):
                    self.received += data
                    plain.sendall(data)
            except OSError:
                pass
            finally:
                plain.close()

        threading.Thread(target=upstream, daemon=True).start()
        try:
            while data := plain.recv(65536):
                tls.sendall(data)
        except OSError:
            pass
        finally:
            tls.close()


def test_pinned_session_works_end_to_end(certificates: dict[str, tuple[Path, Path]], tmp_path: Path) -> None:
    from naoteleop.robots.virtual_nao import VirtualNao

    with VirtualNao() as virtual:
        robot_tls = TlsFrontedNao(*certificates["robot"], int(virtual.url.rsplit(":", 1)[1]))
        try:
            robot = NaoqiRobot(
                url=f"tcps://127.0.0.1:{robot_tls.port}", user="nao", token=TOKEN,
                trust_fingerprint=openssl_fingerprint(certificates["robot"][0]),
                known_robots=tmp_path / "known_robots",
            )  # fmt: skip
            try:
                assert robot.connected and len(robot.read().angles) == 26
                robot.wake_up()
            finally:
                robot.close()
            assert TOKEN.encode() in robot_tls.received  # the login went inside the pinned TLS link
            assert [c.method for c in virtual.calls][-1] == "rest"
        finally:
            robot_tls.close()


def test_no_token_over_plain_tcp() -> None:
    listener = socket.create_server(("127.0.0.1", 0))
    listener.settimeout(0.5)
    port = listener.getsockname()[1]
    try:
        with pytest.raises(InvalidInputError, match="clear text"):
            NaoqiRobot(url=f"tcp://127.0.0.1:{port}", token=TOKEN)
        with pytest.raises(socket.timeout):
            listener.accept()  # nothing even connected
    finally:
        listener.close()

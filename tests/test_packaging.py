"""The core stays light: importing the package and its core modules loads no optional dependency
and connects to nothing; the console script answers --version and --help."""

from __future__ import annotations

import subprocess
import sys

import naoteleop

OPTIONAL = ("mujoco", "qi", "rosbags", "matplotlib", "scipy", "mediapipe", "cv2", "skimage")


def test_core_imports_load_no_optional_dependency() -> None:
    code = (
        "import sys\n"
        "import naoteleop, naoteleop.nao, naoteleop.kinematics, naoteleop.ik, naoteleop.retarget\n"
        "import naoteleop.balance, naoteleop.controller, naoteleop.cli, naoteleop.sources\n"
        "import naoteleop.sources.camera\n"
        "import naoteleop.robots.base, naoteleop.robots.kinematic\n"
        f"loaded = sorted(m for m in {OPTIONAL!r} if m in sys.modules)\n"
        "print(','.join(loaded))\n"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == ""


def test_version_and_help() -> None:
    result = subprocess.run(
        [sys.executable, "-m", "naoteleop.cli", "--version"], capture_output=True, text=True, timeout=60
    )
    assert result.returncode == 0 and naoteleop.__version__ in result.stdout
    result = subprocess.run(
        [sys.executable, "-m", "naoteleop.cli", "--help"], capture_output=True, text=True, timeout=60
    )
    for command in ("run", "replay", "demo", "experiment", "virtual-nao"):
        assert command in result.stdout

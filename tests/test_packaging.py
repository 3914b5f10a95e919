"""The core stays light: importing the package and its core modules loads no optional dependency
and connects to nothing; the console script answers --version and --help."""

from __future__ import annotations

import ast
import re
import subprocess
import sys
import tomllib
from importlib.metadata import packages_distributions
from pathlib import Path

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


ROOT = Path(__file__).resolve().parents[1]


def _requirement_name(spec: str) -> str:
    """``"backports.zstd>=1.0; python_version < '3.14'"`` -> ``"backports-zstd"`` (normalised)."""
    name = re.split(r"[\s<>=!~;\[]", spec.strip(), maxsplit=1)[0]
    return re.sub(r"[-_.]+", "-", name).lower()


def test_every_import_is_declared_where_it_is_used() -> None:
    """Each third-party module that naoteleop/ imports belongs to a distribution named in
    pyproject's dependencies (or an extra), and the core names only what the core imports:
    scipy, used by the tests alone, is a dev dependency."""
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    core = {_requirement_name(s) for s in project["dependencies"]}
    extras = {
        _requirement_name(s)
        for specs in project["optional-dependencies"].values()
        for s in specs
        if not s.startswith("naoteleop")
    }
    dist_of = {m: [_requirement_name(d) for d in ds] for m, ds in packages_distributions().items()}
    stdlib = set(sys.stdlib_module_names) | {"compression"}  # compression.zstd: Python 3.14's stdlib
    imported: dict[str, set[str]] = {}
    for path in (ROOT / "naoteleop").rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            names = (
                [a.name for a in node.names]
                if isinstance(node, ast.Import)
                else [node.module]
                if isinstance(node, ast.ImportFrom) and node.module and node.level == 0
                else []
            )
            for name in names:
                top = name.split(".")[0]
                if top not in stdlib and top != "naoteleop":
                    key = "backports.zstd" if name.startswith("backports") else top
                    imported.setdefault(key, set()).add(path.relative_to(ROOT).as_posix())
    undeclared = {}
    # Debian's ROS 1 Python packages (the Makefile's APT_PACKAGES; not on PyPI): the ROS nodes'
    # adapters alone import them, lazily, from .venv-ros
    debian_ros = {"rospy", "roslib", "tf2_ros", "tf2_msgs", "geometry_msgs", "std_msgs", "sensor_msgs"}
    debian_ros.add("visualization_msgs")
    for module in debian_ros & set(imported):
        assert imported.pop(module) <= {"naoteleop/ros/nodes.py", "naoteleop/ros/tools.py"}, module
    for module, where in imported.items():
        dists = dist_of.get(module.split(".")[0], []) if module != "backports.zstd" else ["backports-zstd"]
        if not any(d in core | extras for d in dists):
            undeclared[module] = sorted(where)
    assert not undeclared, f"imported but not declared in pyproject.toml: {undeclared}"
    assert "scipy" not in core and "scipy" in {
        _requirement_name(s) for s in project["optional-dependencies"]["dev"]
    }
    assert {"rosbags", "lz4", "backports-zstd"} <= {
        _requirement_name(s) for s in project["optional-dependencies"]["bag"]
    }


def test_license_files_hold_the_texts_pyproject_names() -> None:
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    assert project["license"] == "LGPL-3.0-or-later"
    lesser = (ROOT / "LICENSE").read_text()
    general = (ROOT / "COPYING.GPL3").read_text()
    assert "GNU LESSER GENERAL PUBLIC LICENSE" in lesser and "Version 3, 29 June 2007" in lesser
    assert "GNU GENERAL PUBLIC LICENSE" in general and "Version 3, 29 June 2007" in general
    assert set(project["license-files"]) == {"LICENSE", "COPYING.GPL3"}

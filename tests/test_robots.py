"""The backend registry, the backends' declared capabilities, and the package's import graph."""

from __future__ import annotations

import ast
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import naoteleop
from naoteleop import controller, sources
from naoteleop.errors import UnknownNameError
from naoteleop.robots import BACKENDS, make_robot
from naoteleop.robots.base import Robot, RobotState
from naoteleop.robots.kinematic import KinematicRobot

PACKAGE = Path(naoteleop.__file__).parent


def test_registry_builds_by_name_and_lists_the_choices() -> None:
    robot = make_robot("kinematic", initial={"LKneePitch": 0.5})
    assert isinstance(robot, KinematicRobot) and robot.read().angles["LKneePitch"] == 0.5
    with pytest.raises(UnknownNameError) as info:
        make_robot("pepper")
    for name in BACKENDS:
        assert name in str(info.value)
    assert set(BACKENDS) == {"kinematic", "mujoco", "naoqi"}


def test_the_old_import_path_still_works() -> None:
    from naoteleop.robots import base

    assert base.make_robot is make_robot and base.BACKENDS == BACKENDS
    with pytest.raises(AttributeError):
        _ = base.no_such_name  # type: ignore[attr-defined]


def _top_level_imports(path: Path, module: str) -> set[str]:
    """naoteleop modules that ``module`` imports when it is imported (not inside functions or
    ``if TYPE_CHECKING``)."""
    tree = ast.parse(path.read_text())
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    found: set[str] = set()
    for node in tree.body:
        if isinstance(node, ast.Import):
            found |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parts = package.split(".")
                base = ".".join(parts[: len(parts) - node.level + 1] + ([base] if base else []))
            for alias in node.names:  # "from pkg import submodule" imports the submodule
                candidate = f"{base}.{alias.name}"
                found.add(candidate if _module_path(candidate) is not None else base)
    return {name for name in found if name.startswith("naoteleop")}


def _module_path(name: str) -> Path | None:
    rel = Path(*name.split(".")[1:])
    for candidate in (PACKAGE / rel.with_suffix(".py"), PACKAGE / rel / "__init__.py"):
        if candidate.is_file():
            return candidate
    return None


def test_no_import_cycles() -> None:
    graph: dict[str, set[str]] = {}
    for path in PACKAGE.rglob("*.py"):
        rel = path.relative_to(PACKAGE.parent).with_suffix("")
        parts = list(rel.parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        name = ".".join(parts)
        # a submodule's import of its own package's __init__ is how Python works, not a cycle
        graph[name] = {m for m in _top_level_imports(path, name) if not name.startswith(m + ".")}
    assert len(graph) > 30
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(node: str) -> None:
        state[node] = 1
        stack.append(node)
        for nxt in sorted(graph.get(node, ())):
            if state.get(nxt) == 1:
                cycle = [*stack[stack.index(nxt) :], nxt]
                raise AssertionError("import cycle: " + " -> ".join(cycle))
            if nxt not in state:
                visit(nxt)
        stack.pop()
        state[node] = 2

    for node in sorted(graph):
        if node not in state:
            visit(node)


def test_the_cycle_check_finds_a_cycle(tmp_path: Path) -> None:
    """The check above can fail: base.py importing the registry at top level is a cycle."""
    source = (PACKAGE / "robots" / "base.py").read_text() + "\nfrom naoteleop.robots import make_robot\n"
    fake = tmp_path / "base.py"
    fake.write_text(source)
    assert "naoteleop.robots" in _top_level_imports(fake, "naoteleop.robots.base")
    assert "naoteleop.robots.base" in _top_level_imports(
        PACKAGE / "robots" / "__init__.py", "naoteleop.robots"
    )


def test_importing_mujoco_sim_changes_nothing_until_mujoco_is_used() -> None:
    pytest.importorskip("mujoco")
    code = (
        "import os, sys\n"
        "import naoteleop.robots.mujoco_sim as sim\n"
        "print('mujoco' in sys.modules, os.environ.get('MUJOCO_GL'))\n"
        "sim.build_model()\n"
        "print('mujoco' in sys.modules, os.environ.get('MUJOCO_GL'))\n"
    )
    env = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "DISPLAY")}
    result = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=120
    )
    assert result.returncode == 0, result.stderr
    assert result.stdout.split("\n")[:2] == ["False None", "True egl"]


def test_capabilities_say_what_is_measured() -> None:
    state = KinematicRobot().read()
    assert not KinematicRobot.has_imu and not KinematicRobot.has_ground_truth
    assert state.torso_angle_x is None and state.tilt is None and math.isnan(state.tilt_deg)
    assert RobotState(0.0, {}, torso_angle_x=0.1, torso_angle_y=float("nan")).tilt is None
    measured = RobotState(0.0, {}, torso_angle_x=0.03, torso_angle_y=-0.04)
    assert measured.tilt == (0.03, -0.04) and measured.tilt_deg == pytest.approx(math.degrees(0.05))
    with pytest.raises(NotImplementedError, match="ground truth"):
        KinematicRobot().ground_truth_margin("double")
    pytest.importorskip("mujoco")
    from naoteleop.robots.mujoco_sim import MujocoRobot

    assert MujocoRobot.has_imu and MujocoRobot.has_contacts and MujocoRobot.has_ground_truth
    with MujocoRobot() as robot:
        tilt = robot.read().tilt
        assert tilt is not None and abs(tilt[1]) < 0.2
        assert 0.0 < robot.ground_truth_margin("double") < 0.1  # standing: CoM between the feet
        assert robot.ground_truth_margin("left") < 0.0


class _LeaningKinematic(KinematicRobot):
    """A kinematic NAO that reports a constant lean (its name stays "kinematic")."""

    def read(self) -> RobotState:
        state = super().read()
        return RobotState(state.time_s, state.angles, torso_angle_x=0.0, torso_angle_y=0.05)


class _LeaningWithImu(_LeaningKinematic):
    has_imu = True


def test_the_controller_reads_the_capability_not_the_name() -> None:
    motion = sources.synthetic("stand")[:30]

    def legs(robot: Robot) -> np.ndarray:
        log = controller.run(motion, robot, controller.ControllerConfig())
        idx = [log.joint_names.index(n) for n in log.joint_names if "Ankle" in n or "Hip" in n]
        return np.asarray(log.commanded[:, idx])

    plain = legs(KinematicRobot())
    np.testing.assert_array_equal(legs(_LeaningKinematic()), plain)  # no IMU: the reading is ignored
    assert np.max(np.abs(legs(_LeaningWithImu()) - plain)) > 1e-4  # the lean is corrected

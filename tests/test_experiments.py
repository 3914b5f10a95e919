"""The balance experiments' Done-when figures, on MuJoCo (physics) and the kinematic NAO."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial import ConvexHull

from naoteleop.errors import UnknownNameError
from naoteleop.experiments import EXPERIMENTS, run_experiment


def test_unknown_experiment_lists_choices(tmp_path) -> None:
    with pytest.raises(UnknownNameError) as info:
        run_experiment("cartwheel", out_dir=tmp_path)
    for name in EXPERIMENTS:
        assert name in str(info.value)


def test_stand_on_mujoco_keeps_the_torso_still(tmp_path) -> None:
    pytest.importorskip("mujoco")
    m = run_experiment("stand", backend="mujoco", out_dir=tmp_path)
    assert json.loads((tmp_path / "metrics.json").read_text())["name"] == "stand"
    assert not m["fell"]
    assert m["duration_s"] >= 10.0
    assert m["max_tilt_change_deg"] < 2.0
    assert m["limit_violations"] == 0 and m["rate_violations"] == 0


def independent_min_margin(series: Path) -> float:
    """Smallest signed distance of the simulator's CoM to the support polygon over the ticks on
    one foot, from the recorded ground truth, with scipy's hull and point-segment distances
    (nothing of naoteleop.geometry)."""
    data = np.load(series)
    single = data["single"].astype(bool)
    smallest = np.inf
    for com, points in zip(data["com_world_xy"][single], data["support_points_xy"][single], strict=True):
        points = points[np.isfinite(points).all(axis=1)]
        hull = points[ConvexHull(points).vertices]  # counter-clockwise in 2-D
        a, b = hull, np.roll(hull, -1, axis=0)
        edge, rel = b - a, com - a
        cross = edge[:, 0] * rel[:, 1] - edge[:, 1] * rel[:, 0]
        t = np.clip(np.sum(rel * edge, axis=1) / np.sum(edge * edge, axis=1), 0.0, 1.0)
        distance = np.min(np.linalg.norm(com - (a + t[:, None] * edge), axis=1))
        smallest = min(smallest, distance if np.all(cross >= 0) else -distance)
    return float(smallest)


@pytest.mark.parametrize("name", ["left-leg-raise", "right-leg-raise"])
def test_leg_raise_on_mujoco(tmp_path, name: str) -> None:
    pytest.importorskip("mujoco")
    m = run_experiment(name, backend="mujoco", solver="dq", out_dir=tmp_path)
    assert not m["fell"]
    assert m["swing_above_3cm_s"] >= 1.5  # swing sole's lowest corner >= 3 cm, measured in the sim
    assert m["single_support_s"] >= 1.5
    assert m["max_foot_clearance_m"] >= 0.03
    # the README's claims: a CoM margin of at least 15 mm on one foot, the torso within 3 degrees
    margin = independent_min_margin(tmp_path / "timeseries.npz")
    assert margin == pytest.approx(m["min_com_margin_m"], abs=1e-9)
    assert margin >= 0.015
    assert m["max_torso_tilt_deg"] <= 3.0
    assert m["limit_violations"] == 0 and m["rate_violations"] == 0
    assert m["phases"] == ["stand", "shift", "single", "land", "recenter", "stand"]


def test_leg_raise_matrix_solver_on_mujoco(tmp_path) -> None:
    pytest.importorskip("mujoco")
    m = run_experiment("right-leg-raise", backend="mujoco", solver="matrix", out_dir=tmp_path)
    assert not m["fell"] and m["swing_above_3cm_s"] >= 1.5 and m["min_com_margin_m"] > 0.0
    assert m["max_torso_tilt_deg"] < 10.0


def test_leg_raise_on_kinematic_backend(tmp_path) -> None:
    m = run_experiment("left-leg-raise", backend="kinematic", solver="matrix", out_dir=tmp_path)
    saved = json.loads((tmp_path / "metrics.json").read_text())
    for key in (
        "fell",
        "max_torso_tilt_deg",
        "min_com_margin_m",
        "single_support_s",
        "max_foot_clearance_m",
        "limit_violations",
        "name",
        "backend",
        "solver",
    ):
        assert key in saved
    assert saved["backend"] == "kinematic" and saved["solver"] == "matrix"
    assert m["max_foot_clearance_m"] >= 0.03 and m["min_com_margin_m"] > 0.0

"""Report: metrics against values worked out by hand, valid PNGs, HTML that links what exists,
null (never NaN) in JSON, the multi-run summary."""

from __future__ import annotations

import importlib.util
import json
import math
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pytest

from naoteleop.report import compute_metrics, format_table, write_report, write_summary
from naoteleop.runlog import RunLog

# Only the tests that draw need matplotlib (the report extra); the metrics are plain numpy.
needs_matplotlib = pytest.mark.skipif(
    importlib.util.find_spec("matplotlib") is None, reason="matplotlib (naoteleop[report]) is not installed"
)

N = 200
DT = 0.01
OFFSET = np.array([0.006, -0.008, 0.0])  # |offset| = 0.01 m exactly
RAMP_MAX = 0.02  # LArm error grows linearly from 0 to 0.02 m
SINGLE = slice(50, 130)  # 80 ticks of left support
JOINTS = ("RShoulderPitch", "RShoulderRoll", "RElbowYaw", "RElbowRoll", "LHipPitch", "HeadYaw")


def _run(**changes: object) -> RunLog:
    t = np.arange(N) * DT
    phase = 2 * np.pi * t / t[-1]
    circle = np.stack([0.1 + 0 * t, -0.1 + 0.05 * np.cos(phase), 0.05 * np.sin(phase)], axis=1)
    direction = np.array([0.0, 0.6, 0.8])  # unit vector
    ramp = RAMP_MAX * np.arange(N) / (N - 1)
    left_ref = circle * [1, -1, 1]
    foot = np.stack(
        [0.02 * np.sin(phase), 0.05 + 0 * t, -0.3 + 0.03 * np.clip(np.sin(phase), 0, None)], axis=1
    )
    support = ["double"] * N
    support[SINGLE] = ["left"] * (SINGLE.stop - SINGLE.start)
    margin = 0.03 + 0.01 * np.cos(phase)
    margin[SINGLE.start + 17] = 0.004  # the smallest margin in single support
    margin[10] = -0.05  # smaller, but in double support: must not count
    tilt = 3.0 * np.sin(phase)
    tilt[150] = -7.5
    sole = np.array([[0.07, 0.03], [0.07, -0.023], [-0.03, -0.019], [-0.03, 0.03]])
    both = np.array([[0.07, 0.03], [0.07, -0.123], [-0.03, -0.119], [-0.03, 0.03]])
    polygons = [sole if s == "left" else both for s in support]
    com = np.stack([0.01 * np.sin(phase), -0.05 + 0.05 * np.clip(np.sin(phase), 0, 1)], axis=1)
    q_cmd = np.zeros((N, len(JOINTS)))
    q_cmd[:, 0] = 0.5 * np.sin(phase)
    q_cmd[:, 3] = 0.4 + 0.3 * np.cos(phase)
    q_cmd[:, 4] = -0.2 * np.sin(phase)
    q_meas = q_cmd + 0.01 * np.sin(3 * phase)[:, None]
    q_meas[:, 5] = 0.0  # HeadYaw never moves: left out of the joint plot
    kwargs: dict = dict(
        times=t,
        joint_names=JOINTS,
        commanded=q_cmd,
        measured=q_meas,
        targets={"RArm": circle, "LArm": left_ref, "LLeg": foot},
        reached={"RArm": circle + OFFSET, "LArm": left_ref + ramp[:, None] * direction, "LLeg": foot.copy()},
        support=tuple(support),
        com_xy=com,
        polygons=polygons,
        com_margin_m=margin,
        torso_tilt_deg=tilt,
        tick_us=np.arange(1, N + 1, dtype=float)[::-1].copy(),
        meta={"source": "synthetic circle", "solver": "dq", "gain": 1.0},
    )
    kwargs.update(changes)
    return RunLog(**kwargs)


def test_metrics_match_hand_computed_values() -> None:
    m = compute_metrics(_run(), solver="dq", gain=1.0, fell=False)
    assert m["frames"] == N
    assert m["duration_s"] == pytest.approx((N - 1) * DT, abs=1e-12)
    # constant offset: every tick's error is |OFFSET| = 0.01 m
    assert m["chains"]["RArm"]["rms_error_m"] == pytest.approx(0.01, abs=1e-12)
    assert m["chains"]["RArm"]["max_error_m"] == pytest.approx(0.01, abs=1e-12)
    # linear ramp 0..a over N ticks: rms = a/(N-1) * sqrt(sum i^2 / N), sum i^2 = (N-1)N(2N-1)/6
    rms = RAMP_MAX / (N - 1) * math.sqrt((N - 1) * (2 * N - 1) / 6)
    assert m["chains"]["LArm"]["rms_error_m"] == pytest.approx(rms, rel=1e-12)
    assert m["chains"]["LArm"]["max_error_m"] == pytest.approx(RAMP_MAX, rel=1e-12)
    assert m["chains"]["LLeg"] == {"rms_error_m": 0.0, "max_error_m": 0.0}
    # ticks 1..200 in us: median of an even count is the mean of the 100th and 101st; numpy's
    # linear 99th percentile sits at rank 0.99 * 199 = 197.01 (0-based) -> 198.01; the run log's
    # histogram resolves tick times to 0.5 % (runlog.LogHistogram)
    assert m["tick_us"]["median"] == pytest.approx(100.5, rel=0.005)
    assert m["tick_us"]["p99"] == pytest.approx(198.01, rel=0.005)
    assert m["single_support_s"] == pytest.approx(80 * DT, abs=1e-9)
    assert m["min_com_margin_m"] == pytest.approx(0.004)
    assert m["max_torso_tilt_deg"] == pytest.approx(7.5)
    assert (m["solver"], m["gain"], m["fell"]) == ("dq", 1.0, False)


def _empty_run() -> RunLog:
    """A run with no tick at all."""
    return _run(
        times=np.zeros(0),
        commanded=np.zeros((0, len(JOINTS))),
        measured=np.zeros((0, len(JOINTS))),
        targets={},
        reached={},
        support=(),
        com_xy=np.zeros((0, 2)),
        polygons=[],
        com_margin_m=np.zeros(0),
        torso_tilt_deg=np.zeros(0),
        tick_us=np.zeros(0),
    )


def test_metrics_without_single_support_or_data() -> None:
    m = compute_metrics(_run(support=("double",) * N))
    assert m["single_support_s"] == 0.0
    assert m["min_com_margin_m"] is None
    empty = _empty_run()
    m = compute_metrics(empty)
    assert m["frames"] == 0 and m["duration_s"] == 0.0
    assert m["tick_us"] == {"median": None, "p99": None}
    assert m["max_torso_tilt_deg"] is None


class _Links(HTMLParser):
    def __init__(self) -> None:
        super().__init__()
        self.images: list[str] = []
        self.links: list[str] = []
        self.tags: set[str] = set()

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        self.tags.add(tag)
        a = dict(attrs)
        if tag == "img" and a.get("src"):
            self.images.append(str(a["src"]))
        if tag == "a" and a.get("href"):
            self.links.append(str(a["href"]))
        if tag == "link" and a.get("href"):
            self.links.append(str(a["href"]))


def _parse(path: Path) -> _Links:
    p = _Links()
    p.feed(path.read_text("utf8"))
    return p


@pytest.fixture(scope="module")
def report_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("report")
    write_report(_run(), out)
    return out


@needs_matplotlib
def test_pngs_are_valid(report_dir: Path) -> None:
    pngs = sorted(report_dir.glob("*.png"))
    names = {p.name for p in pngs}
    assert {f"trajectory_{c}.png" for c in ("LArm", "RArm", "LLeg")} <= names
    assert {"error_norm.png", "balance.png", "joints.png", "tick_time.png"} <= names
    for png in pngs:
        data = png.read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n", png.name
        assert len(data) > 10_000, png.name  # a real figure, not an empty canvas
        width, height = int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big")
        assert width >= 600 and height >= 300, png.name


@needs_matplotlib
def test_html_references_exactly_the_files(report_dir: Path) -> None:
    index = report_dir / "index.html"
    page = _parse(index)
    assert set(page.images) == {p.name for p in report_dir.glob("*.png")}
    for href in page.links:
        assert (report_dir / href).exists(), href
    text = index.read_text("utf8")
    assert "<script" not in text and "http://" not in text and "https://" not in text
    assert "<th>chains.RArm.rms_error [mm]</th><td class=num>10.00</td>" in text  # the metrics table, in mm
    metrics = json.loads((report_dir / "metrics.json").read_text())
    assert metrics["chains"]["RArm"]["rms_error_m"] == pytest.approx(0.01)


def _no_nan_json(path: Path) -> dict:
    def refuse(name: str) -> None:
        raise AssertionError(f"{path.name} contains {name}")

    return json.loads(path.read_text(), parse_constant=refuse)


@needs_matplotlib
def test_nan_becomes_null(tmp_path: Path) -> None:
    run = _run()
    run.reached["LLeg"][:] = np.nan  # never reached: undefined error
    run.reached["RArm"][:5] = np.nan  # a few missing ticks: ignored
    run.tick_us[:] = np.nan
    run.torso_tilt_deg[3] = np.inf
    m = compute_metrics(run, gain=float("nan"))
    assert m["chains"]["LLeg"] == {"rms_error_m": None, "max_error_m": None}
    assert m["chains"]["RArm"]["rms_error_m"] == pytest.approx(0.01)
    assert m["gain"] is None
    assert m["max_torso_tilt_deg"] == pytest.approx(7.5)
    run.metrics = {**m, "extra": [1.0, float("nan")], "np": np.float64("nan")}
    write_report(run, tmp_path)
    got = _no_nan_json(tmp_path / "metrics.json")
    assert got["chains"]["LLeg"]["rms_error_m"] is None
    assert got["tick_us"] == {"median": None, "p99": None}
    assert got["extra"] == [1.0, None] and got["np"] is None
    assert not (tmp_path / "tick_time.png").exists()  # no data, no plot ...
    assert "tick_time.png" not in (tmp_path / "index.html").read_text()  # ... and no link


@needs_matplotlib
def test_empty_run_report(tmp_path: Path) -> None:
    empty = _empty_run()
    index = write_report(empty, tmp_path)
    assert _parse(index).images == []
    assert _no_nan_json(tmp_path / "metrics.json")["frames"] == 0


@needs_matplotlib
def test_summary(tmp_path: Path) -> None:
    runs = []
    for name, solver, gain in (("raise_right_arm-dq", "dq", 1.0), ("raise_right_arm-matrix", "matrix", 0.5)):
        m = compute_metrics(
            _run(), solver=solver, gain=gain, fell=False, limit_violations=2, velocity_violations=3
        )
        (tmp_path / name).mkdir()
        (tmp_path / name / "index.html").write_text("<html></html>")  # stands for write_report's page
        runs.append((name, m))
    runs[1][1]["tick_us"]["p99"] = float("nan")
    shifted = _run()
    shifted.reached["RArm"] = shifted.reached["RArm"] + 0.01
    logs = [(runs[0][0], _run()), (runs[1][0], shifted)]
    index = write_summary(runs, tmp_path, logs=logs)
    page = _parse(index)
    assert set(page.images) == {p.name for p in tmp_path.glob("*.png")}
    assert {"compare_RArm.png", "compare_LArm.png", "compare_LLeg.png"} <= set(page.images)
    for png in tmp_path.glob("*.png"):
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    for href in page.links:
        assert (tmp_path / href).exists(), href
    assert {f"{name}/index.html" for name, _ in runs} <= set(page.links)
    summary = _no_nan_json(tmp_path / "summary.json")
    assert [r["name"] for r in summary["runs"]] == [name for name, _ in runs]
    assert summary["runs"][1]["metrics"]["tick_us"]["p99"] is None
    md = (tmp_path / "summary.md").read_text().splitlines()
    table = [line for line in md if line.startswith("|")]
    assert len(table) == 2 + len(runs)
    header = [c.strip() for c in table[0].strip("|").split("|")]
    row = [c.strip() for c in table[2].strip("|").split("|")]
    cells = dict(zip(header, row, strict=True))
    assert float(cells["RArm rms [mm]"]) == pytest.approx(10.0)
    assert float(cells["LArm max [mm]"]) == pytest.approx(1000 * RAMP_MAX)
    assert cells["violations"] == "5" and cells["fell"] == "no" and cells["solver"] == "dq"
    text = format_table(runs)
    lines = text.splitlines()
    assert len(lines) == 2 + len(runs)
    assert len({len(line.rstrip()) for line in lines[:2]}) == 1  # header and rule align
    assert "raise_right_arm-matrix" in lines[3] and "nan" not in text.lower()


def test_missing_matplotlib_names_the_extra(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import sys

    from naoteleop.errors import DependencyMissingError

    monkeypatch.setitem(sys.modules, "matplotlib.figure", None)
    with pytest.raises(DependencyMissingError, match=r"naoteleop\[report\]"):
        write_report(_run(), tmp_path)

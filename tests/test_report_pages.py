"""What a reader sees on the report pages: units, millimetres, names that fit."""

from __future__ import annotations

import pytest

from naoteleop import report


def test_metrics_rows_read_in_mm_with_units() -> None:
    rows = report.display_rows(
        [("chains.RArm.rms_error_m", 0.00734), ("min_com_margin_m", 0.05), ("duration_s", 5.0),
         ("max_torso_tilt_deg", 1.5), ("fell", False), ("frames", 500)]
    )  # fmt: skip
    assert rows == [
        ("chains.RArm.rms_error [mm]", pytest.approx(7.34)),
        ("min_com_margin [mm]", pytest.approx(50.0)),
        ("duration [s]", 5.0),
        ("max_torso_tilt [deg]", 1.5),
        ("fell", False),
        ("frames", 500),
    ]


def test_every_table_header_has_its_unit() -> None:
    metrics = {"solver": "dq", "gain": 10.0, "chains": {"RArm": {"rms_error_m": 0.007, "max_error_m": 0.02}},
               "min_com_margin_m": 0.017, "fell": False, "limit_violations": 0, "velocity_violations": 0,
               "rate_violations": 2, "tick_us": {"median": 300.0, "p99": 900.0}}  # fmt: skip
    header = report.format_table([("right-arm-raise/dq-seed", metrics)]).splitlines()[0].split("  ")
    header = [h.strip() for h in header if h.strip()]
    unitless = {"run", "solver", "fell", "violations"}
    assert all("[" in h for h in header if h not in unitless), header
    row = report.format_table([("right-arm-raise/dq-seed", metrics)]).splitlines()[2]
    assert "17.00" in row  # the margin in mm
    assert row.split()[-3] == "2"  # rate violations (the balance experiments') are counted


def test_plot_titles_name_the_file_not_its_path() -> None:
    assert report._short("/home/someone/very/long/path/to/clip_01.bvh") == "clip_01.bvh"
    assert report._short("synthetic:right-arm-raise") == "synthetic:right-arm-raise"


def test_experiment_writes_the_run_table_and_a_report_page(tmp_path, capsys) -> None:
    from naoteleop import cli

    out = tmp_path / "exp"
    assert cli.main(["experiment", "right-leg-raise", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "min CoM margin [mm]" in printed.splitlines()[0]  # the same table as `run`, balance columns
    page = (out / "index.html").read_text("utf8")
    assert '<img src="experiment.png"' in page
    assert (out / "experiment.png").stat().st_size > 10_000  # a drawn figure, not an empty canvas
    assert "<th>min_com_margin [mm]</th>" in page

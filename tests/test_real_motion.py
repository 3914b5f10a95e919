"""Real human motion, followed safely (issue 9): falls end the run with exit status 3, the corpus
is what bench/make_corpus.py builds, support and arm targets on fast real motion."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from naoteleop import cli

ROOT = Path(__file__).resolve().parents[1]
CORPUS = ROOT / "data" / "corpus"


def test_forced_fall_exits_3_with_fell_true(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """The balance switched off on a leg raise that needs it: the MuJoCo NAO falls over; the run
    stops with exit status 3, one line on stderr, and metrics.json says fell: true."""
    status = cli.main(
        [
            "run",
            "--source",
            "synthetic:left-leg-raise",
            "--backend",
            "mujoco",
            "--no-balance",
            "--out",
            str(tmp_path),
        ]
    )
    err = capsys.readouterr().err.strip().splitlines()
    assert status == 3
    assert len(err) == 1 and err[0].startswith("naoteleop: the robot fell at t = "), err
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    assert metrics["fell"] is True and metrics["fell_at_s"] < 7.5


def test_corpus_index_matches_the_files() -> None:
    index = json.loads((CORPUS / "corpus.json").read_text())["clips"]
    assert len(index) >= 11 and len({c["rig"] for c in index}) >= 4
    assert any(c["held_out"] for c in index)
    for clip in index:
        assert (CORPUS / clip["file"]).is_file(), clip["file"]

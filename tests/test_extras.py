"""Missing extras and bad paths: one line naming the pip install to run, exit 2, before any work."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from naoteleop import cli, extras

# Runs the CLI with some top-level modules made unimportable, as on a base install without them.
RUNNER = """
import sys
for name in sys.argv[1].split(","):
    if name:
        sys.modules[name] = None
from naoteleop.cli import main
sys.exit(main(sys.argv[2:]))
"""


def _cli_without(modules: tuple[str, ...], *argv: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-c", RUNNER, ",".join(modules), *argv],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=cwd,
    )


@pytest.mark.parametrize(
    ("modules", "argv", "extra"),
    [
        (("mujoco",), ["run", "--source", "synthetic:stand", "--backend", "mujoco"], "sim"),
        (("mujoco",), ["demo"], "sim"),
        (("mujoco",), ["experiment", "left-leg-raise", "--backend", "mujoco"], "sim"),
        (("matplotlib",), ["run", "--source", "synthetic:stand"], "report"),
        (("matplotlib",), ["demo", "--backend", "kinematic"], "report"),
        (
            ("qi",),
            ["run", "--source", "synthetic:stand", "--backend", "naoqi", "--url", "tcp://127.0.0.1:1"],
            "naoqi",
        ),
        (("qi",), ["virtual-nao"], "naoqi"),
        (("rosbags",), ["run", "--source", "synthetic:stand", "--record", "bag"], "bag"),
        (("rosbags",), ["replay", "some.mcap"], "bag"),
        (("mediapipe",), ["run", "--source", "camera:0"], "camera"),
    ],
)
def test_missing_extra_is_one_line_before_any_work(
    tmp_path: Path, modules: tuple[str, ...], argv: list[str], extra: str
) -> None:
    out = tmp_path / "out"
    result = (
        _cli_without(modules, *argv, "--out", str(out), cwd=tmp_path)
        if argv[0] != "virtual-nao"
        else (_cli_without(modules, *argv, cwd=tmp_path))
    )
    assert result.returncode == 2, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    assert f"pip install 'naoteleop[{extra}]'" in lines[0]
    assert "Traceback" not in result.stderr
    assert not list(tmp_path.rglob("metrics.json")), "the run started before the check"


def test_out_naming_a_file_fails_at_start(tmp_path: Path) -> None:
    a_file = tmp_path / "report"
    a_file.write_text("not a folder")
    result = _cli_without(
        (), "run", "--source", "synthetic:right-arm-raise", "--out", str(a_file), cwd=tmp_path
    )
    assert result.returncode == 2
    assert result.stderr.strip() == (
        f"naoteleop run: error: --out {a_file} is a file, not a folder; give a folder for the report"
    )


def test_existing_record_folder_fails_at_start(tmp_path: Path) -> None:
    (tmp_path / "bag").mkdir()
    result = _cli_without((), "run", "--source", "synthetic:stand", "--record", "bag", cwd=tmp_path)
    assert result.returncode == 2
    assert "--record bag exists already" in result.stderr
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize(
    ("flag", "value", "says"),
    [("--rate", "0", "--rate: must be a number > 0"), ("--gain", "nan", "--gain: must be a number >= 0"),
     ("--max-speed", "1.5", "--max-speed: must be in (0, 1]"), ("--damping", "x", "--damping: not a number")],
)  # fmt: skip
def test_bad_numbers_name_the_flag(
    flag: str, value: str, says: str, capsys: pytest.CaptureFixture[str]
) -> None:
    with pytest.raises(SystemExit) as exc:
        cli.main(["run", "--source", "synthetic:stand", flag, value])
    assert exc.value.code == 2
    assert says in capsys.readouterr().err


def test_every_extra_of_pyproject_is_known() -> None:
    import tomllib

    pyproject = tomllib.loads((Path(__file__).resolve().parents[1] / "pyproject.toml").read_text())
    declared = set(pyproject["project"]["optional-dependencies"]) - {"all", "dev"}
    assert set(extras.EXTRAS) <= declared
    for extra in extras.EXTRAS:
        assert extras.missing(extra) == (), f"make install should provide the {extra} extra"

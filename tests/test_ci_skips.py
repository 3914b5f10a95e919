"""The no-skip rule of CI (tests/conftest.py): under CI=true a skipped test, a skipif and a module
skipped at collection each make pytest fail; without CI they stay skips."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

TESTS = Path(__file__).resolve().parent

CASES = {
    "test_runtime_skip.py": "import pytest\n\ndef test_a():\n    pytest.skip('no reason')\n",
    "test_skipif.py": "import pytest\n\n@pytest.mark.skipif(True, reason='always')\ndef test_b(): pass\n",
    "test_module_skip.py": "import pytest\n\npytest.importorskip('no_such_module_xyz')\ndef test_c(): pass\n",
}


def _pytest(folder: Path, name: str, ci: str | None) -> subprocess.CompletedProcess[str]:
    env = {k: v for k, v in os.environ.items() if k != "CI"}
    if ci is not None:
        env["CI"] = ci
    env["PYTHONPATH"] = os.pathsep.join([str(TESTS), env.get("PYTHONPATH", "")])
    return subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "-p", "conftest", "-p", "no:cacheprovider",
         "-c", os.devnull, "--rootdir", str(folder), str(folder / name)],
        capture_output=True, text=True, timeout=120, env=env, cwd=folder,
    )  # fmt: skip


@pytest.mark.parametrize("name", sorted(CASES))
def test_skips_fail_under_ci_only(tmp_path: Path, name: str) -> None:
    (tmp_path / name).write_text(CASES[name])
    plain = _pytest(tmp_path, name, None)
    assert plain.returncode in (0, 5), plain.stdout + plain.stderr  # 5: the module was skipped whole
    assert "skipped" in plain.stdout
    strict = _pytest(tmp_path, name, "true")
    assert strict.returncode == 1, strict.stdout + strict.stderr
    assert "CI=true" in strict.stdout

"""Fixtures shared by several test files, and the no-skip rule of CI.

Under ``CI=true`` (``.ci/run`` sets it) a skipped test is a failure: a fresh clone must run every
test. A test skipped while running (``pytest.skip``, ``importorskip`` in a test or fixture,
``skipif``) is reported as failed with its reason; a whole module skipped at collection
(a module-level ``importorskip``) is listed at the end and makes the exit status 1.
"""

from __future__ import annotations

import os
from collections.abc import Generator, Iterator
from typing import Any

import pytest


def _no_skips() -> bool:
    """True under CI (``CI`` set to 1/true/yes): every skip counts as a failure."""
    return os.environ.get("CI", "").strip().lower() in ("1", "true", "yes")


def _reason(report: pytest.CollectReport | pytest.TestReport) -> str:
    longrepr = report.longrepr
    if isinstance(longrepr, tuple) and len(longrepr) == 3:  # (file, line, "Skipped: reason")
        return f"{longrepr[2]} ({longrepr[0]}:{longrepr[1]})"
    return str(longrepr)


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item: pytest.Item, call: pytest.CallInfo[None]) -> Generator[None, Any, None]:
    outcome = yield
    report: pytest.TestReport = outcome.get_result()
    if _no_skips() and report.skipped and not hasattr(report, "wasxfail"):
        report.outcome = "failed"
        report.longrepr = f"skipped under CI=true, where every test must run: {_reason(report)}"


_SKIPPED_MODULES: list[str] = []


def pytest_collectreport(report: pytest.CollectReport) -> None:
    if _no_skips() and report.skipped:
        _SKIPPED_MODULES.append(f"{report.nodeid}: {_reason(report)}")


def pytest_terminal_summary(terminalreporter: Any) -> None:
    if _SKIPPED_MODULES:
        terminalreporter.section("skipped at collection under CI=true (a failure)", red=True)
        for line in _SKIPPED_MODULES:
            terminalreporter.write_line(line)


def pytest_sessionfinish(session: pytest.Session, exitstatus: int) -> None:
    if _SKIPPED_MODULES and exitstatus in (pytest.ExitCode.OK, pytest.ExitCode.NO_TESTS_COLLECTED):
        session.exitstatus = pytest.ExitCode.TESTS_FAILED


@pytest.fixture
def virtual() -> Iterator[Any]:
    """A virtual NAO served over the NAOqi protocol on a free loopback port; stopped afterwards."""
    pytest.importorskip("qi")
    from naoteleop.robots.virtual_nao import VirtualNao

    server = VirtualNao(listen="tcp://127.0.0.1:0")
    server.start()
    try:
        yield server
    finally:
        server.stop()

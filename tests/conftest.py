"""Suite-wide rules: goldens change only on `--regen-goldens`, a skip names a missing system part
(and fails the run where that part is here), no test or subprocess inherits GAZELINK_* settings."""

from __future__ import annotations

import contextlib
import fcntl
import os
import subprocess
import tempfile
from collections.abc import Iterator
from pathlib import Path

import pytest
import zmq

from tests.support import system
from tests.support.goldens import REGEN_HINT
from tests.support.live import HANG_S, clean_env, context_delivers
from tests.support.ports import vacant  # noqa: F401  (a fixture for every test)

GOLDEN = Path(__file__).parent / "golden"

pytest_plugins = ["pytester"]  # tests/test_suite_rules.py runs small suites of its own


def pytest_addoption(parser: pytest.Parser) -> None:
    parser.addoption("--regen-goldens", action="store_true", default=False,
                     help="rewrite the golden files the selected tests compare with (check git diff after)")
    parser.addoption("--zmq-probe-s", type=float, default=HANG_S,
                     help="how long the check after each test waits for a frame through the shared "
                          "ZeroMQ context before calling it silent (a hang guard: a live one takes ms)")


def pytest_configure(config: pytest.Config) -> None:
    # a user's GAZELINK_* settings (ports, layout, backend...) must not reach a test or the CLI
    # subprocesses it starts; a test that wants one sets it itself
    for key in [k for k in os.environ if k.startswith("GAZELINK_")]:
        del os.environ[key]
    if not hasattr(config, "workerinput"):  # an xdist worker's reports reach the controller
        config.pluginmanager.register(SkipAudit(), "gazelink-skip-audit")


class SkipAudit:
    """Counts a run's skips and fails the run on one that hides something: a skip that names no
    missing system part, or names one this machine has. Under xdist it acts in the controller,
    which sees every worker's reports."""

    def __init__(self) -> None:
        self.skips: list[tuple[str, str]] = []  # (test id, reason)

    def bad(self) -> list[str]:
        out = []
        for nodeid, why in self.skips:
            part = system.part_of(why)
            if part is None:
                out.append(f"{nodeid}: a skip must name a missing system part, not: {why}")
            elif system.present(part):
                out.append(f"{nodeid}: skipped for want of {part}, which this machine has: {why}")
        return out

    def pytest_runtest_logreport(self, report: pytest.TestReport) -> None:
        if report.skipped and isinstance(report.longrepr, tuple):
            self.skips.append((report.nodeid, str(report.longrepr[2])))

    def pytest_terminal_summary(self, terminalreporter) -> None:
        parts = sorted({system.part_of(why) or "?" for _, why in self.skips})
        terminalreporter.write_line(f"skips: {len(self.skips)}" + (f" (missing: {', '.join(parts)})" if parts else ""))
        for line in self.bad():
            terminalreporter.write_line(f"skip hiding a failure: {line}", red=True)

    def pytest_sessionfinish(self, session: pytest.Session) -> None:
        if self.bad() and session.exitstatus == pytest.ExitCode.OK:
            session.exitstatus = pytest.ExitCode.TESTS_FAILED


_silent_contexts: set[int] = set()  # ids of shared contexts found silent: blamed once


@pytest.fixture(autouse=True)
def shared_zmq_context_still_delivers(request: pytest.FixtureRequest) -> Iterator[None]:
    """Fails the test that leaves the worker's shared ZeroMQ context silent, rather than the
    dozens after it that would time out on sockets of their own (CI lost two stops to that)."""
    yield
    ctx = zmq.Context._instance
    if ctx is None or ctx.closed or id(ctx) in _silent_contexts:
        return
    if not context_delivers(ctx, request.config.getoption("--zmq-probe-s")):
        _silent_contexts.add(id(ctx))
        pytest.fail("this test left the process's zmq.Context.instance() silent (its I/O thread "
                    "is blocked): every later socket on it would hear nothing", pytrace=False)


@pytest.fixture
def regen_goldens(request: pytest.FixtureRequest) -> bool:
    """True only when the run was asked to rewrite goldens (`--regen-goldens`)."""
    return bool(request.config.getoption("--regen-goldens"))


@pytest.fixture
def golden_bytes(regen_goldens: bool):
    """Compare bytes with a golden file under tests/golden/; `--regen-goldens` rewrites it instead."""

    def check(name: str, data: bytes) -> None:
        path = GOLDEN / name
        if regen_goldens:
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_bytes(data)
        assert path.exists(), f"missing golden file {path}; to create it: {REGEN_HINT}"
        assert data == path.read_bytes(), f"{name} differs from its golden file"

    return check


@contextlib.contextmanager
def _xvfb_turn() -> Iterator[None]:
    """One Xvfb starting or stopping at a time across the workers. An Xvfb picks the lowest free
    display, so one starting while another on the same number shuts down took over :0 and its
    client still failed to open it (beside four busy loops, twice in three runs)."""
    with open(Path(tempfile.gettempdir()) / "gazelink-tests-xvfb.lock", "a") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(lock, fcntl.LOCK_UN)


@pytest.fixture
def xvfb() -> Iterator[str]:
    """A private X server (Xvfb) for window tests; yields its DISPLAY.

    Xvfb picks a free display number itself and writes it to `-displayfd` once it accepts
    connections, so neither a guessed number nor a wait for its socket file is needed.
    """
    system.require("Xvfb")
    read_fd, write_fd = os.pipe()
    with tempfile.TemporaryFile() as log:
        with _xvfb_turn():
            proc = subprocess.Popen(["Xvfb", "-displayfd", str(write_fd), "-screen", "0", "800x600x24",
                                     "-nolisten", "tcp"], stdout=log, stderr=log, pass_fds=(write_fd,), env=clean_env())
            os.close(write_fd)
            with os.fdopen(read_fd) as pipe:
                number = pipe.readline().strip()  # EOF (empty) if Xvfb exits first
        if not number:
            proc.wait()
            log.seek(0)
            pytest.fail(f"Xvfb did not start (exit {proc.returncode}): {log.read().decode(errors='replace')[-500:]}")
        try:
            yield f":{number}"
        finally:
            with _xvfb_turn():
                proc.terminate()
                proc.wait()

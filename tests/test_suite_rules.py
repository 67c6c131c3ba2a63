"""The suite's own rules (tests/conftest.py), on small suites run in-process: a skip must name a
missing system part and fails the run where the part is here; goldens are written only on
`--regen-goldens`; no GAZELINK_* setting reaches a test."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from tests.conftest import SkipAudit
from tests.support import system

SKIPPING = """
import pytest
from tests.support import system

def test_hidden_error():
    pytest.skip("no headless rendering: TypeError: __init__() got an unexpected keyword")

def test_named_part():
    system.require({part!r})

def test_passes():
    pass
"""


def test_an_error_turned_into_a_skip_fails_the_run(pytester):
    pytester.makepyfile(SKIPPING.format(part="EGL"))
    result = pytester.runpytest_inprocess(plugins=[SkipAudit()])
    assert result.ret == pytest.ExitCode.TESTS_FAILED
    result.assert_outcomes(passed=2 if system.present("EGL") else 1, skipped=1 if system.present("EGL") else 2)
    result.stdout.fnmatch_lines(["*skip hiding a failure: *test_hidden_error: a skip must name a missing system part*"])


def test_a_skip_for_a_part_this_machine_has_fails_the_run(pytester, monkeypatch):
    monkeypatch.setitem(system.PARTS, "a test part", (lambda: True, "nothing to install"))
    pytester.makepyfile(SKIPPING.format(part="a test part").replace("def test_hidden_error", "def _not_run"))
    pytester.makepyfile(test_skipper="""
        import pytest
        from tests.support import system

        def test_skips_anyway():
            pytest.skip(system.reason("a test part"))
    """)
    result = pytester.runpytest_inprocess(plugins=[SkipAudit()])
    assert result.ret == pytest.ExitCode.TESTS_FAILED
    result.stdout.fnmatch_lines(["*skipped for want of a test part, which this machine has*"])


def test_a_skip_for_a_missing_part_is_counted_and_passes(pytester, monkeypatch):
    monkeypatch.setitem(system.PARTS, "a moon lander", (lambda: False, "launch one"))
    pytester.makepyfile(SKIPPING.format(part="a moon lander").replace("def test_hidden_error", "def _not_run"))
    result = pytester.runpytest_inprocess(plugins=[SkipAudit()])
    assert result.ret == pytest.ExitCode.OK
    result.assert_outcomes(passed=1, skipped=1)
    result.stdout.fnmatch_lines(["skips: 1 (missing: a moon lander)"])


def test_skip_reasons_name_their_part():
    assert system.part_of("Skipped: " + system.reason("Xvfb")) == "Xvfb"
    assert system.part_of("missing system part: Xvfbx (apt-get)") is None
    assert system.part_of("no headless rendering") is None
    with pytest.raises(KeyError, match="unknown system part"):
        system.reason("a GPU")


def test_no_gazelink_setting_reaches_a_test():
    assert [k for k in os.environ if k.startswith("GAZELINK_")] == []


def test_the_regeneration_variable_of_old_writes_no_golden(pytester, monkeypatch):
    """GAZELINK_REGEN_GOLDEN=1 left in the environment once made every golden test compare a
    file with itself; now only --regen-goldens writes, and a missing golden fails."""
    monkeypatch.setenv("GAZELINK_REGEN_GOLDEN", "1")
    pytester.makepyfile("""
        from pathlib import Path
        from tests.support.goldens import check_image
        import numpy as np

        def test_compare(regen_goldens):
            check_image(Path("golden.png"), np.zeros((4, 4, 3), np.uint8), regen_goldens)
    """)
    pytester.makeconftest("from tests.conftest import regen_goldens, pytest_addoption  # noqa: F401")
    result = pytester.runpytest_inprocess()
    assert result.ret == pytest.ExitCode.TESTS_FAILED
    result.stdout.fnmatch_lines(["*missing golden image golden.png*"])
    assert not (pytester.path / "golden.png").exists()
    assert pytester.runpytest_inprocess("--regen-goldens").ret == pytest.ExitCode.OK
    assert (pytester.path / "golden.png").exists()


def test_the_test_that_silences_the_shared_zmq_context_fails_by_name(pytester, monkeypatch):
    """A blocked I/O thread in `zmq.Context.instance()` once failed 28 later network tests of
    one CI worker and pointed at none of them; the suite's guard fails the test that did it."""
    monkeypatch.setenv("PYTHONPATH", str(Path(__file__).resolve().parents[1]))
    pytester.makeconftest("from tests.conftest import (  # noqa: F401\n"
                          "    pytest_addoption, shared_zmq_context_still_delivers)")
    pytester.makepyfile(test_blocks="""
        import socket
        import zmq

        def test_monitors_into_nowhere():
            listener = socket.socket()
            listener.bind(("127.0.0.1", 0))
            listener.listen(4)
            listener.settimeout(30)  # a hang guard only
            sub = zmq.Context.instance().socket(zmq.SUB)
            sub.setsockopt(zmq.LINGER, 0)
            # a monitor no reader ever connects to: its first event (the I/O thread's, just after
            # it connected) cannot be delivered, and libzmq's blocking send waits for good
            sub.monitor("inproc://nobody-reads-this", zmq.EVENT_ALL)
            sub.connect(f"tcp://127.0.0.1:{listener.getsockname()[1]}")
            listener.accept()[0].close()

        def test_needs_no_zmq():
            pass
    """)
    result = pytester.runpytest_subprocess("-p", "no:cacheprovider", "--zmq-probe-s=5")
    result.stdout.fnmatch_lines(["*ERROR at teardown of test_monitors_into_nowhere*",
                                 "*left the process's zmq.Context.instance() silent*"])
    result.assert_outcomes(passed=2, errors=1)  # the test after it is not blamed

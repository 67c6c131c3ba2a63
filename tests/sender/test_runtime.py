"""sender.runtime: after `settle`, start-up's objects are out of the collector's reach and the
frames' garbage is still collected. Each case runs in a fresh interpreter: the setting is
process-wide and must not leak into the test session."""

from __future__ import annotations

import json
import subprocess
import sys

PROBE = """
import gc, json, sys
import numpy as np
from gazelink.sender import runtime
from gazelink.sender.landmarks import LandmarkConfig
if sys.argv[1] == "settle":
    runtime.settle()
oldest = len(gc.get_objects(generation=2))  # what a full collection would walk
# a frame's worth of garbage with a reference cycle: only the collector can free it
class Node:
    pass
a, b = Node(), Node()
a.other, b.other = b, a
del a, b
print(json.dumps({"frozen": gc.get_freeze_count(), "oldest": oldest, "collected": gc.collect()}))
"""


def _probe(mode: str) -> dict:
    out = subprocess.run([sys.executable, "-c", PROBE, mode], check=True, capture_output=True, text=True)
    return json.loads(out.stdout)


def test_settle_takes_start_ups_objects_out_of_the_collectors_reach():
    plain, settled = _probe("plain"), _probe("settle")
    assert plain["frozen"] == 0 and plain["oldest"] > 10_000  # numpy's and gazelink's modules at least
    assert settled["frozen"] > 10_000
    assert settled["oldest"] < plain["oldest"] / 20


def test_garbage_made_after_settle_is_still_collected():
    assert _probe("settle")["collected"] >= 2  # the two nodes of the cycle (and their dicts)

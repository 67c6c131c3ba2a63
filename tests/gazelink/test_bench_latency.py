import json
import subprocess
import sys

import pytest

from gazelink.commands.bench_latency import STAGES, analyse, overlaps, soak_summary
from tests.support import system
from tests.support.live import clean_env

MS = 1_000_000


def test_stages_are_joined_by_sequence_and_corrected_for_the_clock_offset():
    offset = 5_000 * MS  # the sender's clock is 5 s ahead of the receiver's
    sender = {"rows": [(i, offset + i * 33 * MS, offset + i * 33 * MS + 4 * MS, offset + i * 33 * MS + 4 * MS + 50_000,
                        offset + i * 33 * MS + 4 * MS + 100_000) for i in range(10)]}
    receiver = {"rows": [(i, i * 33 * MS + 4 * MS + 400_000, i * 33 * MS + 5 * MS,
                                               i * 33 * MS + 11 * MS, i * 33 * MS + 12 * MS) for i in range(0, 10, 2)]}
    result = analyse(sender, receiver, offset)
    assert result["samples_sent"] == 10 and result["samples_rendered"] == 5
    assert result["estimate"]["p50"] == pytest.approx(4.0)
    assert result["encode"]["p50"] == pytest.approx(0.05)
    assert result["transport"]["p50"] == pytest.approx(0.3)
    assert result["render"]["p50"] == pytest.approx(6.0)
    assert result["read_back"]["p50"] == pytest.approx(1.0)
    assert result["end_to_end"]["p50"] == pytest.approx(11.0)  # to the frame rendered
    assert result["end_to_end_read_back"]["p50"] == pytest.approx(12.0)


def test_overlaps_split_renders_by_the_senders_work_beside_them_and_samples_by_a_collection_in_their_path():
    # ten samples 33 ms apart: each frame at t, received at t + 5, animated t + 6, drawn t + 6 + r
    frames = [i * 33 * MS for i in range(10)]
    sender = {"rows": [(i, t, t + 4 * MS, t + 4 * MS, t + 4 * MS) for i, t in enumerate(frames)],
              # the sender busy during the renders of samples 2 and 5 (and between frames elsewhere)
              "busy": [(frames[2] + 7 * MS, frames[2] + 9 * MS), (frames[3] + 20 * MS, frames[3] + 25 * MS),
                       (frames[5] + 5 * MS, frames[5] + 30 * MS)],
              "gc": [(frames[7] + 1 * MS, frames[7] + 2 * MS)]}
    render = {i: (9 if i in (2, 5) else 3) * MS for i in range(10)}
    receiver = {"rows": [(i, t + 5 * MS, t + 6 * MS, t + 6 * MS + render[i], t + 7 * MS + render[i])
                         for i, t in enumerate(frames)],
                "gc": [(frames[8] + 20 * MS, frames[8] + 21 * MS)]}  # after sample 8 was drawn: not in its path
    result = overlaps(sender, receiver)
    assert result["render_ms"]["sender_busy"]["n"] == 2 and result["render_ms"]["sender_busy"]["p50"] == 9.0
    assert result["render_ms"]["sender_quiet"]["n"] == 8 and result["render_ms"]["sender_quiet"]["max"] == 3.0
    assert result["end_to_end_ms"]["gc_in_path"]["n"] == 1  # sample 7's
    assert result["end_to_end_ms"]["gc_in_path"]["p50"] == 9.0
    assert result["gc_ms"]["receiver"]["max"] == 1.0 and result["sender_busy_ms"]["max"] == 25.0
    # the slowest 5 % (samples 2 and 5, 6 ms longer renders): the render's excess, no other stage's
    assert result["tail_excess_ms"]["render"] == 6.0
    assert result["tail_excess_ms"]["estimate"] == result["tail_excess_ms"]["transport"] == 0.0


def test_soak_summary_compares_first_and_last_minute():
    joined = [(t * 16 * MS, 5.0 + (t * 16 * MS) / (60_000 * MS)) for t in range(3 * 3750)]
    summary = soak_summary(joined, [(0, 100.0), (40, 101.0), (170, 101.5)], [(40, 200.0), (170, 200.0)])
    assert summary["p99_first_minute_ms"] < summary["p99_last_minute_ms"]
    assert summary["rss_mb"]["sender"] == {"after_30s": 101.0, "end": 101.5}


def test_a_short_real_run_measures_every_stage(tmp_path):
    # 8 s, not 3: the bench starts its clock before its receiver has joined, and beside a CPU hog
    # a 3 s run rendered 7 samples (the bench should wait for its receiver: the loops engineer's)
    run = subprocess.run([sys.executable, "-m", "gazelink", "bench", "latency", "--duration", "8", "--width", "320",
                          "--height", "180", "--out", str(tmp_path)], capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stdout[-2000:] + run.stderr[-2000:]
    result = json.loads((tmp_path / "latency.json").read_text())
    stages = result["stages"]
    for stage in (*STAGES, "end_to_end", "end_to_end_read_back"):
        assert stages[stage]["n"] > 10
    # each sample's end to end is the sum of its stages (none negative), so its median is at
    # least each stage's median, and reading the frame back comes after rendering it
    for stage in ("estimate", "transport", "render", "read_back"):
        assert 0 < stages[stage]["p50"] <= stages[stage]["p99"], stage
    for stage in STAGES:
        assert 0 <= stages[stage]["p50"] <= stages["end_to_end_read_back"]["p50"], stage
    for stage in ("estimate", "transport", "render"):
        assert stages[stage]["p50"] <= stages["end_to_end"]["p50"], stage
    assert stages["end_to_end"]["p50"] < stages["end_to_end_read_back"]["p50"]
    assert result["wire_bytes_per_gaze_sample"] < 120
    assert (tmp_path / "latency.png").stat().st_size > 10_000


def test_impairment_says_how_it_is_done(tmp_path):
    # The bench still probes netem with `tc qdisc add dev lo root` (the loops engineer removes
    # that path for the user-space relay alone): run as root, that would change the host's
    # loopback, so the bench runs in a network namespace of its own (a fresh `lo`, brought up).
    system.require("a network namespace")
    bench = [sys.executable, "-m", "gazelink", "bench", "latency", "--duration", "8", "--width", "320",
             "--height", "180", "--delay-ms", "20", "--out", str(tmp_path)]
    run = subprocess.run(["unshare", "--net", "sh", "-c", 'ip link set lo up && exec "$@"', "sh", *bench],
                         capture_output=True, text=True, timeout=300, env=clean_env())
    assert run.returncode == 0, run.stderr[-2000:]
    assert "user-space relay" in run.stdout  # never the host's own network (no tc qdisc)
    result = json.loads((tmp_path / "latency.json").read_text())
    assert result["stages"]["transport"]["p50"] >= 18.0  # the added delay shows up in transport

"""The whole product on one machine: `gazelink demo` as a user runs it."""

import json
import subprocess
import sys

import cv2
import numpy as np
import pytest

from gazelink.commands.demo import classify
from tests.support.live import kept_pace, stream_floor


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    out = tmp_path_factory.mktemp("demo")
    run = subprocess.run([sys.executable, "-m", "gazelink", "demo", "--out", str(out), "--duration", "6"],
                         capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stdout + run.stderr
    return out, run.stdout


def test_demo_prints_progress_and_where_the_outputs_are(demo):
    out, stdout = demo
    assert "demo:" in stdout and str(out / "summary.json") in stdout and "contact_sheet.png" in stdout
    lines = stdout.strip().splitlines()
    assert lines[-1] == f"report:        {out / 'index.html'}"  # the page to open, last
    progress = [line for line in lines if line.startswith("demo: ") and " / " in line]
    assert len(progress) == len(set(progress)), progress  # the last progress line once


def test_summary_has_no_decode_errors_and_latency_figures(demo):
    out, _ = demo
    summary = json.loads((out / "summary.json").read_text())
    for site in ("a", "b"):
        info = summary["sites"][site]
        assert info["decode_errors"] == 0
        # the 6 s at 30 Hz send 180: a receiver that kept pace took most; one a loaded machine
        # slowed, fewer and newer (stream_floor)
        got = info["received_from_others"]["gaze"]
        assert got >= stream_floor(info, 120), info
        assert info["blink_events_received"] >= 1 and info["missed_blinks"] == 0  # events are never conflated
        lat = info["one_way_latency_ms"]
        # on one machine, clock-corrected: every sample arrives after it was captured, within
        # a second even on a loaded machine (a wrong offset would put it seconds off)
        assert 0 < lat["n"] <= got and 0 < lat["p50"] <= lat["p99"] < 1000.0


def test_videos_play_and_show_contact_looking_away_and_blinks(demo):
    out, _ = demo
    for site in ("a", "b"):
        cap = cv2.VideoCapture(str(out / f"site-{site}.webm"))
        frames = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
        assert abs(frames - 6 * 30) <= 3
        timeline = [json.loads(line) for line in (out / f"timeline-{site}.jsonl").read_text().splitlines()]
        kinds = [classify(e) for e in timeline]
        assert {"contact", "away"} <= set(kinds)
        # a blink closes the lids for a few frames: a receiver that kept pace drew them; one a
        # loaded machine slowed may have drawn none of them (its blinks are still counted above)
        info = json.loads((out / "summary.json").read_text())["sites"][site]
        if kept_pace(info):
            assert "blink" in kinds
        contact = next(e for e, k in zip(timeline, kinds, strict=True) if k == "contact")
        start = timeline.index(contact)
        away = next(e for e, k in zip(timeline[start:], kinds[start:], strict=True) if k == "away")
        images = []
        for entry in (contact, away):
            cap.set(cv2.CAP_PROP_POS_FRAMES, round(entry["t"] * 30))
            ok, img = cap.read()
            assert ok
            images.append(img.astype(float))
        cap.release()
        diff = np.abs(images[0] - images[1]).sum(axis=2)
        h, w = diff.shape
        eyes_band = diff[int(h * 0.25):int(h * 0.55), int(w * 0.35):int(w * 0.65)]
        assert eyes_band.max() > 60  # the eyes moved ...
        assert np.median(diff) < 10  # ... while the room stayed put


def test_contact_sheet_and_recording_are_written(demo):
    out, _ = demo
    sheet = cv2.imread(str(out / "contact_sheet.png"))
    assert sheet is not None and sheet.shape[0] >= 360
    from gazelink.protocol.recording import RecordingReader

    frames = list(RecordingReader(out / "session.gzr"))
    assert len(frames) > 500


def test_demo_refuses_to_overwrite_without_force(demo):
    out, _ = demo
    run = subprocess.run([sys.executable, "-m", "gazelink", "demo", "--out", str(out), "--duration", "2"],
                         capture_output=True, text=True, timeout=60)
    assert run.returncode == 2 and "--force" in run.stderr and "Traceback" not in run.stderr


def test_three_sites_meet_at_a_proxy_and_see_whom_the_others_look_at(tmp_path):
    # 9 s: a scripted participant never looks at the same site twice in a row, so each site is
    # looked at by each other within 7.5 s (away 2 + a look elsewhere 3.5 + away 2) of any moment,
    # however late its receiver starts on a loaded machine
    run = subprocess.run([sys.executable, "-m", "gazelink", "demo", "--sites", "3", "--out", str(tmp_path),
                          "--duration", "9"], capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stdout + run.stderr
    assert "through a proxy" in run.stdout
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert set(summary["sites"]) == {"a", "b", "c"}
    seen_pairs = set()
    for site in ("a", "b", "c"):
        info = summary["sites"][site]
        # from two sites, 540 sent in 9 s (conflated: stream_floor)
        assert info["decode_errors"] == 0 and info["received_from_others"]["gaze"] >= stream_floor(info, 360), info
        for line in (tmp_path / f"timeline-{site}.jsonl").read_text().splitlines():
            for other, av in json.loads(line)["avatars"].items():
                if av["looking_at"]:
                    seen_pairs.add((site, other, av["looking_at"]))
    # at each site someone looks at the viewer, and a third party's gaze at another is visible
    assert {s for s, _, who in seen_pairs if who == "you"} == {"a", "b", "c"}
    assert any(who not in ("you", "") for _, _, who in seen_pairs)

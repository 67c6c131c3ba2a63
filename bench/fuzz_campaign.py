"""A long fuzz campaign (issue 14): mutated frames through the decoder and a receiver's session,
mutated recordings through every reader. Counts every outcome; a crash is any exception other
than the reader's own named error; a non-finite value accepted is a NaN or ±∞ that got past a
decoder into a packet, a record or an avatar's state.

    .venv/bin/python bench/fuzz_campaign.py [--frames 1000000] [--recordings 3000] [--seed 1]
        [--out bench/results/fuzz_campaign.json]

Seeded and reproducible; every crash is kept (its input as hex) in the JSON. The property tests
(tests/**/test_properties_*.py) run the same mutations a few dozen times per suite run."""

from __future__ import annotations

import argparse
import heapq
import json
import logging
import math
import platform
import random
import sys
import tempfile
import time
import traceback
from collections import Counter
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # tests.support, when run as a script

from gazelink.csv_io import ExportCounts, rows_from_records  # noqa: E402
from gazelink.models.avatar import build_default_avatar  # noqa: E402
from gazelink.protocol import codec  # noqa: E402
from gazelink.protocol.layout import load_layout  # noqa: E402
from gazelink.protocol.messages import BlinkEvent, Eyes, GazeState, HeadPose, Hello, TrackingState  # noqa: E402
from gazelink.protocol.recording import RecordingError, RecordingReader, RecordingWriter  # noqa: E402
from gazelink.receiver import animation  # noqa: E402
from gazelink.receiver.session import Session  # noqa: E402
from gazelink.sender.sources import ReplaySource  # noqa: E402
from tests.support.fuzz import all_finite, mutate  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
MS = 1_000_000
S = 1_000_000_000
MAX_CRASHES_KEPT = 20


def seed_frames(rng: random.Random) -> list[bytes]:
    """Real frames of every kind from both sites, some at the edges of their ranges."""
    out = [p.read_bytes() for p in (ROOT / "tests" / "golden" / "wire").glob("frame_*.bin")]
    for site, seat in (("a", "south"), ("b", "north")):
        out.append(codec.encode_frame(site, Hello(site, f"Site {site.upper()}", 1, seat), 0, 0))
        for i in range(20):
            fix = (rng.uniform(-100, 100), rng.uniform(-100, 100), rng.uniform(-100, 100)) if i % 5 == 0 else \
                (rng.uniform(-1, 1), 1.2, rng.uniform(-1, 1))
            g = GazeState(fix, rng.random(), rng.random(), rng.random(), TrackingState(i % 4),
                          rng.choice(["", "a", "b"]), rng.choice([0, i, 2**32 - 1]))
            out.append(codec.encode_frame(site, g, i, rng.randrange(2**63)))
            q = np.array([rng.gauss(0, 1) for _ in range(4)])
            q /= np.linalg.norm(q)
            out.append(codec.encode_frame(site, HeadPose((0.0, 1.2, 0.35 * (1 if site == "a" else -1)),
                                                         tuple(float(v) for v in q)), i, i))
            out.append(codec.encode_frame(site, BlinkEvent(rng.randrange(2**63), rng.randrange(5 * S + 1),
                                                           Eyes(1 + i % 3), rng.randrange(2**32)), i, i))
    return out


def frame_campaign(n: int, rng: random.Random) -> dict[str, object]:
    layout, model = load_layout(), build_default_avatar()
    seeds = seed_frames(rng)
    viewer = np.asarray(layout.site("a").seat.eyes)
    outcomes: Counter[str] = Counter()
    crashes: list[dict[str, str]] = []
    nonfinite = 0
    nonfinite_cases: list[dict[str, str]] = []
    recent: list[bytes] = []  # the frames since the last check, kept when a check fails
    slowest: list[tuple[int, bytes]] = []  # the 16 slowest decodes by wall time, re-timed at the end
    session, now = Session(layout, "a", model), 0
    t_start = time.perf_counter()
    for i in range(n):
        data = mutate(rng.choice(seeds), rng) if i % 10 else rng.choice(seeds)  # a tenth unmutated
        t0 = time.perf_counter_ns()
        try:
            frame = codec.decode_frame(data)
            outcome = "accepted"
        except codec.DecodeError as exc:
            frame, outcome = None, exc.code
        except Exception as exc:  # noqa: BLE001 - a crash is what we are counting
            frame, outcome = None, "crash"
            if len(crashes) < MAX_CRASHES_KEPT:
                crashes.append({"where": "decode", "input": data.hex(), "error": repr(exc)})
        dt = time.perf_counter_ns() - t0
        if len(slowest) < 16:
            heapq.heappush(slowest, (dt, data))
        elif dt > slowest[0][0]:
            heapq.heapreplace(slowest, (dt, data))
        outcomes[outcome] += 1
        if frame is not None and not all_finite(frame.packet.body):
            nonfinite += 1
            if len(nonfinite_cases) < MAX_CRASHES_KEPT:
                nonfinite_cases.append({"where": "decoder", "input": data.hex()})
        recent.append(data)
        now += rng.randrange(0, 40 * MS)
        try:
            session.handle(data, now)
            if i % 50 == 0:
                items = session.step(now, viewer)
                bad = [] if all(np.all(np.isfinite(it.model)) and all(math.isfinite(w) for w in it.morph)
                                for it in items) else ["draw items"]
                for site, st in session.avatars.items():
                    if not all_finite((st.fixation, st.head_position, st.head_rotation)):
                        bad.append(f"avatar {site} state")
                    if len(st.blinks) > animation.MAX_QUEUED_BLINKS:
                        bad.append(f"avatar {site} blink queue")
                if bad:
                    nonfinite += 1
                    if len(nonfinite_cases) < MAX_CRASHES_KEPT:
                        nonfinite_cases.append({"where": "session: " + ", ".join(bad), "frame_index": str(i),
                                                "frames_since_last_check": [f.hex() for f in recent]})  # type: ignore[dict-item]
                    session = Session(layout, "a", model)  # a fresh one, so one fault is counted once
                recent = []
        except Exception:  # noqa: BLE001
            outcomes["session_crash"] += 1
            if len(crashes) < MAX_CRASHES_KEPT:
                crashes.append({"where": "session", "input": data.hex(), "error": traceback.format_exc(limit=3)})
            session = Session(layout, "a", model)
        if i % 20_000 == 19_999:  # a fresh receiver now and then, as after a restart
            session = Session(layout, "a", model)
    seconds = time.perf_counter() - t_start
    # A wall-clock maximum on a shared machine is mostly preemption: re-time the slowest inputs
    # (best of 200 runs each) to find the slowest decode itself.
    retimed = []
    for wall, data in slowest:
        best = min(_time_decode(data) for _ in range(200))
        retimed.append((best, wall, data))
    best, wall, data = max(retimed)
    return {"frames": n, "outcomes": dict(outcomes), "crashes": crashes, "nonfinite_accepted": nonfinite,
            "nonfinite_cases": nonfinite_cases,
            "slowest_decode_ms": round(best / 1e6, 4), "slowest_decode_input": data.hex(),
            "slowest_decode_wall_ms_as_seen": round(max(w for w, _ in slowest) / 1e6, 3),
            "seconds": round(seconds, 1)}


def _time_decode(data: bytes) -> int:
    t0 = time.perf_counter_ns()
    try:
        codec.decode_frame(data)
    except codec.DecodeError:
        pass
    return time.perf_counter_ns() - t0


def _seed_recording(path: Path, rng: random.Random) -> None:
    frames = seed_frames(rng)
    w = RecordingWriter(path, {"tool": "fuzz", "layout_toml": load_layout().text, "endpoints": []})
    for i in range(300):  # 3 s: several index spans
        t = 10 * S + i * 10 * MS
        w.write(frames[i % len(frames)], t)
    w.close()


def _read_all(path: Path, counts: Counter[str]) -> int:
    """Every reader over one file; returns how many non-finite values got through."""
    nonfinite = 0
    try:
        reader = RecordingReader(path)
    except RecordingError:
        counts["header_refused"] += 1
        return 0
    for name, make in (("read", lambda: reader.frames()), ("seek", lambda: reader.seek(11 * S)),
                       ("seek_end", lambda: reader.seek(2**62))):
        try:
            for rec in make():
                if not math.isfinite(rec.recv_ns):
                    nonfinite += 1
            counts[f"{name}_clean"] += 1
        except RecordingError:
            counts[f"{name}_stopped_named"] += 1
    reader.index()
    try:  # gazelink export
        for row in rows_from_records(reader.frames(), ExportCounts()):
            nonfinite += any(v in ("nan", "inf", "-inf") for v in row.values())
        counts["export_clean"] += 1
    except RecordingError:
        counts["export_stopped_named"] += 1
    try:  # gazelink send --replay
        src = ReplaySource(path, 0, site_id="a")
        counts["send_replay_ok" if src.stopped_early is None else "send_replay_stopped_named"] += 1
    except (RecordingError, ValueError):
        counts["send_replay_refused_named"] += 1
    return nonfinite


def recording_campaign(n: int, rng: random.Random) -> dict[str, object]:
    counts: Counter[str] = Counter()
    crashes: list[dict[str, str]] = []
    nonfinite = 0
    t_start = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="gazelink-fuzz-") as d:
        base_path = Path(d) / "base.gzr"
        _seed_recording(base_path, rng)
        bases = [base_path.read_bytes()] + [(ROOT / "tests" / "golden" / "recording" / f).read_bytes()
                                            for f in ("small_v1.gzr", "small_v2.gzr")]
        path = Path(d) / "m.gzr"
        slowest = (0.0, 0)
        for i in range(n):
            data = mutate(rng.choice(bases), rng, rng.randint(1, 8))
            path.write_bytes(data)
            t0 = time.perf_counter()
            try:
                nonfinite += _read_all(path, counts)
            except Exception:  # noqa: BLE001
                counts["crash"] += 1
                if len(crashes) < MAX_CRASHES_KEPT:
                    crashes.append({"where": "recording", "input_len": str(len(data)),
                                    "error": traceback.format_exc(limit=4)})
            slowest = max(slowest, (time.perf_counter() - t0, i))
    return {"recordings": n, "outcomes": dict(counts), "crashes": crashes, "nonfinite_accepted": nonfinite,
            "slowest_file_ms": round(slowest[0] * 1e3, 2), "seconds": round(time.perf_counter() - t_start, 1)}


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--frames", type=int, default=1_000_000)
    p.add_argument("--recordings", type=int, default=3000)
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--out", default=str(ROOT / "bench" / "results" / "fuzz_campaign.json"))
    args = p.parse_args()
    logging.getLogger("gazelink").setLevel(logging.ERROR)  # the drops are counted here, not logged
    rng = random.Random(args.seed)
    result = {"seed": args.seed,
              "machine": f"{platform.processor() or platform.machine()}, {platform.python_version()}",
              "started_unix": time.time()}
    result["wire"] = frame_campaign(args.frames, rng)
    result["recordings"] = recording_campaign(args.recordings, rng)
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(result, indent=2) + "\n")
    w, r = result["wire"], result["recordings"]
    print(f"frames {w['frames']}: crashes {len(w['crashes'])}, non-finite accepted {w['nonfinite_accepted']}, "
          f"slowest decode {w['slowest_decode_ms']} ms; recordings {r['recordings']}: crashes {len(r['crashes'])}")
    return 0 if not w["crashes"] and not r["crashes"] and not w["nonfinite_accepted"] else 1


if __name__ == "__main__":
    raise SystemExit(main())

"""Where one frame of the sender's pipeline goes: cProfile over the moving astronaut clip, one
process pinned to one CPU, set up as the one-core peers bench sets it up (bench/peers/gazelink_worker.py).

    .venv/bin/python bench/profile_sender.py [--frames 600] [--cpu N] [--top 40]
        [--out bench/results/profile_sender-avx2.json]

A first pass warms everything; the second runs under cProfile. Reported: per function its own
(tottime) and cumulative time per frame in µs, the top `--top` by own time, and that time grouped
into the networks (the inference backends' calls) and the glue around them (OpenCV, numpy, our
Python), with the machine and the load average (the profiler's own overhead inflates the Python
share: compare shares, not absolute times, with other benches).
"""

from __future__ import annotations

import argparse
import cProfile
import json
import os
import pstats
import sys
from pathlib import Path

import bench_io  # noqa: E402  (first: it sets the numeric libraries' threads before they load)

HERE, ROOT = bench_io.prepare()

from gazelink import machine  # noqa: E402


def kind(path: str, name: str) -> str:
    """Which part of the frame a profiled function belongs to."""
    if "openvino" in path or "onnxruntime" in path or "infer" in name and path == "~":
        return "networks"
    if "cv2" in path or name.startswith("<built-in method cv2.") or "cv2" in name:
        return "opencv"
    if "numpy" in path or "numpy" in name:
        return "numpy"
    if "gazelink" in path or "/sender/" in path or "/protocol/" in path:
        return "gazelink python"
    return "other python / builtins"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", type=int, default=600)
    ap.add_argument("--cpu", type=int, default=None)
    ap.add_argument("--top", type=int, default=40)
    ap.add_argument("--out", type=Path, default=ROOT / "bench/results/profile_sender-avx2.json")
    args = ap.parse_args(argv)
    cpu = bench_io.pin_one_cpu(args.cpu)
    load_start = os.getloadavg()

    import bench_landmarks
    import make_test_clips as sets
    from gazelink.protocol.layout import load_layout
    from gazelink.sender.estimator import GazeEstimator
    from gazelink.sender.inference import parallel_threads
    from gazelink.sender.landmarks import load_landmarker
    from gazelink.sender.runtime import settle

    frames = bench_landmarks.make_clip(args.frames)[0]
    landmarker = load_landmarker("auto", iris_threads=parallel_threads())
    settle()
    period = round(1e9 / sets.FPS)
    profiler = cProfile.Profile()
    t = 0
    for k in range(2):
        estimator = GazeEstimator(landmarker, sets.CAMERA, load_layout(), sets.SITE)
        if k == 1:
            profiler.enable()
        for frame in frames:
            estimator.process(frame, t)
            t += period
    profiler.disable()
    stats = pstats.Stats(profiler)
    n = len(frames)
    rows = []
    for (path, line, name), (_cc, calls, tt, ct, _callers) in stats.stats.items():  # type: ignore[attr-defined]
        rows.append({"function": f"{Path(path).name}:{line}({name})" if path != "~" else name,
                     "kind": kind(path, name), "calls_per_frame": round(calls / n, 2),
                     "own_us_per_frame": round(tt / n * 1e6, 1), "cumulative_us_per_frame": round(ct / n * 1e6, 1)})
    rows.sort(key=lambda r: -r["own_us_per_frame"])
    total = sum(r["own_us_per_frame"] for r in rows)
    by_kind: dict[str, float] = {}
    for r in rows:
        by_kind[r["kind"]] = by_kind.get(r["kind"], 0.0) + r["own_us_per_frame"]
    ours = sorted((r for r in rows if r["kind"] == "gazelink python"), key=lambda r: -r["cumulative_us_per_frame"])
    result = {"machine": machine.describe(), "pinned_cpu": cpu, "frames": n, "clip": "moving astronaut 640x480",
              "load_average_1_5_15_start": [round(x, 2) for x in load_start],
              "load_average_1_5_15_end": [round(x, 2) for x in os.getloadavg()],
              "profiled_us_per_frame": round(total, 1),
              "own_time_by_kind_us_per_frame": {k: round(v, 1)
                                                for k, v in sorted(by_kind.items(), key=lambda x: -x[1])},
              "top_own_time": rows[:args.top],
              "gazelink_functions_by_cumulative": ours[:args.top]}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=1) + "\n")
    print(f"{total:.0f} µs a frame profiled (load {load_start[0]:.1f} → {os.getloadavg()[0]:.1f}):",
          {k: round(v) for k, v in result["own_time_by_kind_us_per_frame"].items()})
    for r in rows[:args.top]:
        print(f"{r['own_us_per_frame']:8.1f} {r['cumulative_us_per_frame']:8.1f} {r['calls_per_frame']:6.2f}  "
              f"{r['kind']:16s} {r['function']}")
    print("ours by cumulative:")
    for r in ours[:args.top]:
        print(f"{r['own_us_per_frame']:8.1f} {r['cumulative_us_per_frame']:8.1f} {r['calls_per_frame']:6.2f}  "
              f"{r['function']}")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

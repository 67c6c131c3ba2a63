"""The limbus refinement of both eyes: one pass for the two (`sender.limbus.refine_irises`) against
one eye at a time, as a git revision's `refine_iris` did it (default: the commit before the
one-pass change), on the eyes the shipped models find in the moving astronaut clip, interleaved
round by round in one process pinned to one CPU; process CPU time per frame (both eyes). Every
frame's two results are checked identical to the revision's, bit for bit.

    .venv/bin/python bench/bench_limbus_pairs.py [--frames 300] [--rounds 7] [--rev f474adf]
        [--out bench/results/limbus_pairs-avx2.json]
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import bench_io  # noqa: E402  (first: it sets the numeric libraries' threads before they load)

HERE, ROOT = bench_io.prepare()

import numpy as np  # noqa: E402

from gazelink import machine  # noqa: E402


def revision_module(rev: str, tmp: Path):  # noqa: ANN201
    """sender/limbus.py as it was at `rev`, imported on its own (it imports only numpy and cv2)."""
    path = tmp / "limbus_rev.py"
    path.write_text(subprocess.run(["git", "show", f"{rev}:sender/limbus.py"], cwd=ROOT, check=True,
                                   capture_output=True, text=True).stdout)
    spec = importlib.util.spec_from_file_location("limbus_rev", path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules["limbus_rev"] = module  # its dataclass looks its module up
    spec.loader.exec_module(module)
    return module


def same(a, b) -> bool:  # noqa: ANN001
    if a is None or b is None:
        return a is None and b is None
    return bool(np.array_equal(a.centre, b.centre)) and (a.radius, a.points, a.rms_px) == (b.radius, b.points, b.rms_px)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--rounds", type=int, default=7)
    ap.add_argument("--rev", default="f474adf", help="the revision whose refine_iris runs one eye at a time")
    ap.add_argument("--cpu", type=int, default=None)
    ap.add_argument("--out", type=Path, default=ROOT / "bench/results/limbus_pairs-avx2.json")
    args = ap.parse_args(argv)
    if args.frames < 10 or args.rounds < 1:
        ap.error("--frames ≥ 10, --rounds ≥ 1")
    cpu = bench_io.pin_one_cpu(args.cpu)
    load_start = os.getloadavg()

    import bench_landmarks
    from gazelink.sender.landmarks import load_landmarker
    from gazelink.sender.limbus import refine_iris, refine_irises

    frames, _ = bench_landmarks.make_clip(args.frames)
    lmk = load_landmarker("auto")
    cases, prev = [], None
    for frame in frames:
        prev = lmk.estimate(frame, prev)
        face = prev.face
        if face is not None and face.left_eye is not None and face.right_eye is not None:
            cases.append((frame, [(e.iris_center, e.iris_radius, e.lid_contour[:, :2])
                                  for e in (face.left_eye, face.right_eye)]))
    with tempfile.TemporaryDirectory(prefix="gazelink-limbus-") as tmp:
        old = revision_module(args.rev, Path(tmp))
        identical = all(same(a, b) for frame, eyes in cases
                        for a, b in zip(refine_irises(frame, eyes), [old.refine_iris(frame, *e) for e in eyes],
                                        strict=True))

        def one_at_a_time_rev() -> None:
            for frame, eyes in cases:
                for eye in eyes:
                    old.refine_iris(frame, *eye)

        def one_at_a_time_now() -> None:
            for frame, eyes in cases:
                for eye in eyes:
                    refine_iris(frame, *eye)

        def one_pass() -> None:
            for frame, eyes in cases:
                refine_irises(frame, eyes)

        variants = {f"one eye at a time ({args.rev})": one_at_a_time_rev,
                    "one eye at a time (refine_iris now)": one_at_a_time_now, "both in one pass": one_pass}
        times: dict[str, list[float]] = {name: [] for name in variants}
        one_pass()  # warm: caches, the lru'd ray tables
        for k in range(args.rounds):
            order = list(variants)[k % 3:] + list(variants)[:k % 3]
            for name in order:
                t0 = time.process_time_ns()
                variants[name]()
                times[name].append((time.process_time_ns() - t0) / len(cases) / 1e3)
        base = f"one eye at a time ({args.rev})"
        ratios = [b / a for a, b in zip(times[base], times["both in one pass"], strict=True)]
        result = {"machine": machine.describe(), "cpu": cpu, "frames": len(cases), "rounds": args.rounds,
                  "clip": "moving astronaut 640x480", "revision": args.rev, "identical": identical,
                  "load_average_start": [round(x, 2) for x in load_start],
                  "load_average_end": [round(x, 2) for x in os.getloadavg()],
                  "cpu_us_per_frame_both_eyes": {n: [round(t, 1) for t in ts] for n, ts in times.items()},
                  "median_us": {n: round(float(np.median(ts)), 1) for n, ts in times.items()},
                  "one_pass_over_revision_ratio": [round(r, 3) for r in ratios],
                  "median_ratio": round(float(np.median(ratios)), 3)}
    print(result["median_us"], "ratio", result["median_ratio"], "identical", identical)
    bench_io.write_result(args.out, result)
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""The head-pose stage alone, this tree's against another revision's, interleaved pass by pass on
the same landmarks (the moving astronaut clip's, from this tree's landmark stage), one pinned CPU.

    .venv/bin/python bench/bench_head_pose.py --before REV [--frames 300] [--passes 7] [--cpu N]
        [--out bench/results/head_pose_ab-avx2.json]

REV's sender/head_pose.py is loaded as a module of its own beside this tree's; each pass times
`HeadPoseEstimator.estimate` over every frame's landmarks in process CPU time (a fresh estimator
per pass, so the warm start starts cold as on a first frame). Also reports the largest difference
between the two versions' rotations and translations.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

from gazelink import machine  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--before", required=True)
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--passes", type=int, default=7)
    ap.add_argument("--cpu", type=int, default=None)
    ap.add_argument("--out", type=Path, default=ROOT / "bench/results/head_pose_ab-avx2.json")
    args = ap.parse_args(argv)
    cpu = args.cpu if args.cpu is not None else max(os.sched_getaffinity(0))
    os.sched_setaffinity(0, {cpu})
    text = subprocess.run(["git", "-C", str(ROOT), "show", f"{args.before}:sender/head_pose.py"], check=True,
                          capture_output=True, text=True).stdout
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "before_head_pose.py"
        path.write_text(text)
        spec = importlib.util.spec_from_file_location("before_head_pose", path)
        assert spec is not None and spec.loader is not None
        before = importlib.util.module_from_spec(spec)
        sys.modules["before_head_pose"] = before  # dataclasses look their module up
        spec.loader.exec_module(before)
    import bench_landmarks
    import make_test_clips as sets
    from gazelink.protocol.layout import load_layout
    from gazelink.sender import head_pose as after
    from gazelink.sender.estimator import GazeEstimator
    from gazelink.sender.landmarks import load_landmarker

    est = GazeEstimator(load_landmarker("auto"), sets.CAMERA, load_layout(), sets.SITE)
    lms = [r.landmarks.face.landmarks for r in (est.process(f, i * 33_333_333)
                                                 for i, f in enumerate(bench_landmarks.make_clip(args.frames)[0]))
           if r.landmarks.face is not None]
    site = load_layout().site(sets.SITE)
    versions = {args.before: before, "this tree": after}
    us: dict[str, list[float]] = {name: [] for name in versions}
    poses: dict[str, list] = {}
    for k in range(args.passes):
        for name in (list(versions) if k % 2 == 0 else list(versions)[::-1]):
            hp = versions[name].HeadPoseEstimator(sets.CAMERA, site)
            c0 = time.process_time_ns()
            got = [hp.estimate(lm) for lm in lms]
            us[name].append(round((time.process_time_ns() - c0) / len(lms) / 1e3, 1))
            poses[name] = got
    a, b = poses[args.before], poses["this tree"]
    both = [(x, y) for x, y in zip(a, b, strict=True) if x is not None and y is not None]
    result = {"machine": machine.describe(), "pinned_cpu": cpu, "frames": len(lms),
              "load_average_1min": round(os.getloadavg()[0], 2), "cpu_us_per_frame_per_pass": us,
              "median_us": {n: float(np.median(v)) for n, v in us.items()},
              "max_rotation_diff": max(float(np.abs(x.camera.rotation - y.camera.rotation).max()) for x, y in both),
              "max_translation_diff_m": max(float(np.abs(x.camera.translation - y.camera.translation).max())
                                            for x, y in both),
              "poses": {n: sum(p is not None for p in v) for n, v in poses.items()}}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=1) + "\n")
    print(json.dumps({k: result[k] for k in ("median_us", "max_rotation_diff", "max_translation_diff_m",
                                              "load_average_1min")}))
    return 0


if __name__ == "__main__":
    sys.exit(main())

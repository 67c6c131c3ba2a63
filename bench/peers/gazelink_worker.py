"""gazelink's whole sender pipeline (GazeEstimator.process: landmarks, head pose, lids, blinks,
gaze rays, fixation, room resolution and snapping) on frames decoded up front, one process pinned
to one CPU, set up as `gazelink send` sets it up for the CPUs it has.

    python gazelink_worker.py FRAMES.npy OUT.json --cpu N [--passes 2] [--backend auto] [--precision int8]
        [--landmarks mesh|attention] [--no-limbus]

Writes per-frame wall and process CPU times (ns, the last pass) and both iris centres from the iris model in
image pixels (subject's right, left; NaN where none ran; with the attention mesh, its irises).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

import numpy as np  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("frames")
    ap.add_argument("out")
    ap.add_argument("--cpu", type=int, required=True)
    ap.add_argument("--passes", type=int, default=2)
    ap.add_argument("--backend", default="auto")
    ap.add_argument("--precision", default="int8", help="as gazelink send --precision")
    ap.add_argument("--landmarks", default=None, help="as gazelink send --landmarks (default: the stage's own)")
    ap.add_argument("--no-limbus", action="store_true",
                    help="the iris centres as the networks give them (EstimatorConfig.limbus_refinement off)")
    args = ap.parse_args()
    os.sched_setaffinity(0, {args.cpu})

    import make_test_clips as sets
    from gazelink.protocol.layout import load_layout
    from gazelink.sender.estimator import EstimatorConfig, GazeEstimator
    from gazelink.sender.inference import parallel_threads
    from gazelink.sender.landmarks import LandmarkConfig, load_landmarker

    frames = list(np.load(args.frames))
    from gazelink.sender.runtime import settle

    config = LandmarkConfig() if args.landmarks is None else LandmarkConfig(landmarks=args.landmarks)
    landmarker = load_landmarker(args.backend, config, iris_threads=parallel_threads(), precision=args.precision)
    settle()  # as `gazelink send` does once its models are loaded
    period = round(1e9 / sets.FPS)
    t = 0
    for _ in range(args.passes):
        estimator = GazeEstimator(landmarker, sets.CAMERA, load_layout(), sets.SITE,
                                  config=EstimatorConfig(limbus_refinement=not args.no_limbus))
        times, cpu, irises = [], [], []
        for frame in frames:
            c0, t0 = time.process_time_ns(), time.perf_counter_ns()
            result = estimator.process(frame, t)
            times.append(time.perf_counter_ns() - t0)
            cpu.append(time.process_time_ns() - c0)  # every thread's CPU time: steadier on a shared VM
            t += period
            face = result.landmarks.face
            eyes = (face.right_eye, face.left_eye) if face is not None else (None, None)
            irises.append([[float(e.iris[0, 0]), float(e.iris[0, 1])] if e is not None else [float("nan")] * 2
                           for e in eyes])
    with open(args.out, "w") as f:
        limbus = "" if not args.no_limbus else ", no limbus refinement"
        json.dump({"tool": f"gazelink GazeEstimator.process ({landmarker.describe()}{limbus})", "times_ns": times,
                   "cpu_ns": cpu, "irises": irises}, f)


if __name__ == "__main__":
    main()

"""One version of gazelink's sender pipeline timed on frames decoded up front, for
bench/bench_sender_ab.py: whichever `gazelink` the import path finds (a tree exported from git, or
the working tree), one process pinned to one CPU, set up as bench/peers/gazelink_worker.py sets it
up (the one-core peers bench), plus that version's start-up settling where it has one
(`gazelink.sender.runtime.settle`).

    python ab_worker.py FRAMES.npy OUT.json --cpu N [--passes 2]

Writes, for the last pass, per frame: wall and process-CPU ns, each stage's process-CPU ns
(`FrameResult.timings`) and the process-CPU ns inside the three networks, and what the frame concluded (the
screen point before calibration, the head pose, the published fixation, the lids, the iris model's
centres), so two versions can be checked for the same output.
"""

from __future__ import annotations

import argparse
import importlib
import itertools
import json
import math
import os
import sys
import time
from pathlib import Path

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # this bench's make_test_clips

import numpy as np  # noqa: E402


def _nan(v: object) -> list[float]:
    return [float("nan")] * int(v)  # type: ignore[call-overload]


def outputs(result) -> list[float]:
    """The numbers one frame concluded, flat (NaN where absent)."""
    out: list[float] = []
    out += list(result.screen_raw) if result.screen_raw is not None else _nan(2)
    head = result.head
    out += (list(head.position) + list(head.orientation)) if head is not None else _nan(7)
    out += list(result.gaze.fixation) + [result.gaze.openness_left, result.gaze.openness_right]
    face = result.landmarks.face
    for eye in ((face.right_eye, face.left_eye) if face is not None else (None, None)):
        out += [float(eye.iris[0, 0]), float(eye.iris[0, 1])] if eye is not None else _nan(2)
    return [x if math.isfinite(x) else float("nan") for x in (float(v) for v in out)]


class Timed:
    """An inference model's stand-in that adds the process CPU time inside it to `spent` (ns)."""

    def __init__(self, model, spent: list[int]) -> None:
        self._model, self._spent = model, spent

    def __getattr__(self, name: str):
        return getattr(self._model, name)

    def __call__(self, x):
        t0 = time.process_time_ns()
        try:
            return self._model(x)
        finally:
            self._spent[0] += time.process_time_ns() - t0

    def run_many(self, xs):
        t0 = time.process_time_ns()
        try:
            return self._model.run_many(xs)
        finally:
            self._spent[0] += time.process_time_ns() - t0


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("frames")
    ap.add_argument("out")
    ap.add_argument("--cpu", type=int, required=True)
    ap.add_argument("--passes", type=int, default=2)
    args = ap.parse_args()
    os.sched_setaffinity(0, {args.cpu})

    import make_test_clips as sets
    import gazelink
    from gazelink.protocol.layout import load_layout
    from gazelink.sender.estimator import STAGES, GazeEstimator
    from gazelink.sender.inference import parallel_threads
    from gazelink.sender.landmarks import load_landmarker

    frames = list(np.load(args.frames))
    landmarker = load_landmarker("auto", iris_threads=parallel_threads())
    # the time inside the three networks, per frame (the wrappers' own private model handles:
    # a bench-only look inside, so the stages' Python/OpenCV share can be told from the models')
    in_models = [0]
    for part in (landmarker.detector, landmarker.mesh, landmarker.iris, getattr(landmarker, "attention", None)):
        if part is not None:  # the attention mesh: only where the landmarker has one
            part._model = Timed(part._model, in_models)
    try:
        settle = importlib.import_module("gazelink.sender.runtime").settle
    except ImportError:  # a version from before it
        settle = None
    period = round(1e9 / sets.FPS)
    t = 0
    for k in range(args.passes):
        # stages stamped in process CPU time: another job's preemption left out of them
        estimator = GazeEstimator(landmarker, sets.CAMERA, load_layout(), sets.SITE, timer=time.process_time_ns)
        if settle is not None and k == 0:
            settle()
        wall, cpu, rows, detect, reused, stages, models = [], [], [], 0, 0, [], []
        for frame in frames:
            in_models[0] = 0
            w0, c0 = time.perf_counter_ns(), time.process_time_ns()
            result = estimator.process(frame, t)
            cpu.append(time.process_time_ns() - c0)
            wall.append(time.perf_counter_ns() - w0)
            t += period
            rows.append(outputs(result))
            models.append(in_models[0])
            stamps = [result.timings[name] for name in STAGES]
            stages.append([b - a for a, b in itertools.pairwise(stamps)])
            detect += result.landmarks.stage.value == "detect"
            reused += bool(result.landmarks.face is not None and result.landmarks.face.mesh_reused)
    with open(args.out, "w") as f:
        json.dump({"gazelink": str(Path(gazelink.__file__).resolve().parent), "wall_ns": wall, "cpu_ns": cpu,
                   "outputs": rows, "detector_frames": detect, "settle": settle is not None,
                   "mesh_reused_frames": reused,
                   "stages": list(STAGES[1:]), "stage_ns": stages, "models_ns": models}, f)


if __name__ == "__main__":
    main()

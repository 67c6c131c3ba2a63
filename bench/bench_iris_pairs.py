"""The iris model's two eyes on one core: as two batch-1 runs, or as one batch-2 run
(`load_model(..., pairs=True)`, `OpenVinoModel.run_many`), in the whole sender pipeline.

    .venv/bin/python bench/bench_iris_pairs.py [--frames 300] [--rounds 4] [--cpu N]
        [--out bench/results/iris_pairs.json]

One process pinned to one CPU, the landmark stage loaded twice as the one-core peers bench loads it
(bench/peers/gazelink_worker.py), one of them with its batch-2 network taken away; the moving
astronaut clip, decoded up front, through `GazeEstimator.process`, the two alternating round by
round (which goes first alternating too), two passes each, the second timed. Reported per round and
variant: process CPU time a frame, the CPU time inside the iris model's `run_many`, and the paired
ratios; and whether every frame's iris-model output was the same.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import bench_io  # noqa: E402  (first: it sets the numeric libraries' threads before they load)

HERE, ROOT = bench_io.prepare()

from gazelink import machine  # noqa: E402


class Timed:
    """The iris model's `run_many`, with the process CPU time inside it added up (ns)."""

    def __init__(self, model) -> None:
        self._model, self.spent = model, 0

    def __getattr__(self, name: str):
        return getattr(self._model, name)

    def __call__(self, x):
        return self._model(x)

    def run_many(self, xs):
        t0 = time.process_time_ns()
        try:
            return self._model.run_many(xs)
        finally:
            self.spent += time.process_time_ns() - t0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--rounds", type=int, default=4)
    ap.add_argument("--cpu", type=int, default=None, help="the CPU to pin to (default: the last)")
    ap.add_argument("--out", type=Path, default=ROOT / "bench/results/iris_pairs.json")
    args = ap.parse_args(argv)
    if args.frames < 10 or args.rounds < 1:
        ap.error("--frames ≥ 10, --rounds ≥ 1")
    cpu = bench_io.pin_one_cpu(args.cpu)

    import bench_landmarks
    import make_test_clips as sets
    from gazelink.protocol.layout import load_layout
    from gazelink.sender.estimator import GazeEstimator
    from gazelink.sender.inference import OpenVinoModel
    from gazelink.sender.landmarks import LandmarkConfig, load_landmarker
    from gazelink.sender.runtime import settle

    frames, _ = bench_landmarks.make_clip(args.frames)
    stages = {}
    for name in ("batch-2", "two runs"):
        stage = load_landmarker("auto", LandmarkConfig(), iris_threads=1)
        model = stage.iris._model
        if not isinstance(model, OpenVinoModel):
            print("needs OpenVINO (the batch-2 network is OpenVINO's)", file=sys.stderr)
            return 2
        if name == "two runs":
            model._pair = None  # run_many then runs the eyes one after the other
        stage.iris._model = Timed(model)
        stages[name] = stage
    settle()
    rounds: dict[str, list[dict]] = {name: [] for name in stages}
    irises: dict[str, list[list[float]]] = {}
    for r in range(args.rounds):
        order = list(stages) if r % 2 == 0 else list(stages)[::-1]
        for name in order:
            stage, timed = stages[name], stages[name].iris._model
            for _ in range(2):
                timed.spent = 0
                estimator = GazeEstimator(stage, sets.CAMERA, load_layout(), sets.SITE)
                seen = []
                c0 = time.process_time_ns()
                for i, frame in enumerate(frames):
                    face = estimator.process(frame, i * round(1e9 / sets.FPS)).landmarks.face
                    seen.append([float(v) for e in (face.right_eye, face.left_eye) if e is not None
                                 for v in e.iris[0, :2]] if face is not None else [])
                cpu_ms = (time.process_time_ns() - c0) / len(frames) / 1e6
            irises[name] = seen
            rounds[name].append({"cpu_ms_a_frame": round(cpu_ms, 3),
                                 "iris_run_many_cpu_ms_a_frame": round(timed.spent / len(frames) / 1e6, 3),
                                 "load_average_1": round(os.getloadavg()[0], 2)})
            print(f"round {r + 1}/{args.rounds} {name}: {rounds[name][-1]}", flush=True)
    a, b = rounds["batch-2"], rounds["two runs"]
    result = {"machine": machine.describe(), "pinned_cpu": cpu, "frames": args.frames,
              "clip": "moving astronaut 640x480", "rounds": rounds,
              "ratio_batch2_over_two_runs": {
                  "frame": [round(x["cpu_ms_a_frame"] / y["cpu_ms_a_frame"], 3) for x, y in zip(a, b, strict=True)],
                  "iris": [round(x["iris_run_many_cpu_ms_a_frame"] / y["iris_run_many_cpu_ms_a_frame"], 3)
                           for x, y in zip(a, b, strict=True)]},
              "iris_outputs_identical": irises["batch-2"] == irises["two runs"]}
    print(f"ratios batch-2 / two runs: {result['ratio_batch2_over_two_runs']}; "
          f"iris outputs identical: {result['iris_outputs_identical']}")
    bench_io.write_result(args.out, result)
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""The pre-frame warm-up (`gazelink send --warm-up-ms`) on one lane, where a frame's two eyes run
the iris model as one batch of two: no warm-up, the batch-1 network woken (what the warm-up did
before), and the batch-2 network woken (what a frame runs: `IrisModel.warm_up` now), interleaved
round by round, each run a process of its own pinned to one CPU, one thread. Also: what the
batch-2 copy of the iris network adds to the start-up (its compile), interleaved with a plain load.

    .venv/bin/python bench/bench_warm_up.py [--rounds 3] [--frames 600] [--rate 30] [--loads 5]
        [--trials N] [--out bench/results/warm_up-avx2.json]

The camera is gazelink bench latency's (`MemoryCamera`: the moving astronaut clip decoded up front,
a frame due every 1 / rate s, stamped when handed over); the latency is that stamp to the frame's
messages (the estimate), as bench/bench_pipeline.py measures it; the first 30 frames are left out.
On a loaded machine the loop falls behind its camera and the warm-up seldom fires (`warm_ups`);
`--trials` times what the warm-up is for on its own: the frame's pair inference after a camera's
idle gap, with and without each warm-up (`pair_after_idle`).
"""

from __future__ import annotations

import argparse
import json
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

SKIP = 30
MODES = ("off", "batch-1", "batch-2")


def worker(frames_path: Path, out: Path, cpu: int, rate: float, mode: str) -> None:
    os.sched_setaffinity(0, {cpu})
    import make_test_clips as sets
    from gazelink.commands.bench_latency import MemoryCamera
    from gazelink.commands.send import DEFAULT_WARM_UP_MS
    from gazelink.protocol.layout import load_layout
    from gazelink.sender.estimator import GazeEstimator
    from gazelink.sender.landmarks import load_landmarker
    from gazelink.sender.runtime import settle
    from gazelink.sender.sources import EstimatorSource

    frames = list(np.load(frames_path))
    landmarker = load_landmarker("auto", iris_threads=1)
    model = landmarker.iris.inference
    assert model.pairs, "one lane on OpenVINO: the two eyes as one batch"
    if mode == "batch-1":  # the warm-up as it was: one blank crop through the batch-1 network
        blank = np.zeros(model.input_shape, model.input_dtype)
        landmarker.iris.warm_up = lambda: model(blank)  # type: ignore[method-assign]
    settle()
    clock = time.monotonic_ns
    camera = MemoryCamera(frames, rate, clock)

    estimator = GazeEstimator(landmarker, sets.CAMERA, load_layout(), sets.SITE)
    lead = round(DEFAULT_WARM_UP_MS * 1e6) if mode != "off" else 0
    source = EstimatorSource(bench_io.OnePass(camera, len(frames)), estimator, clock, warm_up_ns=lead)
    latency, cpu0 = [], time.process_time_ns()
    try:
        while (due := source.next_time()) is not None:
            if (wait := due - clock()) > 0:
                time.sleep(wait / 1e9)
            msgs = source.take(clock())
            if msgs:
                latency.append(clock() - msgs[0].capture_ns)
            source.idle()
    finally:
        source.close()
    out.write_text(json.dumps({"latency_ns": latency, "cpu_ns": time.process_time_ns() - cpu0,
                               "warm_ups": source.warm_ups}))


def summary(r: dict) -> dict[str, float]:
    lat = np.asarray(r["latency_ns"][SKIP:], np.float64) / 1e6
    return {"latency_p50_ms": round(float(np.median(lat)), 2),
            "latency_p90_ms": round(float(np.percentile(lat, 90)), 2),
            "latency_p99_ms": round(float(np.percentile(lat, 99)), 2),
            "cpu_per_frame_ms": round(r["cpu_ns"] / len(r["latency_ns"]) / 1e6, 2), "warm_ups": r["warm_ups"],
            "load_average_1min": round(os.getloadavg()[0], 2)}


def compile_times(loads: int, cpu: int) -> dict[str, list[float]]:
    """Wall and process-CPU seconds to load the shipped iris model (int8) with and without its
    batch-2 copy, interleaved; each load in a process of its own (nothing cached between)."""
    code = ("import os,sys,time; os.sched_setaffinity(0,{int(sys.argv[2])}); from gazelink.models import registry; "
            "from gazelink.sender.inference import load_model; import openvino; "
            "p=registry.model_path(registry.quantized(registry.IRIS_LANDMARKS)); "
            "w,c=time.perf_counter(),time.process_time(); "
            "load_model(p,'openvino',precision='int8',pairs=sys.argv[1]=='1'); "
            "print(time.perf_counter()-w, time.process_time()-c)")
    out: dict[str, list[float]] = {}
    for _ in range(loads):
        for pairs in ("0", "1"):
            wall, cpu_s = subprocess.run([sys.executable, "-c", code, pairs, str(cpu)], check=True, cwd=ROOT,
                                         capture_output=True, text=True).stdout.split()
            name = "with the batch-2 copy" if pairs == "1" else "batch-1 only"
            out.setdefault(f"{name}, wall ms", []).append(round(float(wall) * 1e3, 1))
            out.setdefault(f"{name}, cpu ms", []).append(round(float(cpu_s) * 1e3, 1))
    return out


def pair_after_idle(trials: int, cpu: int) -> dict[str, dict[str, float]]:
    """The frame's pair inference alone after a camera's idle gap: 26 ms asleep, the warm-up (none,
    a batch-1 run, the batch-2 run), 4 ms asleep (the warm-up's lead), then both eyes as one
    batch-2 run, timed (wall and thread CPU, µs); the modes interleaved trial by trial, in a
    process of its own pinned to `cpu`. The shipped iris model (int8, one lane, pairs)."""
    code = (
        "import json,os,sys,time; import numpy as np; os.sched_setaffinity(0,{int(sys.argv[2])}); "
        "from gazelink.models import registry; from gazelink.sender.inference import load_model; "
        "m=load_model(registry.model_path(registry.quantized(registry.IRIS_LANDMARKS)),'openvino',"
        "precision='int8',pairs=True); z=np.zeros(m.input_shape,np.float32); "
        "xs=[np.random.default_rng(1).random(m.input_shape,dtype=np.float32) for _ in range(2)]; "
        "warm={'off':lambda:None,'batch-1':lambda:m(z),'batch-2':lambda:m.run_many([z,z])}; "
        "out={k:([],[]) for k in warm}; ks=list(warm)\n"
        "for t in range(int(sys.argv[1])):\n"
        " for k in ks[t%3:]+ks[:t%3]:\n"
        "  time.sleep(0.026); warm[k](); time.sleep(0.004)\n"
        "  w,c=time.perf_counter_ns(),time.thread_time_ns(); m.run_many(xs)\n"
        "  out[k][0].append((time.perf_counter_ns()-w)/1e3); out[k][1].append((time.thread_time_ns()-c)/1e3)\n"
        "print(json.dumps(out))")
    raw = json.loads(subprocess.run([sys.executable, "-c", code, str(trials), str(cpu)], check=True, cwd=ROOT,
                                    capture_output=True, text=True).stdout)
    out = {}
    for mode, (wall, cpu_us) in raw.items():
        w, c = np.asarray(wall[5:]), np.asarray(cpu_us[5:])  # the first few: start-up
        out[mode] = {"wall_p50_us": round(float(np.median(w)), 1), "wall_p90_us": round(float(np.percentile(w, 90)), 1),
                     "wall_p99_us": round(float(np.percentile(w, 99)), 1),
                     "cpu_p50_us": round(float(np.median(c)), 1), "cpu_p99_us": round(float(np.percentile(c, 99)), 1)}
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--frames", type=int, default=600)
    ap.add_argument("--rate", type=float, default=30.0)
    ap.add_argument("--loads", type=int, default=5, help="start-up loads of each kind (0: none)")
    ap.add_argument("--trials", type=int, default=0,
                    help="also the pair inference alone after an idle gap, this many trials a mode (0: not)")
    ap.add_argument("--out", type=Path, default=ROOT / "bench/results/warm_up-avx2.json")
    ap.add_argument("--worker", nargs=5, metavar=("FRAMES", "OUT", "CPU", "RATE", "MODE"), help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.worker:
        frames, out, cpu, rate, mode = args.worker
        worker(Path(frames), Path(out), int(cpu), float(rate), mode)
        return 0
    if args.frames <= SKIP + 10 or args.rounds < 0 or args.rate <= 0 or args.trials < 0:
        ap.error(f"--frames > {SKIP + 10}, --rounds ≥ 0 (0: no frame loop), --trials ≥ 0, --rate > 0")
    cpu = max(os.sched_getaffinity(0))
    import bench_landmarks

    load_start = os.getloadavg()
    startup = compile_times(args.loads, cpu) if args.loads > 0 else {}
    if startup:
        print("start-up:", startup, flush=True)
    pair = pair_after_idle(args.trials, cpu) if args.trials > 0 else {}
    if pair:
        print("pair after an idle gap:", pair, flush=True)
    runs: dict[str, list[dict]] = {}
    with tempfile.TemporaryDirectory(prefix="gazelink-warm-up-") as tmp:
        frames = Path(tmp) / "frames.npy"
        np.save(frames, np.stack(bench_landmarks.make_clip(args.frames)[0]))
        for k in range(args.rounds):
            # the order turns each round, so no mode always follows the same one
            for mode in MODES[k % 3:] + MODES[:k % 3]:
                out = Path(tmp) / "out.json"
                subprocess.run([sys.executable, __file__, "--worker", str(frames), str(out), str(cpu),
                                str(args.rate), mode], check=True, cwd=ROOT)
                s = summary(json.loads(out.read_text()))
                runs.setdefault(mode, []).append(s)
                print(f"round {k + 1}: warm-up {mode}: {s}", flush=True)
    result = {"machine": machine.describe(), "frames": args.frames, "rounds": args.rounds, "skipped_frames": SKIP,
              "camera_fps": args.rate, "cpu": cpu, "clip": "moving astronaut 640x480", "iris": "int8, one lane, pairs",
              "load_average_start": [round(x, 2) for x in load_start],
              "load_average_end": [round(x, 2) for x in os.getloadavg()],
              "startup_iris_load": startup, "pair_after_idle": pair, "runs": runs,
              "median": {n: {key: float(np.median([x[key] for x in rs])) for key in rs[0]} for n, rs in runs.items()}}
    bench_io.write_result(args.out, result)
    return 0


if __name__ == "__main__":
    sys.exit(main())

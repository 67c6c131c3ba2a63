"""Throughput of the full estimator (sender/estimator.py) on 640×480 video, one thread on one core:
landmarks (face mesh + two irises, tracking) + head pose + lids + blinks + gaze rays + fixation
filter + room resolution/snapping + messages.

    OMP_NUM_THREADS=1 .venv/bin/python bench/bench_estimator.py [--frames 300] [--cpu N]
        [--out bench/results/estimator.json]

The clip is our avatar rendered by the receiver as site a's webcam sees it (gazelink/camera_sim.py),
its head turning ±15° and swaying, its gaze moving over the screen and blinking, made once in
memory (lossless); a second clip holds the head still (a seated participant) while the gaze and
blinks go on. For each inference backend installed (onnxruntime; OpenVINO f32 and bf16), with and
without reuse (LandmarkConfig.mesh_reuse: the face mesh skipped while the face's pixels have
not moved; LandmarkConfig.iris_reuse: an eye's iris model skipped while its crop has not changed;
and, for the last backend, the opt-in LandmarkConfig.iris_alternate on top),
it prints and writes the share of frames whose mesh and of eyes whose iris run were reused, on
both clips, and,
on the moving clip, the per-frame p50/p99 and fps of the whole pipeline, each stage's p50/p99, and
what the stages after the landmarks add — also measured alone, on the landmark results replayed
from memory, so the models' time does not blur it. Re-acquisition: the detector alone on a whole
frame; a frame with no face to track (detector + mesh + irises); and a frame with nobody at all,
which runs the detector on the whole frame and on one of the nine half-size tiles in turn.
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
import os
import sys
import time
from pathlib import Path

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402

import make_test_clips as sets  # noqa: E402
from gazelink import machine  # noqa: E402
from tests.support import clips  # noqa: E402
from gazelink.camera_sim import Lighting  # noqa: E402
from gazelink.protocol.messages import TrackingState  # noqa: E402
from gazelink.sender.estimator import STAGES, GazeEstimator  # noqa: E402
from gazelink.sender.inference import available_backends, native_bf16  # noqa: E402
from gazelink.sender.landmarks import LandmarkConfig, LandmarkEstimate, load_landmarker  # noqa: E402


def gaze_script(n: int, seed: int) -> list[tuple[tuple[float, float], float]]:
    """Per frame, where the participant looks on the screen (a new point every 0.3–0.8 s) and
    their lid weight (a 7-frame blink every 75 frames from frame 40)."""
    rng = np.random.default_rng(seed)
    out, point, t_next = [], (0.0, 0.0), 0.0
    blinks = range(40, n, 75)
    for i in range(n):
        t = i / sets.FPS
        if t >= t_next:
            point, t_next = (rng.uniform(-0.25, 0.25), rng.uniform(-0.14, 0.14)), t + rng.uniform(0.3, 0.8)
        k = next((b for b in blinks if 0 <= i - b < 7), None)
        out.append((point, 1.0 if k is None else (1.0, 0.5, 0.1, 0.0, 0.2, 0.6, 0.9)[i - k]))
    return out


def moving_clip(layout, n: int) -> list[clips.Shot]:
    site = layout.site(sets.SITE)
    shots = []
    for i, (point, lid) in enumerate(gaze_script(n, 1)):
        t = i / sets.FPS
        eye = (0.03 * math.sin(2 * math.pi * t / 5), 0.03 + 0.01 * math.sin(2 * math.pi * t / 3),
               0.65 + 0.05 * math.sin(t))
        shots.append(clips.look_at_screen(site, eye, point, yaw_deg=15 * math.sin(2 * math.pi * t / 6),
                                          pitch_deg=4 * math.sin(2 * math.pi * t / 4), openness=(lid, lid),
                                          lighting=Lighting(noise=1.0, seed=i)))
    return shots


def still_clip(layout, n: int) -> list[clips.Shot]:
    """The seated participant keeping their head still: gaze and blinks as in `moving_clip`."""
    site = layout.site(sets.SITE)
    return [clips.look_at_screen(site, (0.01, 0.03, 0.65), point, yaw_deg=6.0, pitch_deg=-2.0, openness=(lid, lid),
                                 lighting=Lighting(noise=1.0, seed=10_000 + i))
            for i, (point, lid) in enumerate(gaze_script(n, 2))]


def pct(ns: list[int] | np.ndarray) -> dict[str, float]:
    v = np.asarray(ns, np.float64) / 1e6
    return {"p50_ms": round(float(np.median(v)), 3), "p99_ms": round(float(np.percentile(v, 99)), 3),
            "mean_ms": round(float(v.mean()), 3), "fps": round(1000.0 / float(v.mean()), 1)}


class Replayed:
    """A landmarker that hands back recorded estimates: the later stages timed on their own."""

    def __init__(self, estimates: list[LandmarkEstimate], real) -> None:
        self.estimates, self.i = estimates, 0
        self.config, self.detector = real.config, real.detector

    def estimate(self, frame, previous=None):
        e = self.estimates[self.i % len(self.estimates)]
        self.i += 1
        return e


def gaze_error_deg(shot: clips.Shot, screen: tuple[float, float] | None) -> float:
    """The angle, seen from the true eye midpoint, between the estimated (uncalibrated) and the
    true on-screen gaze point (NaN without an estimate)."""
    if screen is None or shot.screen_target is None:
        return math.nan
    eye = np.asarray(shot.eye_display, np.float64)
    a, b = np.array([*screen, 0.0]) - eye, np.array([*shot.screen_target, 0.0]) - eye
    return math.degrees(math.acos(max(-1.0, min(1.0, float(a @ b / (np.linalg.norm(a) * np.linalg.norm(b)))))))


def error_stats(errors: list[float]) -> dict[str, float]:
    v = np.asarray(errors, np.float64)
    ok = v[np.isfinite(v)]
    return {"median_deg": round(float(np.median(ok)), 2), "p90_deg": round(float(np.percentile(ok, 90)), 2),
            "missing": int(v.size - ok.size)}


def run(estimator: GazeEstimator, frames: list[np.ndarray], repeats: int, t0: int = 0,
        reused: list[bool] | None = None, shots: list[clips.Shot] | None = None,
        errors: list[float] | None = None, iris_reused: list[float] | None = None) -> tuple[list, list, int]:
    """Per-frame wall time, each frame's stage stamps, and how many frames were LOST; whether
    each frame's mesh was reused goes to `reused`, and with `shots`, the uncalibrated gaze
    error of each frame of the first pass to `errors`, the share of its eyes whose iris run was
    reused to `iris_reused`."""
    totals, timings, lost, t = [], [], 0, t0
    period = int(1e9 / sets.FPS)
    for k in range(repeats):
        for i, f in enumerate(frames):
            a = time.perf_counter_ns()
            r = estimator.process(f, t)
            totals.append(time.perf_counter_ns() - a)
            timings.append(r.timings)
            lost += r.gaze.tracking == TrackingState.LOST
            if reused is not None:
                face = r.landmarks.face
                reused.append(face is not None and face.mesh_reused)
                eyes = [e for e in (face.right_eye, face.left_eye) if e is not None] if face is not None else []
                if iris_reused is not None:
                    iris_reused.append(float(np.mean([e.reused for e in eyes])) if eyes else 0.0)
            if shots is not None and errors is not None and k == 0:
                errors.append(gaze_error_deg(shots[i], r.screen_raw))
            t += period
    return totals, timings, lost


def stage_stats(timings: list[dict[str, int]]) -> dict[str, dict[str, float]]:
    out = {}
    for a, b in itertools.pairwise(STAGES):
        out[b] = pct([t[b] - t[a] for t in timings])
    out["after_landmarks"] = pct([t["end"] - t["landmarks"] for t in timings])
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--cpu", type=int, default=None, help="pin to this CPU (default: the last one)")
    ap.add_argument("--out", type=Path, default=Path("bench/results/estimator.json"))
    args = ap.parse_args(argv)
    layout, sim = sets.layout_and_sim()
    print(f"rendering {args.frames} frames ...", flush=True)
    moving_shots, still_shots = moving_clip(layout, args.frames), still_clip(layout, args.frames)
    frames = [f for f, _ in clips.render(sim, moving_shots)]
    still = [f for f, _ in clips.render(sim, still_shots)]
    nobody = [f for f, _ in clips.render(sim, [clips.Shot((3.0, 0.03, 0.65))])]  # behind the side wall: empty
    sim.release()
    cpu = args.cpu if args.cpu is not None else max(os.sched_getaffinity(0))
    os.sched_setaffinity(0, {cpu})
    backends = [("onnxruntime", "f32")]
    if "openvino" in available_backends():
        backends += [("openvino", "f32")]
        if native_bf16():
            backends += [("openvino", "bf16")]
        else:
            print("no native bf16 on this CPU (AVX-512 BF16 or AMX): OpenVINO would run bf16 as f32; "
                  "measuring f32 only", flush=True)
    levers = [(b, p, reuse, False) for b, p in backends for reuse in (True, False)]
    # the opt-in lever for one core: on a moving head, one eye's iris run carried over a frame in turn
    levers.insert(1, (backends[-1][0], "f32", True, True))
    results = []
    for backend, precision, reuse, alternate in levers:
        lm = load_landmarker(backend, LandmarkConfig(mesh_reuse=reuse, iris_reuse=reuse, iris_alternate=alternate),
                             precision=precision)
        est = GazeEstimator(lm, sets.CAMERA, layout, sets.SITE)
        run(est, frames[:30], 1)  # warm up
        reused: list[bool] = []
        errors: list[float] = []
        iris: list[float] = []
        totals, timings, lost = run(est, frames, args.repeats, 10**10, reused, moving_shots, errors, iris)
        iris_moving = float(np.mean(iris))
        still_est = GazeEstimator(lm, sets.CAMERA, layout, sets.SITE)
        still_reused: list[bool] = []
        still_errors: list[float] = []
        run(still_est, still[:30], 1, 10**13)
        still_iris: list[float] = []
        still_totals, still_timings, still_lost = run(still_est, still, args.repeats, 10**14, still_reused,
                                                      still_shots, still_errors, still_iris)
        iris_still = float(np.mean(still_iris))
        recorded, prev = [], None
        for f in frames:
            prev = lm.estimate(f, prev)
            recorded.append(prev)
        alone_est = GazeEstimator(Replayed(recorded, lm), sets.CAMERA, layout, sets.SITE)
        alone, _, _ = run(alone_est, frames, args.repeats, 10**12)
        detector = []
        reacquire = []
        for f in frames[::10]:
            a = time.perf_counter_ns()
            lm.detector.detect(f)
            detector.append(time.perf_counter_ns() - a)
            a = time.perf_counter_ns()
            lm.estimate(f, None)
            reacquire.append(time.perf_counter_ns() - a)
        empty_est = GazeEstimator(lm, sets.CAMERA, layout, sets.SITE)
        empty, _, empty_lost = run(empty_est, nobody * 20, 1)
        assert empty_lost == 20, "the empty frame was expected to have nobody in it"
        row = {"backend": backend, "precision": precision, "mesh_reuse": reuse, "iris_reuse": reuse,
               "iris_alternate": alternate,
               "frames": len(totals), "frames_lost": lost, "mesh_reused_share": round(float(np.mean(reused)), 3),
               "iris_reused_share": round(iris_moving, 3),
               "pipeline": pct(totals), "stages": stage_stats(timings),
               "gaze_error_uncalibrated": error_stats(errors),
               "still_head": {"frames": len(still_totals), "frames_lost": still_lost,
                              "mesh_reused_share": round(float(np.mean(still_reused)), 3),
                              "iris_reused_share": round(iris_still, 3),
                              "gaze_error_uncalibrated": error_stats(still_errors),
                              "pipeline": pct(still_totals), "landmarks": stage_stats(still_timings)["landmarks"]},
               "stages_after_landmarks_alone": pct(alone),
               "detector_only": pct(detector), "reacquire_frame": pct(reacquire),
               "nobody_in_view_frame": pct(empty), "load_average_1min": os.getloadavg()[0]}
        results.append(row)
        s = row["stages"]
        sh = row["still_head"]
        ge, sge = row["gaze_error_uncalibrated"], sh["gaze_error_uncalibrated"]
        print(f"{backend} {precision} mesh+iris reuse {'on' if reuse else 'off'}{' + iris_alternate' * alternate}: "
              f"moving head: mesh reused "
              f"{row['mesh_reused_share']:.0%}, iris {row['iris_reused_share']:.0%}, gaze error (uncalibrated) median "
              f"{ge['median_deg']:.2f}° p90 {ge['p90_deg']:.2f}°; still head: mesh reused "
              f"{sh['mesh_reused_share']:.0%}, iris {sh['iris_reused_share']:.0%}, gaze error median "
              f"{sge['median_deg']:.2f}° p90 {sge['p90_deg']:.2f}°, pipeline p50 {sh['pipeline']['p50_ms']:.2f} ms "
              f"p99 {sh['pipeline']['p99_ms']:.2f} ms → {sh['pipeline']['fps']:.0f} fps")
        print(f"   moving head: pipeline p50 {row['pipeline']['p50_ms']:.2f} ms p99 "
              f"{row['pipeline']['p99_ms']:.2f} ms → {row['pipeline']['fps']:.0f} fps | landmarks p50 "
              f"{s['landmarks']['p50_ms']:.2f} ms | after landmarks p50 {s['after_landmarks']['p50_ms']:.3f} ms "
              f"(alone {row['stages_after_landmarks_alone']['p50_ms']:.3f} / p99 "
              f"{row['stages_after_landmarks_alone']['p99_ms']:.3f} ms)", flush=True)
        print("   stages p50 ms: " + ", ".join(f"{k} {v['p50_ms']:.3f}" for k, v in s.items()))
        print(f"   re-acquisition: detector alone p50 {row['detector_only']['p50_ms']:.2f} ms; detect+mesh+iris "
              f"p50 {row['reacquire_frame']['p50_ms']:.2f} ms; nobody in view (whole frame + one tile) p50 "
              f"{row['nobody_in_view_frame']['p50_ms']:.2f} ms")
    doc = {"what": "full estimator on a 640x480 rendered clip (our avatar moving, looking around, blinking), "
                   "one thread pinned to one CPU; still_head: the same with the head still (gaze and blinks "
                   "going on); with and without LandmarkConfig.mesh_reuse", "cpu": cpu,
           "machine": machine.describe(),
           "clip_frames": len(frames), "repeats": args.repeats, "results": results}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(doc, indent=1))
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""Fit the lid-aperture eye model's constants (EyeModel.aperture_follow, aperture_parallax,
aperture_offset's y) on clips that bench_accuracy.py does NOT judge: other seeds, other yaws
(±10, ±25°), pitches (0, −8°) and distances (0.6, 0.85, 1.2 m), the dim-warm-left lighting, and
a rest set of its own for the calibration stand-in.

    .venv/bin/python bench/fit_lid_model.py [--out bench/results/lid_model_fit-avx2.json]

The frames are rendered and run through the estimator once (no calibration); each frame's head
pose, iris centres and lid contours are kept, and each candidate model's gaze is recomputed
from them. The score stands in for "after calibration": the mean on-screen offset of the fit
set's own rest frames (yaw 0, 0.65 m: the calibration pose) is taken off every frame, fading
with the head's turn and distance as the profile's rest correction does (Profile.pose_weight);
the median angular error over the turned and moved frames, and separately at the rest pose
(its other half of the targets), are reported per candidate; the chosen one has the least
turned/moved median whose rest median is no worse than today's model's.
"""

from __future__ import annotations

import argparse
import itertools
import math
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import bench_io  # noqa: E402
import make_test_clips as sets  # noqa: E402

from gazelink import machine  # noqa: E402
from gazelink.sender.calibration import POSE_FADE_DISTANCE_M, POSE_FADE_TURN_DEG  # noqa: E402
from gazelink.sender.estimator import EstimatorConfig, GazeEstimator  # noqa: E402
from gazelink.sender.gaze import EyeModel, combined_ray, eye_rays, plausible_eye, screen_hit  # noqa: E402
from gazelink.sender.landmarks import LandmarkConfig, load_landmarker  # noqa: E402
from tests.support import clips  # noqa: E402

#: Today's model (the default): the lid centroid a fixed point of the head, the centre 1.5 mm above it.
TODAY = EyeModel()
FOLLOW_X = (0.0, 0.1, 0.2, 0.3, 0.4, 0.5)
PARALLAX_X = (0.0, 0.001, 0.002, 0.003, 0.004, 0.005)
PARALLAX_Y = (0.0, 0.002, 0.004, 0.007, 0.010)
OFFSET_Y = (0.0008, 0.0015)


def fit_clips(layout) -> list[sets.Clip]:
    """Clips none of bench_accuracy's sets holds (other seeds, poses and lighting)."""
    site = layout.site(sets.SITE)
    rng = np.random.default_rng(2027)
    out = []
    points = np.column_stack([rng.uniform(-0.27, 0.27, 16), rng.uniform(-0.15, 0.15, 16)])
    rest = clips.fixations(site, sets.REST, points, 3, lighting=sets.LIGHTINGS["default"],
                           noise_seed=int(rng.integers(1 << 30)))
    out.append(sets.Clip("fit_rest", "rest", rest,
                         {"yaw": 0.0, "pitch": 0.0, "distance": sets.REST[2], "frames_each": 3}))
    for yaw, pitch, dist in itertools.product((-25.0, -10.0, 10.0, 25.0), (0.0, -8.0), (0.6, 0.85, 1.2)):
        points = np.column_stack([rng.uniform(-0.27, 0.27, 6), rng.uniform(-0.15, 0.15, 6)])
        eye = (rng.uniform(-0.04, 0.04), 0.03 + rng.uniform(-0.03, 0.03), dist)
        light = "dim-warm-left" if rng.uniform() < 0.5 else "default"
        out.append(sets.Clip(f"fit_{yaw:+.0f}_{pitch:+.0f}_{dist:.2f}", "accuracy",
                             clips.fixations(site, eye, points, 2, yaw_deg=yaw, pitch_deg=pitch,
                                             lighting=sets.LIGHTINGS[light], noise_seed=int(rng.integers(1 << 30))),
                             {"yaw": yaw, "pitch": pitch, "distance": dist, "frames_each": 2}))
    return out


def angle_deg(eye: np.ndarray, p: np.ndarray, q: np.ndarray) -> float:
    a, b = np.append(p, 0.0) - eye, np.append(q, 0.0) - eye
    return math.degrees(math.acos(max(-1.0, min(1.0, float(a @ b / (np.linalg.norm(a) * np.linalg.norm(b)))))))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=Path, default=Path("bench/results/lid_model_fit.json"))
    args = ap.parse_args(argv)
    layout, sim = sets.layout_and_sim()
    landmarker = load_landmarker("auto", LandmarkConfig(), precision="int8")
    frames = []  # what each candidate model's gaze is recomputed from
    for clip in fit_clips(layout):
        est = GazeEstimator(landmarker, sets.CAMERA, layout, sets.SITE, None, EstimatorConfig(eye=TODAY))
        c_pos, c_rot = est.pose.cam_in_display
        for i, (frame, shot) in enumerate(clips.render(sim, clip.shots)):
            r = est.process(frame, int(i * 1e9 / sets.FPS))
            if i % int(clip.meta["frames_each"]) == 0 or r.head_estimate is None or r.landmarks.face is None:
                continue  # the saccade's frame left out
            face = r.landmarks.face
            le, re_ = face.left_eye, face.right_eye
            usable = (le is not None and plausible_eye(le.lid_contour, le.iris_center),
                      re_ is not None and plausible_eye(re_.lid_contour, re_.iris_center))
            frames.append({"rest": clip.kind == "rest", "target_index": i // int(clip.meta["frames_each"]),
                           "yaw": float(clip.meta["yaw"]), "distance": float(clip.meta["distance"]),
                           "pose": r.head_estimate.camera, "iris": est.iris_centres(frame, face),
                           "apertures": {"aperture_left_px": None if le is None else le.lid_contour[:, :2],
                                         "aperture_right_px": None if re_ is None else re_.lid_contour[:, :2]},
                           "usable": usable, "c": (c_pos, c_rot), "eye": np.asarray(shot.eye_display),
                           "truth": np.asarray(shot.screen_target)})
        print(f"{clip.name}: {len(frames)} frames so far", flush=True)
    sim.release()

    def score(model: EyeModel) -> dict[str, float]:
        points = []
        for f in frames:
            rays = eye_rays(f["pose"], sets.CAMERA, f["iris"][0], f["iris"][1], model, **f["apertures"])
            ray = combined_ray(rays, f["pose"], f["usable"])
            points.append(None if ray is None else screen_hit(ray.transformed(*f["c"])))
        # the calibration stand-in: the rest frames' mean offset from the even targets ...
        fit = [p - f["truth"] for p, f in zip(points, frames, strict=True)
               if p is not None and f["rest"] and f["target_index"] % 2 == 0]
        offset = np.mean(np.asarray(fit), axis=0)
        rest, moved = [], []
        for p, f in zip(points, frames, strict=True):
            if p is None or (f["rest"] and f["target_index"] % 2 == 0):
                continue
            # ... taken off, fading with the turn and distance as the profile's rest correction does
            w = math.exp(-(((f["distance"] - sets.REST[2]) / POSE_FADE_DISTANCE_M) ** 2
                           + (f["yaw"] / POSE_FADE_TURN_DEG) ** 2))
            e = angle_deg(f["eye"], np.asarray(p) - w * offset, f["truth"])
            (rest if f["rest"] else moved).append(e)
        return {"rest_median_deg": float(np.median(rest)), "moved_median_deg": float(np.median(moved)),
                "moved_p90_deg": float(np.percentile(moved, 90)), "missing": sum(p is None for p in points)}

    rows = []
    for fx, px, py, oy in itertools.product(FOLLOW_X, PARALLAX_X, PARALLAX_Y, OFFSET_Y):
        model = replace(TODAY, aperture_follow=(fx, 0.0), aperture_parallax=(px, py),
                        aperture_offset=(0.0, oy, -0.004))
        row = {"aperture_follow_x": fx, "aperture_parallax_m": [px, py], "aperture_offset_y_m": oy}
        rows.append(row | score(model))
    today = next(r for r in rows if r["aperture_follow_x"] == 0 and r["aperture_parallax_m"] == [0.0, 0.0]
                 and r["aperture_offset_y_m"] == 0.0015)
    s9 = next(r for r in rows if r["aperture_follow_x"] == 0.4 and r["aperture_parallax_m"] == [0.002, 0.007]
              and r["aperture_offset_y_m"] == 0.0008)
    allowed = [r for r in rows if r["rest_median_deg"] <= today["rest_median_deg"]]
    best = min(allowed, key=lambda r: r["moved_median_deg"])
    best_any = min(rows, key=lambda r: r["moved_median_deg"])
    for name, r in (("today", today), ("s9-snap", s9), ("best (rest no worse)", best), ("best (any)", best_any)):
        print(f"{name:22s} follow {r['aperture_follow_x']:.1f} parallax {r['aperture_parallax_m']} "
              f"offset y {r['aperture_offset_y_m']}: rest {r['rest_median_deg']:.2f}°, turned/moved "
              f"{r['moved_median_deg']:.2f}° (p90 {r['moved_p90_deg']:.2f}°)")
    doc = {"machine": machine.describe(), "how": __doc__, "frames": len(frames), "today": today, "s9_snap": s9,
           "best_rest_no_worse": best, "best_any": best_any, "grid": rows}
    bench_io.write_result(args.out, doc)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""The head-pose stage alone, this tree's against another revision's, interleaved pass by pass on
the same landmarks (the moving astronaut clip's, from this tree's landmark stage), one pinned CPU.

    .venv/bin/python bench/bench_head_pose.py --before REV [--frames 300] [--passes 7] [--cpu N]
        [--face-model average|mesh] [--turns] [--out bench/results/head_pose_ab-avx2.json]

REV's sender/head_pose.py is loaded as a module of its own beside this tree's (this tree's with
`--face-model`'s table: FACE_MODEL, or MESH_FACE); each pass times
`HeadPoseEstimator.estimate` over every frame's landmarks in process CPU time (a fresh estimator
per pass, so the warm start starts cold as on a first frame). Also reports the largest difference
between the two versions' rotations and translations, and on that clip (a photo: one rigid pose,
rolled and scaled in the image) how far each version's yaw and pitch wander (their SD; the truth
does not move) and its reprojection error over the face's width.

`--turns`: also each version's head-pose error on our default avatar rendered at known poses, by
turn — yaw −35…35° at the rest distance and at 1 m, eyes on six screen points each — as yaw and
pitch error (estimate − truth, display frame, degrees; the yaw's signed by the turn's side:
positive is over-turned, negative short of the turn) and the eye midpoint's distance error from
the display's centre (mm), medians.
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
    ap.add_argument("--face-model", choices=("average", "mesh"), default="average",
                    help="this tree's table: FACE_MODEL (average) or MESH_FACE (mesh)")
    ap.add_argument("--turns", action="store_true", help="also the error by turn on the rendered avatar")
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
    params = after.PoseParams(face_model=after.MESH_FACE if args.face_model == "mesh" else after.FACE_MODEL)
    versions = {args.before: lambda: before.HeadPoseEstimator(sets.CAMERA, site),
                f"this tree ({args.face_model})": lambda: after.HeadPoseEstimator(sets.CAMERA, site, params)}
    us: dict[str, list[float]] = {name: [] for name in versions}
    poses: dict[str, list] = {}
    for k in range(args.passes):
        for name in (list(versions) if k % 2 == 0 else list(versions)[::-1]):
            hp = versions[name]()
            c0 = time.process_time_ns()
            got = [hp.estimate(lm) for lm in lms]
            us[name].append(round((time.process_time_ns() - c0) / len(lms) / 1e3, 1))
            poses[name] = got
    a, b = (poses[name] for name in versions)
    both = [(x, y) for x, y in zip(a, b, strict=True) if x is not None and y is not None]
    result = {"machine": machine.describe(), "pinned_cpu": cpu, "frames": len(lms), "face_model": args.face_model,
              "load_average_1min": round(os.getloadavg()[0], 2), "cpu_us_per_frame_per_pass": us,
              "median_us": {n: float(np.median(v)) for n, v in us.items()},
              "max_rotation_diff": max(float(np.abs(x.camera.rotation - y.camera.rotation).max()) for x, y in both),
              "max_translation_diff_m": max(float(np.abs(x.camera.translation - y.camera.translation).max())
                                            for x, y in both),
              "poses": {n: sum(p is not None for p in v) for n, v in poses.items()},
              "photo_wander": {n: photo_wander(v) for n, v in poses.items()}}
    if args.turns:
        result["turns"] = turn_errors(versions, site)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=1) + "\n")
    print(json.dumps({k: result[k] for k in ("median_us", "max_rotation_diff", "max_translation_diff_m",
                                              "load_average_1min", "photo_wander")}))
    for row in result.get("turns", []):
        print(json.dumps(row))
    return 0


def display_yaw_pitch(rotation_display: np.ndarray) -> tuple[float, float]:
    """The head's yaw (bench_turn_bias's sign: head_yaw_deg) and pitch up from the display's
    horizontal plane, degrees."""
    from gazelink.sender.head_pose import head_yaw_deg

    fwd = -np.asarray(rotation_display)[:, 2]  # facing the screen is display −z
    return head_yaw_deg(rotation_display), float(np.degrees(np.arctan2(fwd[1], np.hypot(fwd[0], fwd[2]))))


def photo_wander(got: list) -> dict[str, float]:
    """The SD of the yaw and pitch (camera frame) over the photo clip, and the median RMS
    reprojection error over the outer eye corners' distance (%)."""
    from gazelink.sender.head_pose import yaw_pitch_roll_deg

    ok = [p for p in got if p is not None]
    # the camera frame (x right, y down, z out) turned to the head's convention (y up, z towards the camera)
    ypr = np.array([yaw_pitch_roll_deg(np.diag([1.0, -1.0, -1.0]) @ p.camera.rotation) for p in ok])
    return {"yaw_sd_deg": round(float(ypr[:, 0].std()), 2), "pitch_sd_deg": round(float(ypr[:, 1].std()), 2),
            "reprojection_px_median": round(float(np.median([p.camera.reprojection_px for p in ok])), 2)}


def turn_errors(versions: dict, site) -> list[dict]:
    """Each version's median yaw, pitch and distance error per rendered turn (module docstring)."""
    import make_test_clips as sets
    from gazelink.camera_sim import head_rotation
    from gazelink.sender.landmarks import LandmarkConfig, load_landmarker
    from tests.support import clips

    _, sim = sets.layout_and_sim()
    _, d_rot = site.display_pose()
    landmarker = load_landmarker("auto", LandmarkConfig(), precision="int8")
    points = [(-0.2, 0.1), (0.0, 0.0), (0.2, -0.1), (-0.1, -0.12), (0.1, 0.12), (0.25, 0.05)]
    rows = []
    for dist in (sets.REST[2], 1.0):
        for yaw in (-35.0, -25.0, -15.0, 0.0, 15.0, 25.0, 35.0):
            eye = (sets.REST[0], sets.REST[1], dist)
            shots = [clips.look_at_screen(site, eye, p, yaw_deg=yaw) for p in points]
            errs: dict[str, list[tuple[float, float, float]]] = {name: [] for name in versions}
            for frame, shot in clips.render(sim, shots):
                face = landmarker.estimate(frame).face
                if face is None:
                    continue
                true_yaw, true_pitch = display_yaw_pitch(d_rot.T @ head_rotation(site, shot.yaw_deg))
                for name, make in versions.items():
                    head = make().estimate(face.landmarks)
                    if head is None:
                        continue
                    got_yaw, got_pitch = display_yaw_pitch(head.display.rotation)
                    sign = 1.0 if true_yaw >= 0 else -1.0
                    errs[name].append((sign * (got_yaw - true_yaw), got_pitch - true_pitch,
                                       float(np.linalg.norm(head.display.position) - np.linalg.norm(eye)) * 1000))
            rows.append({"yaw": yaw, "distance_m": dist} | {
                name: dict(zip(("yaw_over_deg", "pitch_deg", "distance_mm"),
                               (round(float(v), 2) for v in np.median(np.asarray(e), axis=0)), strict=True))
                | {"n": len(e)} for name, e in errs.items() if e})
    sim.release()
    return rows


if __name__ == "__main__":
    sys.exit(main())

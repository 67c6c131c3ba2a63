"""Where the turned-head gaze bias comes from: the three-site head-turn clips
(make_test_clips.turn_snapping_clips) through the estimator with no calibration, and the same
frames' gaze recomputed with parts of the truth put in, one at a time.

    .venv/bin/python bench/bench_turn_bias.py [--cycles 2] [--face-model average|mesh]
        [--out bench/results/turn_bias.json]

Per clip (remote, share of the turn), the median on-screen error of the raw gaze (estimate −
truth, display frame, cm; x towards the viewer's right, y up) of:
- `estimate`: the estimator as it is;
- `true_pose`: the same iris and lid pixels, the head pose the frame was rendered with;
- `true_pose_no_anchor`: that, and the eyeball centres from the pose alone (no lid anchoring);
- `true_iris`: the true pose, no anchoring, and the iris centres projected from the avatar's
  limbus (what is left is the eyeball model's own);
- `true_iris_est_pose`: those iris centres with the estimated pose and the lid anchor;
and the head pose's error (yaw, pitch: degrees; eye midpoint: mm).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import bench_io  # noqa: E402
import make_test_clips as sets  # noqa: E402

from gazelink import machine  # noqa: E402
from gazelink.camera_sim import head_rotation  # noqa: E402
from gazelink.sender.estimator import EstimatorConfig, GazeEstimator  # noqa: E402
from gazelink.sender.gaze import EyeModel, combined_ray, eye_rays, screen_hit  # noqa: E402
from gazelink.sender.head_pose import FACE_MODEL, MESH_FACE, CameraPose, PoseParams, head_yaw_deg  # noqa: E402
from gazelink.sender.landmarks import LandmarkConfig, load_landmarker  # noqa: E402
from tests.support import clips  # noqa: E402

#: The avatar's limbus lies this far in front of its eyeball centre (12 mm · cos 29°).
AVATAR_IRIS_DEPTH = 0.0105


def pitch_deg(rotation_display: np.ndarray) -> float:
    """The head's forward tilt up (+) from the display's horizontal plane."""
    fwd = -np.asarray(rotation_display)[:, 2]  # facing the screen is display −z
    return float(np.degrees(np.arctan2(fwd[1], np.hypot(fwd[0], fwd[2]))))


def screen_point(pose: CameraPose, irises, model: EyeModel, apertures: dict, c_pos: np.ndarray,
                 c_rot: np.ndarray) -> tuple[float, float] | None:
    """The combined gaze of the given iris pixels on the screen (display frame), both eyes trusted
    where given, anchored on `apertures` (eye_rays' keywords; empty: not anchored)."""
    rays = eye_rays(pose, sets.CAMERA, irises[0], irises[1], model, **apertures)
    ray = combined_ray(rays, pose, (irises[0] is not None, irises[1] is not None))
    return None if ray is None else screen_hit(ray.transformed(c_pos, c_rot))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--cycles", type=int, default=2)
    ap.add_argument("--face-model", choices=("average", "mesh"), default="average",
                    help="the head pose's 3D face: FACE_MODEL (average, the default) or MESH_FACE (mesh)")
    ap.add_argument("--out", type=Path, default=Path("bench/results/turn_bias.json"))
    args = ap.parse_args(argv)
    layout, sim = sets.layout_and_sim(layout_name="three-sites")
    site = layout.site(sets.SITE)
    landmarker = load_landmarker("auto", LandmarkConfig(), precision="int8")
    d_centre, d_rot = site.display_pose()
    rows = []
    for clip in sets.turn_snapping_clips(layout, cycles=args.cycles):
        face = MESH_FACE if args.face_model == "mesh" else FACE_MODEL
        est = GazeEstimator(landmarker, sets.CAMERA, layout, sets.SITE, None,
                            EstimatorConfig(pose=PoseParams(face_model=face)))
        c_pos, c_rot = est.pose.cam_in_display
        k = sets.CAMERA.matrix()
        n_each = int(clip.meta["frames_each"])
        errs: dict[str, list[np.ndarray]] = {}
        pose_err: list[tuple[float, float, float]] = []
        iris_px_err: list[float] = []
        for i, (frame, shot) in enumerate(clips.render(sim, clip.shots)):
            r = est.process(frame, int(i * 1e9 / sets.FPS))
            if i % n_each < 2 or r.head_estimate is None or r.screen_raw is None or shot.screen_target is None:
                continue
            face = r.landmarks.face
            assert face is not None
            truth = np.asarray(shot.screen_target)

            points: dict[str, tuple[float, float] | None] = {"estimate": r.screen_raw}
            head = r.head_estimate
            rot_disp = d_rot.T @ head_rotation(site, shot.yaw_deg, shot.pitch_deg)
            eye_disp = np.asarray(shot.eye_display, np.float64)
            pose_err.append((head_yaw_deg(head.display.rotation) - head_yaw_deg(rot_disp),
                             pitch_deg(head.display.rotation) - pitch_deg(rot_disp),
                             float(np.linalg.norm(head.display.position - eye_disp) * 1000)))
            true_cam = CameraPose(c_rot.T @ rot_disp, c_rot.T @ (eye_disp - c_pos), 0.0)
            iris = est.iris_centres(frame, face)
            le, re_ = face.left_eye, face.right_eye
            apertures = {"aperture_left_px": None if le is None else le.lid_contour[:, :2],
                         "aperture_right_px": None if re_ is None else re_.lid_contour[:, :2]}
            no_anchor = EyeModel(anchor_weight=0.0, anchor_weight_vertical=0.0)
            points["true_pose"] = screen_point(true_cam, iris, EyeModel(), apertures, c_pos, c_rot)
            points["true_pose_no_anchor"] = screen_point(true_cam, iris, no_anchor, {}, c_pos, c_rot)
            # the avatar's limbus centres, projected: each eye turned at the fixation about its centre
            eye_room = clips.to_room(site, eye_disp)
            rot_room = head_rotation(site, shot.yaw_deg, shot.pitch_deg)
            true_iris = []
            for j, c in enumerate(sim.model.eye_centres):
                centre = eye_room + rot_room @ c
                d = np.asarray(shot.fixation) - centre
                limbus_room = centre + AVATAR_IRIS_DEPTH * d / np.linalg.norm(d)
                cam = c_rot.T @ (d_rot.T @ (limbus_room - d_centre) - c_pos)
                px = (k @ (cam / cam[2]))[:2]
                true_iris.append(px)
                if iris[j] is not None:
                    iris_px_err.append(float(np.linalg.norm(np.asarray(iris[j]) - px)))
            points["true_iris"] = screen_point(true_cam, true_iris, no_anchor, {}, c_pos, c_rot)
            points["true_iris_est_pose"] = screen_point(head.camera, true_iris, EyeModel(), apertures, c_pos, c_rot)
            for name, point in points.items():
                if point is not None:
                    errs.setdefault(f"{shot.label}:{name}", []).append((np.asarray(point) - truth) * 100)
        pe = np.asarray(pose_err)
        row = clip.meta | {
            "median_error_cm": {key: np.median(np.asarray(v), axis=0).round(2).tolist()
                                for key, v in sorted(errs.items())},
            "head_yaw_error_deg": float(np.median(pe[:, 0])), "head_pitch_error_deg": float(np.median(pe[:, 1])),
            "eye_position_error_mm": float(np.median(pe[:, 2])), "iris_px_error_median": float(np.median(iris_px_err))}
        rows.append(row)
        print(f"{clip.name}: head yaw err {row['head_yaw_error_deg']:+.1f}°, "
              f"pitch err {row['head_pitch_error_deg']:+.1f}°, "
              f"eyes {row['eye_position_error_mm']:.0f} mm, iris {row['iris_px_error_median']:.2f} px", flush=True)
        for key, v in row["median_error_cm"].items():
            print(f"    {key:28s} x {v[0]:+6.1f} cm  y {v[1]:+6.1f} cm", flush=True)
    sim.release()
    doc = {"machine": machine.describe(), "how": __doc__, "face_model": args.face_model, "clips": rows}
    bench_io.write_result(args.out, doc)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""Refit the eye model's constants on MESH_FACE's head poses with the real calibration in the
loop, on clips no benchmark judges; and where the raw gaze's vertical gain is lost.

    .venv/bin/python bench/fit_eye_model.py [--cache /tmp/eye_fit.pkl] [--sweeps 3]
        [--out bench/results/eye_model_fit.json]

Fitting clips (other seeds, poses and distances than bench_accuracy's quick set and --turns):
- "flat" (the default layout): a calibration of its own (the nine targets, gazelink calibrate's
  target list, at eyes (0.012, 0.04, 0.67), its own sensor-noise seed); the quick set's kinds of
  condition elsewhere as the "moved" frames (yaw −38/−25/−12/0/12/25/38°, 0.55/0.8/1.1/1.4 m, the
  default and bright-cool-right lightings, 8 targets each, other seeds and eye positions), and a
  rest set of its own (16 targets per lighting at the rest pose) as the calibration pose's;
- "turns" (the three-sites layout): a calibration of its own (eyes (0.01, 0.035, 0.62)); the
  viewer at 0.68 m or 0.54 m, 2 cm off-centre, turning 80 % or 30 % of the way to each remote's
  drawn eyes (the judged clips: 0.6 m, 100 / 50 / 0 %), looking at those eyes and 10–15 cm away.

The frames go through the estimator once (MESH_FACE); each frame's FACE_MODEL pose is solved
from the same landmarks beside it. Each candidate eye model's raw gaze is recomputed from the
kept pixels, the calibration profile is fitted from its own calibration frames by gazelink
calibrate's code (Collector, fit_profile: the model it chooses, its ridge) and applied to every
other frame as the estimator applies it (corrected_point: fading with the head's pose). The
objective is the mean of three: the moved frames' median error after calibration (degrees),
the rest frames' median (degrees), and at the turns the looks' p95 distance to the eyes (degrees
from the viewer); a candidate is allowed only if its moved median and p90 and its rest median
are no worse than today's pair's (FACE_MODEL + EyeModel()): the descent minimises the objective
plus three times what each of those loses against today's. Coordinate descent from EyeModel() over
each constant's grid, `--sweeps` times.

The vertical gain: on the flat calibration and rest frames (yaw 0; each clip about its own
means), the least-squares slope of the raw on-screen y against the target's y, for today's
estimate and with parts of the truth put in (the head pose the frame was rendered with; the
eyeball centres from that pose alone; the iris centres projected from the avatar's limbus), and
in pixels: the iris centre's image x and y against the true limbus centre's, and the lid
contour's parts' (its centroid, corners, upper and lower lid) and the face mesh's two corners
of that eye against the same — how far the anchor follows the iris.
"""

from __future__ import annotations

import argparse
import itertools
import math
import pickle
import sys
import time
from dataclasses import replace
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import bench_io  # noqa: E402
import make_test_clips as sets  # noqa: E402

from gazelink import machine  # noqa: E402
from gazelink.camera_sim import Lighting, head_rotation  # noqa: E402
from gazelink.sender.calibration import Collector, Model, fit_profile  # noqa: E402
from gazelink.sender.estimator import EstimatorConfig, GazeEstimator, corrected_point  # noqa: E402
from gazelink.sender.gaze import EyeModel, combined_ray, eye_rays, plausible_eye, screen_hit  # noqa: E402
from gazelink.sender.head_pose import (FACE_MODEL, MESH_FACE, CameraPose, HeadPoseEstimator,  # noqa: E402
                                       PoseParams)
from gazelink.sender.landmarks import (LEFT_EYE_CORNERS, RIGHT_EYE_CORNERS, LandmarkConfig, Stage,  # noqa: E402
                                       load_landmarker)
from tests.support import clips  # noqa: E402

#: The avatar's limbus lies this far in front of its eyeball centre (12 mm · cos 29°).
AVATAR_IRIS_DEPTH = 0.0105
FLAT_CALIBRATION_EYE = (0.012, 0.04, 0.67)
TURNS_CALIBRATION_EYE = (0.01, 0.035, 0.62)
#: The flat fitting clips' conditions (flat_fit_clips).
FIT_LIGHTINGS = ("default", "bright-cool-right")
FIT_YAWS = (-38.0, -25.0, -12.0, 0.0, 12.0, 25.0, 38.0)
FIT_DISTANCES = (0.55, 0.8, 1.1, 1.4)
#: (eye position, share of the turn) of the turned fitting clips.
TURN_VIEWERS = (((0.02, 0.035, 0.68), 0.8), ((-0.02, 0.025, 0.54), 0.3))
#: Each constant's grid for the coordinate descent (EyeModel field, index or None, values).
GRID: tuple[tuple[str, int | None, tuple[float, ...]], ...] = (
    ("aperture_offset", 1, tuple(np.round(np.arange(-0.002, 0.0041, 0.0005), 4))),
    ("aperture_offset", 2, tuple(np.round(np.arange(-0.008, -0.0009, 0.001), 4))),
    ("anchor_weight", None, tuple(np.round(np.arange(0.0, 1.01, 0.125), 3))),
    ("anchor_weight_vertical", None, tuple(np.round(np.arange(0.0, 1.01, 0.125), 3))),
    ("aperture_follow", 0, tuple(np.round(np.arange(0.0, 0.61, 0.1), 2))),
    ("aperture_follow", 1, tuple(np.round(np.arange(0.0, 0.61, 0.1), 2))),
    ("aperture_parallax", 0, tuple(np.round(np.arange(0.0, 0.0061, 0.001), 4))),
    ("aperture_parallax", 1, tuple(np.round(np.arange(0.0, 0.0121, 0.002), 4))),
    ("iris_depth", None, tuple(np.round(np.arange(0.0085, 0.01251, 0.0005), 4))),
)


def turn_fit_clips(layout) -> list[sets.Clip]:
    """The turned fitting clips (TURN_VIEWERS), as make_test_clips.turn_snapping_clips makes the
    judged ones but elsewhere."""
    site = layout.site(sets.SITE)
    half = (site.display.width / 2, site.display.height / 2)
    rng = np.random.default_rng(29)
    out = []
    for remote in [s for s in layout.site_ids() if s != sets.SITE]:
        remote_eyes = tuple(float(v) for v in layout.site(remote).seat.eyes)
        for eye, share in TURN_VIEWERS:
            drawn = sets.remote_on_screen(layout, eye, remote)
            full_yaw, full_pitch = sets.head_turn_deg(eye, drawn)
            yaw, pitch = full_yaw * share, full_pitch * share
            shots: list[clips.Shot] = []
            for _ in range(2):
                for _ in range(12):
                    shots.append(clips.Shot(eye, yaw_deg=yaw, pitch_deg=pitch, fixation=remote_eyes,  # type: ignore[arg-type]
                                            screen_target=(float(drawn[0]), float(drawn[1])), target=remote,
                                            lighting=Lighting(noise=1.0, seed=9000 + len(shots)), label="at"))
                away = sets.away_point(drawn, rng, half)
                for _ in range(12):
                    shots.append(clips.look_at_screen(site, eye, away, yaw_deg=yaw, pitch_deg=pitch, label="away",
                                                      lighting=Lighting(noise=1.0, seed=9000 + len(shots))))
            out.append(sets.Clip(f"fit_turn_{remote}_{share:.1f}_{eye[2]:.2f}", "turn", shots,
                                 {"remote": remote, "share": share, "yaw": yaw, "pitch": pitch, "distance": eye[2],
                                  "drawn": drawn.tolist(), "frames_each": 12}))
    return out


def flat_fit_clips(layout) -> list[sets.Clip]:
    """The flat fitting clips: the quick set's kinds of condition at other yaws, distances,
    positions and seeds (the quick set: yaw −35/0/35°, 0.5/1/1.5 m, seed 7; its rest set seed 17)."""
    site = layout.site(sets.SITE)
    rng = np.random.default_rng(2031)
    out = []
    for light in FIT_LIGHTINGS:
        points = np.column_stack([rng.uniform(-0.27, 0.27, 16), rng.uniform(-0.15, 0.15, 16)])
        out.append(sets.Clip(f"fit_rest_{light}", "rest",
                             clips.fixations(site, sets.REST, points, 3, lighting=sets.LIGHTINGS[light],
                                             noise_seed=int(rng.integers(1 << 30))),
                             {"yaw": 0.0, "distance": sets.REST[2], "frames_each": 3}))
        for yaw, dist in itertools.product(FIT_YAWS, FIT_DISTANCES):
            points = np.column_stack([rng.uniform(-0.27, 0.27, 8), rng.uniform(-0.15, 0.15, 8)])
            eye = (rng.uniform(-0.04, 0.04), 0.03 + rng.uniform(-0.03, 0.03), dist)
            out.append(sets.Clip(f"fit_{light}_{yaw:+.0f}_{dist:.2f}", "accuracy",
                                 clips.fixations(site, eye, points, 2, yaw_deg=yaw, lighting=sets.LIGHTINGS[light],
                                                 noise_seed=int(rng.integers(1 << 30))),
                                 {"yaw": yaw, "distance": dist, "frames_each": 2}))
    return out


def calibration_fit_clip(layout, eye: tuple[float, float, float]) -> sets.Clip:
    shots = clips.calibration_clip(layout.site(sets.SITE), sets.calibration_targets(), sets.FPS, eye,
                                   lighting=sets.LIGHTINGS["default"], noise_seed=40000)
    return sets.Clip("fit_calibration", "calibration", shots, {"yaw": 0.0, "distance": eye[2], "frames_each": 1})


def collect(world: str, layout_name: str | None, clip_list) -> dict[str, Any]:
    """Every frame's kept pixels and poses (both face tables), and its truth."""
    layout, sim = sets.layout_and_sim(layout_name=layout_name)
    site = layout.site(sets.SITE)
    d_centre, d_rot = site.display_pose()
    landmarker = load_landmarker("auto", LandmarkConfig(), precision="int8")
    k = sets.CAMERA.matrix()
    frames = []
    for clip in clip_list(layout):
        est = GazeEstimator(landmarker, sets.CAMERA, layout, sets.SITE, None,
                            EstimatorConfig(pose=PoseParams(face_model=MESH_FACE)))
        average = HeadPoseEstimator(sets.CAMERA, site, PoseParams(face_model=FACE_MODEL))
        c_pos, c_rot = est.pose.cam_in_display
        n_each = int(clip.meta["frames_each"])
        for i, (frame, shot) in enumerate(clips.render(sim, clip.shots)):
            t_ns = int(i * 1e9 / sets.FPS)
            r = est.process(frame, t_ns)
            face = r.landmarks.face
            if face is not None and r.landmarks.stage is Stage.DETECT:
                average.reset()
            mesh_head = r.head_estimate
            avg_head = average.estimate(face.landmarks) if face is not None else None
            if clip.kind == "calibration":
                keep = True  # the Collector wants every frame (its times pick the targets' frames)
            else:
                keep = n_each == 1 or i % n_each >= (2 if clip.kind == "turn" else 1)
            if not keep:
                continue
            rec: dict[str, Any] = {"kind": "rest" if clip.kind == "rest" else clip.kind, "clip": clip.name,
                                   "t_ns": t_ns, "eye": np.asarray(shot.eye_display),
                                   "truth": None if shot.screen_target is None else np.asarray(shot.screen_target),
                                   "label": shot.label, "meta": clip.meta, "c": (c_pos, c_rot), "face": False}
            if face is not None:
                le, re_ = face.left_eye, face.right_eye
                rot_disp = d_rot.T @ head_rotation(site, shot.yaw_deg, shot.pitch_deg)
                eye_disp = np.asarray(shot.eye_display, np.float64)
                eye_room = clips.to_room(site, eye_disp)
                rot_room = head_rotation(site, shot.yaw_deg, shot.pitch_deg)
                true_iris = []
                for c in sim.model.eye_centres:  # the avatar's limbus centres, projected
                    centre = eye_room + rot_room @ c
                    d = np.asarray(shot.fixation) - centre
                    cam = c_rot.T @ (d_rot.T @ (centre + AVATAR_IRIS_DEPTH * d / np.linalg.norm(d) - d_centre) - c_pos)
                    true_iris.append((k @ (cam / cam[2]))[:2])
                rec |= {"face": True, "iris": est.iris_centres(frame, face),
                        "apertures": {"aperture_left_px": None if le is None else le.lid_contour[:, :2].copy(),
                                      "aperture_right_px": None if re_ is None else re_.lid_contour[:, :2].copy()},
                        "mesh_corners": (face.landmarks[list(LEFT_EYE_CORNERS), :2].copy(),
                                         face.landmarks[list(RIGHT_EYE_CORNERS), :2].copy()),
                        "usable": (le is not None and plausible_eye(le.lid_contour, le.iris_center),
                                   re_ is not None and plausible_eye(re_.lid_contour, re_.iris_center)),
                        "heads": {"mesh": mesh_head, "average": avg_head},
                        "true_cam": CameraPose(c_rot.T @ rot_disp, c_rot.T @ (eye_disp - c_pos), 0.0),
                        "true_iris": true_iris}
            frames.append(rec)
        print(f"{world}: {clip.name} done, {len(frames)} frames kept", flush=True)
    sim.release()
    return {"frames": frames, "site": site}


def raw_point(f: dict[str, Any], model: EyeModel, head: Any) -> tuple[float, float] | None:
    if not f["face"] or head is None:
        return None
    rays = eye_rays(head.camera, sets.CAMERA, f["iris"][0], f["iris"][1], model, **f["apertures"])
    ray = combined_ray(rays, head.camera, f["usable"])
    return None if ray is None else screen_hit(ray.transformed(*f["c"]))


def angle_deg(eye: np.ndarray, p: np.ndarray, q: np.ndarray) -> float:
    a, b = np.append(p, 0.0) - eye, np.append(q, 0.0) - eye
    return math.degrees(math.acos(max(-1.0, min(1.0, float(a @ b / (np.linalg.norm(a) * np.linalg.norm(b)))))))


def calibrated(world: dict[str, Any], model: EyeModel, face: str) -> tuple[list, dict[str, Any]]:
    """Each frame's (raw, calibrated) point under `model` with the `face` table's poses, the
    profile fitted from the world's own calibration frames."""
    samples = Collector()
    out = []
    for f in world["frames"]:
        head = f["heads"][face] if f["face"] else None
        raw = raw_point(f, model, head)
        if f["kind"] == "calibration":
            samples.add(f["t_ns"], SimpleNamespace(screen_raw=raw, head_estimate=head))
        out.append((raw, head))
    profile, report = fit_profile(sets.calibration_targets(), samples, 0, "fit", world["site"],
                                  tuple(Model(m) for m in ("offset", "affine", "poly2")))
    points = []
    for raw, head in out:
        cal = None
        if raw is not None:
            cal = corrected_point(profile, head.display.position, raw, head.display.rotation)
        points.append((raw, cal))
    return points, {"model": report["model"], "loo_rms_deg": report["loo_rms_deg"]}


def score(worlds: dict[str, dict[str, Any]], model: EyeModel, face: str) -> dict[str, Any]:
    flat_points, flat_cal = calibrated(worlds["flat"], model, face)
    rest, moved = [], []
    by_yaw: dict[str, list[float]] = {}
    for f, (_, cal) in zip(worlds["flat"]["frames"], flat_points, strict=True):
        if f["kind"] in ("rest", "accuracy"):
            e = math.nan if cal is None else angle_deg(f["eye"], cal, f["truth"])
            (rest if f["kind"] == "rest" else moved).append(e)
            if f["kind"] == "accuracy":
                by_yaw.setdefault(f"{float(f['meta']['yaw']):+.0f}", []).append(e)
    turn_points, turn_cal = calibrated(worlds["turns"], model, face)
    per_clip: dict[str, dict[str, list[float]]] = {}
    for f, (_, cal) in zip(worlds["turns"]["frames"], turn_points, strict=True):
        if f["kind"] != "turn" or cal is None:
            continue
        d = float(np.linalg.norm(np.asarray(cal) - np.asarray(f["meta"]["drawn"])))
        per_clip.setdefault(f["clip"], {"at": [], "away": []})[f["label"]].append(d)
    turns = {}
    for name, v in per_clip.items():
        at, away = np.asarray(v["at"]), np.asarray(v["away"])
        turns[name] = {"at_median_m": float(np.median(at)), "at_p95_m": float(np.percentile(at, 95)),
                       "away_p2_m": float(np.percentile(away, 2)), "frames_at": len(at), "frames_away": len(away)}
    # the looks' p95 as an angle from the viewer (each clip's own distance)
    p95_deg = [math.degrees(math.atan(t["at_p95_m"] / float(next(f["meta"]["distance"] for f in
                                                                  worlds["turns"]["frames"] if f["clip"] == n))))
               for n, t in turns.items()]

    def med(v: list[float]) -> float:
        a = np.asarray(v)
        return float(np.median(a[np.isfinite(a)])) if np.isfinite(a).any() else math.nan

    out = {"rest_after_median_deg": med(rest), "moved_after_median_deg": med(moved),
           "moved_after_p90_deg": float(np.nanpercentile(moved, 90)),
           "moved_after_median_by_yaw_deg": {k: med(v) for k, v in sorted(by_yaw.items(), key=lambda kv: float(kv[0]))},
           "missing": int(sum(not math.isfinite(e) for e in rest + moved)),
           "turn_at_p95_deg_mean": float(np.mean(p95_deg)),
           "turns_separated": sum(t["at_p95_m"] < t["away_p2_m"] for t in turns.values()),
           "turns": turns, "calibration_flat": flat_cal, "calibration_turns": turn_cal}
    out["objective"] = (out["rest_after_median_deg"] + out["moved_after_median_deg"] + out["turn_at_p95_deg_mean"]) / 3
    return out


def with_value(model: EyeModel, name: str, index: int | None, value: float) -> EyeModel:
    if index is None:
        return replace(model, **{name: float(value)})
    v = list(getattr(model, name))
    v[index] = float(value)
    return replace(model, **{name: tuple(v)})


def describe(model: EyeModel) -> dict[str, Any]:
    return {"iris_depth": model.iris_depth, "aperture_offset": list(model.aperture_offset),
            "anchor_weight": model.anchor_weight, "anchor_weight_vertical": model.anchor_weight_vertical,
            "aperture_follow": list(model.aperture_follow), "aperture_parallax": list(model.aperture_parallax)}


def slope(pairs: dict[str, list[tuple[float, float]]]) -> float:
    """The least-squares slope of y on x, each group's pairs (a clip, or one eye in a clip) taken
    about their own means (the head's place differs between clips, the eyes' between eyes)."""
    xs, ys = [], []
    for v in pairs.values():
        a = np.asarray(v, np.float64)
        xs.append(a[:, 0] - a[:, 0].mean())
        ys.append(a[:, 1] - a[:, 1].mean())
    x, y = np.concatenate(xs), np.concatenate(ys)
    return float(x @ y / (x @ x))


#: The lid contour's points (sender.landmarks: 0 the outer corner, 1–7 the lower lid, 8 the inner
#: corner, 9–15 the upper lid) whose following of the iris `vertical_gain` measures.
LID_PARTS = {"centroid": list(range(16)), "corners": [0, 8], "upper lid": list(range(9, 16)),
             "lower lid": list(range(1, 8))}


def vertical_gain(world: dict[str, Any], model: EyeModel) -> dict[str, float]:
    """Slopes at yaw 0 (the flat calibration and rest frames) of the raw on-screen y on the
    target's y, with parts of the truth put in, and the pixels' own: the iris centre's and the
    lid contour's parts' image x and y on the true limbus centre's (module docstring)."""
    no_anchor = replace(model, anchor_weight=0.0, anchor_weight_vertical=0.0)
    rows: dict[str, dict[str, list[tuple[float, float]]]] = {}

    def add(key: str, clip: str, x: float, y: float) -> None:
        rows.setdefault(key, {}).setdefault(clip, []).append((x, y))

    for f in world["frames"]:
        if f["kind"] not in ("calibration", "rest") or not f["face"] or f["truth"] is None:
            continue
        ty = float(f["truth"][1])
        head = f["heads"]["mesh"]
        if head is None:
            continue
        true_head = SimpleNamespace(camera=f["true_cam"])
        pairs = {"screen y: estimate (MESH_FACE)": raw_point(f, model, head),
                 "screen y: estimate (FACE_MODEL)": raw_point(f, model, f["heads"]["average"]),
                 "screen y: true pose": raw_point(f, model, true_head),
                 "screen y: true pose, centres from the pose alone": raw_point(f, no_anchor, true_head),
                 "screen y: true pose and iris, centres from the pose alone":
                     raw_point(f | {"iris": tuple(f["true_iris"])}, no_anchor, true_head)}
        for key, p in pairs.items():
            if p is not None:
                add(key, f["clip"], ty, p[1])
        for j, side in enumerate(("aperture_left_px", "aperture_right_px")):
            lids = f["apertures"][side]
            if f["iris"][j] is None or lids is None:
                continue
            tx, ty_px = (float(v) for v in f["true_iris"][j])
            for axis, t in ((0, tx), (1, ty_px)):
                name = "xy"[axis]
                group = f"{f['clip']}:{side}"  # each eye about its own means
                add(f"pixels {name}: iris centre", group, t, float(f["iris"][j][axis]))
                for part, idx in LID_PARTS.items():
                    add(f"pixels {name}: lid {part}", group, t, float(lids[idx, axis].mean()))
                add(f"pixels {name}: the face mesh's eye corners", group, t,
                    float(f["mesh_corners"][j][:, axis].mean()))
    return {key: slope(v) for key, v in rows.items()}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--cache", type=Path, default=None, help="keep the collected frames here (and reuse them)")
    ap.add_argument("--sweeps", type=int, default=3)
    ap.add_argument("--out", type=Path, default=Path("bench/results/eye_model_fit.json"))
    args = ap.parse_args(argv)
    t0 = time.time()
    if args.cache is not None and args.cache.exists():
        worlds = pickle.loads(args.cache.read_bytes())
    else:
        worlds = {
            "flat": collect("flat", None, lambda layout: [calibration_fit_clip(layout, FLAT_CALIBRATION_EYE)]
                            + flat_fit_clips(layout)),
            "turns": collect("turns", "three-sites",
                             lambda layout: [calibration_fit_clip(layout, TURNS_CALIBRATION_EYE)]
                             + turn_fit_clips(layout))}
        if args.cache is not None:
            args.cache.write_bytes(pickle.dumps(worlds))
    print(f"frames collected ({time.time() - t0:.0f} s)", flush=True)

    today = score(worlds, EyeModel(), "average")
    mesh_today = score(worlds, EyeModel(), "mesh")
    print(f"today (FACE_MODEL + EyeModel()): rest {today['rest_after_median_deg']:.2f}° moved "
          f"{today['moved_after_median_deg']:.2f}° turns p95 {today['turn_at_p95_deg_mean']:.2f}°", flush=True)

    def allowed(s: dict[str, Any]) -> bool:
        return all(s[k] <= today[k] for k in ("moved_after_median_deg", "moved_after_p90_deg",
                                               "rest_after_median_deg"))

    def cost(s: dict[str, Any]) -> float:
        """The objective, and three times what the moved median, its p90 or the rest median loses
        against today's."""
        return s["objective"] + 3.0 * sum(max(0.0, s[k] - today[k]) for k in (
            "moved_after_median_deg", "moved_after_p90_deg", "rest_after_median_deg"))

    best, best_s = EyeModel(), mesh_today
    trail = []
    for sweep in range(args.sweeps):
        changed = False
        for name, index, values in GRID:
            for v in values:
                try:
                    cand = with_value(best, name, index, v)
                except ValueError:
                    continue
                s = score(worlds, cand, "mesh")
                if cost(s) < cost(best_s) - 1e-6:
                    best, best_s, changed = cand, s, True
            trail.append({"sweep": sweep, "constant": f"{name}[{index}]" if index is not None else name,
                          "model": describe(best), "cost": cost(best_s), "objective": best_s["objective"],
                          "rest_after_median_deg": best_s["rest_after_median_deg"],
                          "moved_after_median_deg": best_s["moved_after_median_deg"],
                          "turn_at_p95_deg_mean": best_s["turn_at_p95_deg_mean"]})
            print(f"sweep {sweep} {trail[-1]['constant']:24s} cost {cost(best_s):.3f}: rest "
                  f"{best_s['rest_after_median_deg']:.2f}° moved {best_s['moved_after_median_deg']:.2f}° turns p95 "
                  f"{best_s['turn_at_p95_deg_mean']:.2f}° ({time.time() - t0:.0f} s)", flush=True)
        if not changed:
            break
    refit_average = score(worlds, best, "average")
    gains = {"EyeModel()": vertical_gain(worlds["flat"], EyeModel()), "refit": vertical_gain(worlds["flat"], best)}
    for name, g in gains.items():
        print(f"vertical gain, {name}: " + "; ".join(f"{k} {v:.2f}" for k, v in g.items()))
    print(f"refit: {describe(best)}")
    doc = {"machine": machine.describe(), "how": __doc__, "seconds": time.time() - t0,
           "frames": {w: len(v["frames"]) for w, v in worlds.items()},
           "today_face_model_eye_model": today, "mesh_face_eye_model": mesh_today,
           "refit": {"model": describe(best), "mesh_face": best_s, "face_model": refit_average},
           "allowed": allowed(best_s), "vertical_gain": gains, "descent": trail}
    bench_io.write_result(args.out, doc)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

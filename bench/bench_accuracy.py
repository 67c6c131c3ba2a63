"""Accuracy of the estimator on ground truth: our receiver renders our avatar with known head poses,
fixations and blinks as site a's webcam would see it (bench/make_test_clips.py), and the frames
go through the full estimator as if from a camera.

    .venv/bin/python bench/bench_accuracy.py [--quick] [--pupil] [--out bench/results/accuracy.json]

Reports (and writes as JSON):
- gaze: the angular error per frame, seen from the true eye midpoint, between the estimated and
  the true on-screen gaze point — median and p90, before calibration, after it (the user's
  profile, fitted by gazelink.calibrate's code on the calibration clip — by default the nine
  targets at the rest pose and five each with the head turned 25° left and right and at 0.5 m
  and 1.0 m, as `gazelink calibrate --poses left,right,near,far` asks; `--calibration rest`: the
  nine only — applied to every condition as the estimator applies it: each pose's correction
  near that pose, interpolated between them and fading away from them —
  sender.calibration.Profile.apply_at), and after calibration and the fixation filter (the first frame of each
  fixation, the saccade's, left out); over the whole set ("all": yaw −35..35°, 0.5–1.5 m, three
  lightings), per yaw, distance and lighting, and at the calibration pose itself (16 other
  targets); frames without an estimate are counted;
- head pose: rotation error (degrees) and eye-midpoint position error (mm);
- blinks: precision, recall and F1 of the published blink events against the rendered blinks,
  and the onset delay in frames (event frame − the first frame the rendered lid is half shut);
- snapping: with the profile, the share of frames whose published target is the remote
  participant while looking at their eyes on screen, and while looking 10–15 cm away (the first
  two frames after each change of gaze left out: the eyes are in flight).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import blink_scoring  # noqa: E402
import make_test_clips as sets  # noqa: E402

from gazelink import machine  # noqa: E402
from tests.support import clips  # noqa: E402
from gazelink.commands.calibrate import Collector, fit_profile  # noqa: E402
from gazelink.camera_sim import head_rotation  # noqa: E402
from gazelink.sender.calibration import Model  # noqa: E402
from gazelink.sender.calibration.fit import metres_to_degrees  # noqa: E402
from gazelink.sender.estimator import EstimatorConfig, GazeEstimator  # noqa: E402
from gazelink.sender.gaze import LID_MODEL, MESH_EYE_MODEL, EyeModel  # noqa: E402
from gazelink.sender.head_pose import FACE_MODEL, MESH_FACE, PoseParams, rotation_angle_deg  # noqa: E402
from gazelink.sender.landmarks import LANDMARK_MODELS, LandmarkConfig, load_landmarker  # noqa: E402


#: The eye models --eye-model picks from.
EYE_MODELS = {"default": EyeModel(), "lid": LID_MODEL, "mesh-refit": MESH_EYE_MODEL,
              "s9-snap": replace(LID_MODEL, aperture_follow=(0.4, 0.0), aperture_parallax=(0.002, 0.007))}
#: `--face-model`'s choices.
FACE_MODELS = {"average": FACE_MODEL, "mesh": MESH_FACE}


def angle_error_deg(eye: np.ndarray, est: tuple[float, float] | None, true: tuple[float, float]) -> float:
    if est is None:
        return math.nan
    a = np.array([est[0], est[1], 0.0]) - eye
    b = np.array([true[0], true[1], 0.0]) - eye
    c = float(a @ b / (np.linalg.norm(a) * np.linalg.norm(b)))
    return math.degrees(math.acos(max(-1.0, min(1.0, c))))


def stats(values: list[float]) -> dict[str, float]:
    v = np.asarray([x for x in values if math.isfinite(x)], np.float64)
    missing = len(values) - len(v)
    if len(v) == 0:
        return {"n": 0, "missing": missing}
    return {"n": int(len(v)), "missing": int(missing), "median": float(np.median(v)),
            "p90": float(np.percentile(v, 90)), "mean": float(v.mean())}


def run_clip(estimator: GazeEstimator, sim, clip: sets.Clip) -> list:
    results = []
    for i, (frame, _) in enumerate(clips.render(sim, clip.shots)):
        results.append(estimator.process(frame, int(i * 1e9 / sets.FPS)))
    return results


def calibrate(layout, sim, estimator, poses: tuple[str, ...], models_arg: str):
    """The user's profile, fitted by gazelink calibrate's own code on the calibration clip (at the
    rest pose, then in `poses`)."""
    cal = sets.calibration_clip(layout, poses)
    samples = Collector()
    for i, r in enumerate(run_clip(estimator(), sim, cal)):
        samples.add(int(i * 1e9 / sets.FPS), r)
    models = tuple(Model(m) for m in models_arg.split(","))
    profile, cal_report = fit_profile(sets.calibration_targets(poses), samples, 0, "avatar", layout.site(sets.SITE),
                                      models)
    print(f"calibration: {profile.correction.model.value}, LOO {cal_report['loo_rms_deg']:.2f}° RMS, "
          f"{cal_report['targets_used']} targets; poses: "
          + (", ".join(f"{p['pose']} ({p['distance_m']:.2f} m, {p['yaw_deg']:+.0f}°, LOO {p['loo_rms_deg']:.1f}°)"
                       for p in cal_report["poses"]) or "none"))
    return profile, cal_report


def turns(args, layout, sim, estimator, profile, cal_report, landmarker, t_start: float) -> int:
    """Snapping at the head turns the layout implies (make_test_clips.turn_snapping_clips): per
    remote and share of the turn, how often the published target is that remote while looking at
    its eyes (and how often another remote), and how often any remote while looking 10–15 cm away;
    the first two frames after each change of gaze left out (the eyes are in flight)."""
    rows = []
    for clip in sets.turn_snapping_clips(layout, cycles=3 if args.quick else 4):
        results = run_clip(estimator(profile), sim, clip)
        n_each = int(clip.meta["frames_each"])
        remote = clip.meta["remote"]
        at = [r.gaze.target for i, (shot, r) in enumerate(zip(clip.shots, results, strict=True))
              if i % n_each >= 2 and shot.label == "at"]
        away = [r.gaze.target for i, (shot, r) in enumerate(zip(clip.shots, results, strict=True))
                if i % n_each >= 2 and shot.label == "away"]
        remotes = set(layout.site_ids()) - {sets.SITE}
        errors = [angle_error_deg(np.asarray(shot.eye_display), r.screen_point, shot.screen_target)
                  for i, (shot, r) in enumerate(zip(clip.shots, results, strict=True))
                  if i % n_each >= 2 and shot.label == "at" and shot.screen_target is not None]
        drawn = np.asarray(clip.meta["drawn"])
        # what snapping weighs: how far the published gaze lands from the remote's drawn eyes
        # (median, m), looking at them and away
        to_eyes = {label: [float(np.linalg.norm(np.asarray(r.screen_point) - drawn))
                           for i, (shot, r) in enumerate(zip(clip.shots, results, strict=True))
                           if i % n_each >= 2 and shot.label == label and r.screen_point is not None]
                   for label in ("at", "away")}
        rows.append(clip.meta | {
            "gaze_error_at_eyes_deg": stats(errors),
            "to_eyes_m": {k: float(np.median(v)) if v else math.nan for k, v in to_eyes.items()},
            # whether any radius separates the two: one that takes 95 % of the looks at the eyes
            # (at p95) takes none of the near-misses only if it is below their p2
            "to_eyes_at_p95_m": float(np.percentile(to_eyes["at"], 95)) if to_eyes["at"] else math.nan,
            "to_eyes_away_p2_m": float(np.percentile(to_eyes["away"], 2)) if to_eyes["away"] else math.nan,
            # the error snapping allows for (the profile's leave-one-out error, the rest pose's)
            "error_radius_deg": (float(metres_to_degrees(profile.correction.loo_rms_m, profile.viewer_distance))
                                 if profile is not None else None),
            "frames_at": len(at), "snapped_at_remote": sum(t == remote for t in at) / max(len(at), 1),
            "snapped_at_other_remote": sum(t in remotes - {remote} for t in at) / max(len(at), 1),
            "frames_away": len(away), "false_snaps_away": sum(t in remotes for t in away) / max(len(away), 1),
            "no_estimate": sum(r.screen_raw is None for r in results)})
        r = rows[-1]
        print(f"  {remote} head {r['yaw']:+6.1f}° yaw ({r['turn_share']:.0%} of the turn): at the eyes "
              f"{r['snapped_at_remote']:.0%} ({r['snapped_at_other_remote']:.0%} the other remote), "
              f"10-15 cm away {r['false_snaps_away']:.0%} false; gaze error at the eyes median "
              f"{r['gaze_error_at_eyes_deg'].get('median', math.nan):.1f}°; to the eyes at "
              f"{r['to_eyes_m']['at'] * 100:.0f} cm, away {r['to_eyes_m']['away'] * 100:.0f} cm (at p95 "
              f"{r['to_eyes_at_p95_m'] * 100:.0f} cm, away p2 {r['to_eyes_away_p2_m'] * 100:.0f} cm)", flush=True)
    sim.release()
    doc = {"machine": machine.describe(), "layout": layout.source, "site": sets.SITE,
           "backend": landmarker.mesh._model.backend if hasattr(landmarker.mesh, "_model") else args.backend,
           "quick": args.quick, "eye_model": args.eye_model, "face_model": args.face_model,
           "eye_model_constants": dataclasses.asdict(EYE_MODELS[args.eye_model]),
           "seconds": time.time() - t_start,
           "camera": {"size": [sets.CAMERA.width, sets.CAMERA.height], "hfov_deg": sets.CAMERA.hfov_deg,
                      "pitch_deg": sets.CAMERA.pitch_deg},
           "calibration": {k: v for k, v in cal_report.items() if k not in ("estimated", "true")},
           "error_radius_deg": estimator(profile).error_deg(),
           "how": "the seated viewer (layout default) turns the head by a share (1, 0.5, 0) of the turn that faces "
                  "each remote's eyes as drawn on the screen; looks at those eyes and 10-15 cm away, alternating; "
                  "the first two frames after each change left out; calibrated at the rest pose",
           "turns": rows}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(doc, indent=2))
    plot_turns(doc, args.out.with_suffix(".png"))
    print(f"wrote {args.out} and {args.out.with_suffix('.png')} ({doc['seconds']:.0f} s)")
    return 0


def plot_turns(doc: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = doc["turns"]
    fig, ax = plt.subplots(figsize=(9, 4.2))
    x = np.arange(len(rows))
    ax.bar(x - 0.2, [r["snapped_at_remote"] * 100 for r in rows], 0.4, label="snapped, looking at the eyes",
           color="#2ca02c")
    ax.bar(x + 0.2, [r["false_snaps_away"] * 100 for r in rows], 0.4, label="false snaps, looking 10-15 cm away",
           color="#d62728")
    ax.set_xticks(x, [f"{r['remote']}: head {r['yaw']:+.0f}°\n({r['turn_share']:.0%} of turn)" for r in rows],
                  fontsize=8)
    ax.set_ylabel("% of frames")
    ax.set_ylim(0, 105)
    ax.legend(fontsize=8)
    m = doc["machine"]
    ax.set_title(f"snapping at the head turns of {Path(doc['layout']).name} (site a)\n{m['cpu']}", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="a smaller set (for a quick look)")
    ap.add_argument("--backend", default="auto")
    ap.add_argument("--precision", default="int8", choices=("auto", "f32", "bf16", "int8"),
                    help="OpenVINO inference precision (sender.inference)")
    ap.add_argument("--models", default="offset,affine,poly2",
                    help="the correction models the calibration may choose from")
    ap.add_argument("--pupil", action="store_true",
                    help="the estimator with EstimatorConfig.pupil_refinement (sender.pupil)")
    ap.add_argument("--calibration", choices=("rest", "poses"), default="rest",
                    help="rest (default, as gazelink calibrate does by default): the nine targets at the rest pose; "
                         "poses: then five each in the poses of `gazelink calibrate --poses left,right,near,far`")
    ap.add_argument("--no-limbus", action="store_true",
                    help="the iris model's iris centres as they are (EstimatorConfig.limbus_refinement off)")
    ap.add_argument("--no-mesh-reuse", action="store_true",
                    help="run the face mesh on every frame (LandmarkConfig.mesh_reuse off)")
    ap.add_argument("--no-iris-reuse", action="store_true",
                    help="run the iris model on every frame (LandmarkConfig.iris_reuse off)")
    ap.add_argument("--iris-alternate", action="store_true",
                    help="on a moving head, carry one eye's iris run over a frame in turn "
                         "(LandmarkConfig.iris_alternate)")
    ap.add_argument("--landmarks", choices=LANDMARK_MODELS, default=LandmarkConfig().landmarks,
                    help="LandmarkConfig.landmarks: mesh (the face mesh, then the iris model) or attention "
                         "(the one-pass attention mesh)")
    ap.add_argument("--roi-hysteresis", type=float, default=LandmarkConfig().roi_hysteresis,
                    help="LandmarkConfig.roi_hysteresis (0: the face crop follows every frame)")
    ap.add_argument("--eye-model", choices=tuple(EYE_MODELS), default="default",
                    help="default: EyeModel() (the lid centroid a fixed point of the head); lid: sender.gaze.LID_MODEL "
                         "(its following of the iris and its parallax undone, constants fitted on held-out clips); "
                         "s9-snap: the same model with branch s9-snap's constants (fitted on the judged clips); "
                         "mesh-refit: sender.gaze.MESH_EYE_MODEL (refitted for MESH_FACE's poses, the calibration "
                         "in the fit: bench/fit_eye_model.py), meant with --face-model mesh")
    ap.add_argument("--face-model", choices=tuple(FACE_MODELS), default="average",
                    help="the head pose's 3D face (sender.head_pose): average (FACE_MODEL, the default) or "
                         "mesh (MESH_FACE, fitted to the face mesh on our avatar)")
    ap.add_argument("--turns", action="store_true",
                    help="only the snapping at the head turns the layout implies (default layout three-sites)")
    ap.add_argument("--layout", default=None,
                    help="a layout name or file (default: the default; three-sites with --turns)")
    ap.add_argument("--out", type=Path, default=None,
                    help="default bench/results/accuracy.json (--turns: bench/results/snapping_three_sites.json)")
    args = ap.parse_args(argv)
    if args.out is None:
        args.out = Path("bench/results/snapping_three_sites.json" if args.turns else "bench/results/accuracy.json")
    t_start = time.time()
    layout, sim = sets.layout_and_sim(layout_name=args.layout or ("three-sites" if args.turns else None))
    site = layout.site(sets.SITE)
    landmarker = load_landmarker(args.backend, LandmarkConfig(roi_hysteresis=args.roi_hysteresis,
                                                              mesh_reuse=not args.no_mesh_reuse,
                                                              iris_reuse=not args.no_iris_reuse,
                                                              iris_alternate=args.iris_alternate,
                                                              landmarks=args.landmarks),
                                 precision=args.precision)
    config = EstimatorConfig(eye=EYE_MODELS[args.eye_model], pupil_refinement=args.pupil,
                             limbus_refinement=not args.no_limbus,
                             pose=PoseParams(face_model=FACE_MODELS[args.face_model]))

    def estimator(profile=None) -> GazeEstimator:
        return GazeEstimator(landmarker, sets.CAMERA, layout, sets.SITE, profile, config)

    poses = tuple(sets.CALIBRATION_POSES) if args.calibration == "poses" else ()
    profile, cal_report = calibrate(layout, sim, estimator, poses, args.models)
    if args.turns:
        return turns(args, layout, sim, estimator, profile, cal_report, landmarker, t_start)

    # --- gaze and head pose
    groups: dict[str, dict[str, list[float]]] = {}
    every = {"before": [], "after": [], "filtered": [], "head_rot": [], "head_pos_mm": []}

    def add(key: str, name: str, value: float) -> None:
        groups.setdefault(key, {"before": [], "after": [], "filtered": [], "head_rot": [], "head_pos_mm": []})
        groups[key][name].append(value)
        if key == "all":
            every[name].append(value)

    for clip in sets.rest_clips(layout) + sets.accuracy_clips(layout, args.quick):
        results = run_clip(estimator(profile), sim, clip)
        if clip.kind == "rest":
            keys: tuple[str, ...] = ("at the calibration pose",)
        else:
            keys = ("all", f"yaw {clip.meta['yaw']:+.1f}", f"distance {clip.meta['distance']:.2f}",
                    f"lighting {clip.meta['lighting']}")
        for i, (shot, r) in enumerate(zip(clip.shots, results, strict=True)):
            eye = np.asarray(shot.eye_display)
            true = shot.screen_target
            before = angle_error_deg(eye, r.screen_raw, true)
            after = math.nan
            if r.screen_calibrated is not None:
                after = angle_error_deg(eye, r.screen_calibrated, true)
            first = i % int(clip.meta["frames_each"]) == 0
            filtered = math.nan if first else angle_error_deg(eye, r.screen_point, true)
            for key in keys:
                add(key, "before", before)
                add(key, "after", after)
                if not first:
                    add(key, "filtered", filtered)
            if r.head_estimate is not None:
                true_rot = head_rotation(site, shot.yaw_deg, shot.pitch_deg)
                true_pos = clips.to_room(site, shot.eye_display)
                for key in keys:
                    add(key, "head_rot", rotation_angle_deg(r.head_estimate.room.rotation, true_rot))
                    add(key, "head_pos_mm", float(np.linalg.norm(r.head_estimate.room.position - true_pos) * 1000))
    gaze = {key: {name: stats(v) for name, v in g.items()} for key, g in groups.items()}

    # --- blinks
    tp = fp = fn = 0
    delays: list[int] = []
    for clip in sets.blink_clips(layout, args.quick):
        results = run_clip(estimator(profile), sim, clip)
        events = [i for i, r in enumerate(results) for _ in r.blinks]
        c_tp, c_fp, c_fn, c_delays = blink_scoring.match_blinks(
            events, [tuple(b) for b in clip.meta["blinks"]], [shot.openness for shot in clip.shots])
        tp, fp, fn = tp + c_tp, fp + c_fp, fn + c_fn
        delays += c_delays
    blinks = blink_scoring.summary(tp, fp, fn, delays)

    # --- snapping
    at_hits = at_n = away_hits = away_n = 0
    per_clip = {}
    for clip in sets.snapping_clips(layout, args.quick):
        results = run_clip(estimator(profile), sim, clip)
        n_each = int(clip.meta["frames_each"])
        a_h = a_n = w_h = w_n = 0
        for i, (shot, r) in enumerate(zip(clip.shots, results, strict=True)):
            if i % n_each < 2:
                continue
            hit = r.gaze.target == sets.REMOTE
            if shot.label == "at":
                a_n += 1
                a_h += hit
            else:
                w_n += 1
                w_h += hit
        per_clip[clip.name] = {"at": a_h / max(a_n, 1), "away": w_h / max(w_n, 1)}
        at_hits, at_n, away_hits, away_n = at_hits + a_h, at_n + a_n, away_hits + w_h, away_n + w_n
    snapping = {"looking_at_remote_eyes": at_hits / max(at_n, 1), "frames_at": at_n,
                "looking_10_to_15cm_away": away_hits / max(away_n, 1), "frames_away": away_n,
                "per_clip": per_clip, "error_radius_deg": estimator(profile).error_deg()}
    sim.release()

    doc = {
        "machine": machine.describe(),
        "backend": landmarker.mesh._model.backend if hasattr(landmarker.mesh, "_model") else args.backend,
        "precision": landmarker.mesh._model.precision if hasattr(landmarker.mesh, "_model") else args.precision,
        "quick": args.quick, "eye_model": args.eye_model, "face_model": args.face_model,
        "eye_model_constants": dataclasses.asdict(EYE_MODELS[args.eye_model]),
        "calibration_poses": list(poses),
        "pupil_refinement": args.pupil,
        "roi_hysteresis": args.roi_hysteresis, "mesh_reuse": not args.no_mesh_reuse,
        "iris_reuse": not args.no_iris_reuse,
        "limbus_refinement": not args.no_limbus, "seconds": time.time() - t_start,
        "camera": {"size": [sets.CAMERA.width, sets.CAMERA.height], "hfov_deg": sets.CAMERA.hfov_deg,
                   "pitch_deg": sets.CAMERA.pitch_deg},
        "calibration": {k: v for k, v in cal_report.items() if k not in ("estimated", "true")},
        "gaze_error_deg": gaze, "blinks": blinks, "snapping": snapping,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(doc, indent=2))
    g = gaze["all"]
    print(f"gaze error, all frames ({g['before']['n']} with an estimate, {g['before']['missing']} without):")
    for name in ("before", "after", "filtered"):
        s = g[name]
        print(f"  {name:9s} median {s['median']:.2f}°  p90 {s['p90']:.2f}°")
    for key in sorted(gaze):
        if key == "all":
            continue
        s, a = gaze[key]["before"], gaze[key]["after"]
        print(f"  {key:28s} before {s.get('median', math.nan):5.2f}° / {s.get('p90', math.nan):5.2f}°   "
              f"after {a.get('median', math.nan):5.2f}° / {a.get('p90', math.nan):5.2f}°   "
              f"(missing {s['missing']})")
    hr, hp = g["head_rot"], g["head_pos_mm"]
    print(f"head pose: rotation median {hr['median']:.2f}° p90 {hr['p90']:.2f}°; position median "
          f"{hp['median']:.1f} mm p90 {hp['p90']:.1f} mm")
    print(f"blinks: {blinks['true']} rendered, {blinks['events']} events; precision {blinks['precision']:.3f} "
          f"recall {blinks['recall']:.3f} F1 {blinks['f1']:.3f}; onset delay {blinks['onset_delay_frames']}")
    print(f"snapping: at the remote eyes {snapping['looking_at_remote_eyes']:.1%} of {at_n} frames; "
          f"10-15 cm away {snapping['looking_10_to_15cm_away']:.1%} of {away_n} frames")
    print(f"wrote {args.out} ({doc['seconds']:.0f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

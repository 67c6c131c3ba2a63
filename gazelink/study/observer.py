"""`gazelink study observe`: the model observer — an automatic participant that judges each trial
from the rendered frames alone, and writes the same CSV as a person.

For each trial the avatar is rendered headless (EGL, llvmpipe) exactly as the window would show it,
from the viewer's eye midpoint at the condition's distance; the frames are the observer's view (a
camera at the viewer's eyes whose image plane is the screen). At the cue the eyes leave the rest
point above the viewer and saccade onto the target; the observer then takes `looks` looks, 0.3 s
apart from 0.35 s on, each with a random shift of up to ±1 px (its own fixational eye movements,
so two repetitions of a trial are two different looks). A look during a blink (no pupil seen)
is skipped and replaced by a later one. Each look goes through `eyes` (the sender's landmark
stage, then pixels): where the avatar's gaze meets the viewer's face plane; the median over the
looks is the trial's judgement.

Rating — distance d on the face plane from the viewer's eye midpoint to that point:

    d < 3 cm: 5 (I feel the gaze) · < 5 cm: 4 (I slightly feel it) · < 7 cm: 3 (I can't tell)
    · < 10 cm: 2 (slightly off me) · else 1 (off me); no valid look in 3 s: 3.

The thresholds are the paper's real person: they lie half-way between the 2 cm grid's offsets, so
an observer that sees the gaze perfectly rates ±4 cm with 4 and ±6 cm with 3 and finds exactly the
real person's 8 cm eye-contact width; what the model observer measures beyond that is the avatar's
(and the estimator's) error. `--estimator truth` is that perfect observer (the rendered eyes' true
lines of sight), a reference for the pipeline.

Response time: the trial time of the last look used.
"""

from __future__ import annotations

import argparse
import csv
import json
import logging
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING

import cv2
import numpy as np

from gazelink.errors import UserError
from gazelink.study.design import Condition, Trial
from gazelink.study.options import (PARTICIPANT, add_design_arguments, add_display_arguments, check_new, design,
                                    log_settings, output_folder, study_display)
from gazelink.study.ratings import Rating, RatingsWriter
from gazelink.study.scene import (StudyDisplay, Stimulus, blink_schedule, camera_matrix, display_to_camera,
                                  face_plane_hits, head_rotation, study_meshes, target_point, true_gaze,
                                  viewer_eye)

if TYPE_CHECKING:  # the modules are heavy, imported where an estimator needs them
    from gazelink.sender.landmarks import Landmarker
    from gazelink.study.eyes import FaceModel, Look, SenderEyes

log = logging.getLogger("gazelink.study")

THRESHOLDS_CM = (3.0, 5.0, 7.0, 10.0)  # d below each → 5, 4, 3, 2; beyond → 1
TRIAL_PERIOD_S = 3.0  # rest + judging, for the session clock that places the blinks
CALIBRATION_DISTANCE_M = 1.0
#: Head turns the observer learns the face at (the trials' 35° is not among them). A 5° grid
#: staggered around 35° was tried: more parameters, no better at 35°, worse at 0°.
CALIBRATION_YAWS_DEG = tuple(float(x) for x in range(-40, 41, 10))
CALIBRATION_X_M = (-0.30, -0.15, 0.0, 0.15, 0.30)
CALIBRATION_Y_M = (-0.10, 0.0, 0.10)


def rating_for(distance_cm: float | None, thresholds: Sequence[float] = THRESHOLDS_CM) -> int:
    """The observer's rating for a gaze landing `distance_cm` from its eyes (None: can't tell)."""
    if distance_cm is None or not math.isfinite(distance_cm):
        return 3
    for level, limit in zip((5, 4, 3, 2), thresholds, strict=True):
        if distance_cm < limit:
            return level
    return 1


@dataclass(frozen=True)
class ObserverConfig:
    looks: int = 4
    first_look_s: float = 0.35
    look_spacing_s: float = 0.3
    give_up_s: float = 3.0
    jitter_px: float = 1.0
    estimator: str = "eyes"  # or "sender" (the sender's gaze stage as is), "truth" (the rendered gaze)


@dataclass(frozen=True)
class Judgement:
    rating: int
    response_time_s: float
    estimate: tuple[float, float] | None  # face-plane point (m), x right, y up, from the eye midpoint
    truth: tuple[float, float]  # where the rendered lines of sight meet the plane (mean of the eyes)
    looks: int


def shifted(frame: np.ndarray, dx: float, dy: float) -> np.ndarray:
    m = np.array([[1, 0, dx], [0, 1, dy]], np.float32)
    return cv2.warpAffine(frame, m, (frame.shape[1], frame.shape[0]), flags=cv2.INTER_LINEAR,
                          borderMode=cv2.BORDER_REPLICATE)


class ModelObserver:
    def __init__(self, display: StudyDisplay, config: ObserverConfig = ObserverConfig(), *, seed: int = 1,
                 samples: int = 4, avatar: str | None = None) -> None:
        from gazelink.models.gltf import load_avatar, load_default_avatar
        from gazelink.receiver.render import Renderer

        self.display = display
        self.config = config
        self.model = load_avatar(avatar) if avatar else load_default_avatar()
        self.renderer = Renderer(display.width_px, display.height_px, study_meshes(self.model), samples=samples,
                                 eye=self.model.eye)
        self.rng = np.random.default_rng([seed, 11])
        self.seed = seed
        self.face_model: FaceModel | None = None
        self.landmarker: Landmarker | None = None
        self.frames = 0
        self._sender: dict[str, SenderEyes] = {}
        if config.estimator in ("eyes", "sender"):
            from gazelink.sender.landmarks import load_landmarker

            self.landmarker = load_landmarker()

    def close(self) -> None:
        self.renderer.release()

    # -- rendering
    def render(self, items: list, eye_display: np.ndarray) -> np.ndarray:
        from gazelink.receiver.stereo import views_for

        views = views_for("mono", self.display.screen(), eye_display, self.display.width_px, self.display.height_px)
        self.renderer.render_views(items, views)
        self.frames += 1
        return cv2.cvtColor(self.renderer.read(), cv2.COLOR_RGB2BGR)

    def _landmarks(self) -> Landmarker:
        if self.landmarker is None:
            raise RuntimeError(f"the {self.config.estimator!r} estimator reads no landmarks")
        return self.landmarker

    def _look(self, frame: np.ndarray) -> Look | None:
        from gazelink.study.eyes import observe

        j = self.config.jitter_px
        dx, dy = self.rng.uniform(-j, j, 2) if j > 0 else (0.0, 0.0)
        look = observe(shifted(frame, dx, dy) if j > 0 else frame, self._landmarks())
        if look is None:
            return None
        # undo the shift, so that the geometry is that of the frame as rendered
        back = np.array([dx, dy])
        first, second = (None if e is None else replace(e, pupil=e.pupil - back, opening=e.opening - back)
                         for e in look.eyes)
        return replace(look, centre_px=look.centre_px - back, eyes=(first, second))

    def _jittered(self, frame: np.ndarray) -> np.ndarray:
        j = self.config.jitter_px
        dx, dy = self.rng.uniform(-j, j, 2)
        return shifted(frame, float(dx), float(dy))  # sub-pixel: the face moves, the geometry hardly

    def _sender_eyes(self, cond: Condition, k: np.ndarray) -> SenderEyes:
        from gazelink.study.eyes import SenderEyes

        if cond.name not in self._sender:
            self._sender[cond.name] = SenderEyes(self._landmarks(), k, self.display.width_px, self.display.height_px)
        return self._sender[cond.name]

    # -- calibration
    def calibrate(self):
        """Learn this avatar's eyes from frames with known gaze (none of them a trial)."""
        from gazelink.study.eyes import CalibrationSample, calibrate

        if self.config.estimator != "eyes":
            return None  # the sender's stage comes calibrated for people; truth needs none
        cond = Condition("calibration", CALIBRATION_DISTANCE_M)
        eye = viewer_eye(cond)
        k = camera_matrix(self.display, eye)
        rot, trans = display_to_camera(eye)
        samples = []
        from gazelink.receiver import animation, scene

        for yaw in CALIBRATION_YAWS_DEG:
            base = animation.initial_state(np.zeros(3), head_rotation(yaw))
            for y in CALIBRATION_Y_M:
                for x in CALIBRATION_X_M:
                    state = replace(base, fixation=np.array([x, y, CALIBRATION_DISTANCE_M]))
                    look = self._look(self.render(scene.avatar_items(state, self.model, 0), eye))
                    if look is None:
                        continue
                    centres, dirs = true_gaze(state, self.model)
                    samples.append(CalibrationSample(
                        look, k, rot @ state.head_rotation[:, 2],
                        # the avatar's right eye is the model's second eye centre (x = −half IPD)
                        np.array([rot @ centres[1] + trans, rot @ centres[0] + trans]),
                        np.array([rot @ dirs[1], rot @ dirs[0]])))
        self.face_model = calibrate(samples)
        return self.face_model

    # -- trials
    def judge(self, trial: Trial, blinks_s: Sequence[float]) -> Judgement:
        from gazelink.study.eyes import gaze_hit

        cond = trial.condition
        eye = viewer_eye(cond)
        k = camera_matrix(self.display, eye)
        t0 = trial.index * TRIAL_PERIOD_S
        cfg = self.config
        local = tuple(b - t0 for b in blinks_s if t0 <= b < t0 + cfg.give_up_s + 0.5)
        stim = Stimulus(self.model, cond, local)
        goal = target_point(cond, trial.offset_cm)
        stim.step(0.0, goal)  # the cue: the saccade starts
        points: list[np.ndarray] = []
        t, used, truth = cfg.first_look_s, cfg.first_look_s, None
        while len(points) < cfg.looks and t <= cfg.give_up_s:
            state = stim.step(t, goal)
            centres, dirs = true_gaze(state, self.model)
            hits = face_plane_hits(centres, dirs, cond.distance_m)
            if truth is None and not stim.eyes_closed(t):
                truth = np.nanmean(hits, axis=0)
            if cfg.estimator == "truth":
                if not stim.eyes_closed(t):
                    points.append(np.nanmean(hits, axis=0))
                    used = t
            elif cfg.estimator == "sender":
                point = self._sender_eyes(cond, k).hit(self._jittered(self.render(stim.items(t, None, self.display),
                                                                                   eye)))
                if point is not None:
                    points.append(point)
                    used = t
            else:
                look = self._look(self.render(stim.items(t, None, self.display), eye))
                if look is not None:
                    if self.face_model is None:
                        raise RuntimeError("the 'eyes' estimator judges only after calibrate()")
                    point, _ = gaze_hit(look, self.face_model, k)
                    if point is not None:
                        points.append(point)
                        used = t
            t = round(t + cfg.look_spacing_s, 6)
        if truth is None:
            truth = np.array([math.nan, math.nan])
        if not points:
            return Judgement(rating_for(None), cfg.give_up_s, None, (float(truth[0]), float(truth[1])), 0)
        est = np.median(np.array(points), axis=0)
        return Judgement(rating_for(float(np.hypot(*est)) * 100.0), used, (float(est[0]), float(est[1])),
                         (float(truth[0]), float(truth[1])), len(points))

    def example_frame(self, cond: Condition, offset_cm: float, t_s: float = 0.5) -> np.ndarray:
        stim = Stimulus(self.model, cond)
        goal = target_point(cond, offset_cm)
        stim.step(0.0, goal)
        stim.step(t_s, goal)
        return self.render(stim.items(t_s, None, self.display), viewer_eye(cond))


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="gazelink study observe", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", default="gazelink-out/study/observer", help="output folder (CSV, plots, tables)")
    p.add_argument("--participant", default="model",
                   help="participant id written to the CSV (default model; numbered when --participants > 1)")
    p.add_argument("--participants", type=int, default=4,
                   help="model participants, each with its own trial order and fixational jitter (seed, seed+1, …); "
                        "default 4, as in the paper")
    p.add_argument("--force", action="store_true", help="replace an earlier run's files in --out")
    add_design_arguments(p)
    add_display_arguments(p, 1920, 1080)
    p.add_argument("--looks", type=int, default=4, help="looks per trial (default 4)")
    p.add_argument("--estimator", choices=("eyes", "sender", "truth"), default="eyes",
                   help="eyes: the observer's own eyes on the pixels (default); sender: the sender's gaze stage "
                        "as it is (generic face and eyeball); truth: the perfect observer (reference)")
    p.add_argument("--samples", type=int, default=4, help="MSAA samples of the rendered frames (default 4)")
    p.add_argument("--avatar", default=None, help="a glTF 2.0 (.glb) avatar (default: the bundled one)")
    p.add_argument("--example-frames", action="store_true", help="also write one PNG per condition (offset 0)")
    return p


def run(argv: Sequence[str] | None) -> int:
    """`gazelink study observe` with these arguments (the caller configures logging)."""
    from gazelink.study.analyse import analyse, describe, plot, write_tables
    from gazelink import report_pages

    args = build_parser().parse_args(argv)
    if not PARTICIPANT.fullmatch(args.participant) or len(args.participant) > 28:
        raise UserError(f"--participant {args.participant!r}: use 1-28 letters, digits, _ or -")
    if not 1 <= args.looks <= 10:
        raise UserError("--looks must be 1..10")
    if not 1 <= args.participants <= 20:
        raise UserError("--participants must be 1..20")
    display = study_display(args)
    out = Path(args.out)
    names = [args.participant] if args.participants == 1 else [f"{args.participant}{i + 1}"
                                                              for i in range(args.participants)]
    sessions = []
    for i, name in enumerate(names):
        args.seed, seed = args.seed + i, args.seed  # each model participant: its own order and jitter
        sessions.append((name, args.seed, design(args)))
        args.seed = seed
    for name, _, _ in sessions:
        check_new(out / f"{name}.csv", args.force)
    output_folder(out)  # now, not after the calibration and the trials
    total = sum(len(t) for _, _, t in sessions)
    log_settings("study observe", {"participants": len(names), "trials": total, "out": out,
                                    "estimator": args.estimator,
                                    "display": f"{display.width_m}x{display.height_m}m@{display.width_px}x"
                                               f"{display.height_px} ({display.pixels_per_mm:.2f} px/mm)",
                                    "looks": args.looks, "seed": args.seed})
    start = time.monotonic()
    observer = ModelObserver(display, ObserverConfig(looks=args.looks, estimator=args.estimator), seed=args.seed,
                             samples=args.samples, avatar=args.avatar)
    details: list[tuple[str, Trial, Judgement]] = []
    csvs = []
    try:
        fm = observer.calibrate()
        if fm is not None:
            print(f"calibration: {fm.frames} frames at {CALIBRATION_DISTANCE_M:g} m, head yaw "
                  f"{CALIBRATION_YAWS_DEG[0]:g}..{CALIBRATION_YAWS_DEG[-1]:g}°; fit residual "
                  f"{fm.residual_deg[0]:.2f}° / {fm.residual_deg[1]:.2f}° (right / left eye)", flush=True)
        done = 0
        for name, seed, trials in sessions:
            observer.rng = np.random.default_rng([seed, 11])
            blinks = blink_schedule(seed, (len(trials) + 1) * TRIAL_PERIOD_S)
            csvs.append(out / f"{name}.csv")
            with RatingsWriter(csvs[-1]) as writer:
                for trial in trials:
                    j = observer.judge(trial, blinks)
                    writer.write(Rating(name, trial.condition.name, trial.offset_cm, trial.repetition, j.rating,
                                        j.response_time_s))
                    details.append((name, trial, j))
                    done += 1
                    if done % 42 == 0 or done == total:
                        print(f"observer: {done}/{total} trials ({time.monotonic() - start:.0f} s)", flush=True)
        if args.example_frames:
            for cond in dict.fromkeys(t.condition for t in sessions[0][2]):
                cv2.imwrite(str(out / f"frame_{cond.name}.png"), observer.example_frame(cond, 0.0))
        frames = observer.frames
    finally:
        observer.close()
    _write_details(out / "observer_trials.csv", details)
    results = analyse([r for path in csvs for r in _read_back(path)])
    write_tables(results, out)
    title = "model observer" + {"truth": " (perfect: true gaze)", "sender": " (the sender's estimator)"}.get(
        args.estimator, "")
    if len(names) > 1:
        title += f", {len(names)} participants"
    paths = plot(results, out, title)
    if args.estimator != "truth":
        paths.append(plot_accuracy([(t, j) for _, t, j in details], out / "observer_accuracy.png",
                                   f"{display.width_px}x{display.height_px}"))
    errors = _errors([(t, j) for _, t, j in details])
    seconds = time.monotonic() - start
    (out / "observer.json").write_text(json.dumps({
        "estimator": args.estimator, "display": display.__dict__, "participants": names, "trials": total,
        "frames_rendered": frames, "seconds": round(seconds, 1), "looks": args.looks,
        "thresholds_cm": THRESHOLDS_CM,
        "calibration": None if fm is None else {"frames": fm.frames, "kept": fm.kept, "residual_deg": fm.residual_deg,
                                                "yaw_offset_deg": fm.yaw_offset_deg, "yaw_gain": fm.yaw_gain},
        "estimate_minus_truth_cm": errors}, indent=2) + "\n", encoding="utf-8")
    for r in results:
        print(describe(r))
    for name, e in errors.items():
        print(f"{name:>11}: estimate − true gaze point: x {e['mean_x']:+.1f} ± {e['sd_x']:.1f} cm, "
              f"y {e['mean_y']:+.1f} ± {e['sd_y']:.1f} cm over {e['n']} trials")
    print(f"{total} trials, {frames} frames in {seconds:.0f} s -> {', '.join(str(c) for c in csvs)}; "
          f"plots: {', '.join(str(p) for p in paths)}")
    print(f"report: {report_pages.study_page(out)}")
    return 0


def _read_back(path: Path):
    from gazelink.study.ratings import read_ratings

    return read_ratings(path)


def _write_details(path: Path, details: list[tuple[str, Trial, Judgement]]) -> None:
    with open(path, "w", encoding="utf-8", newline="") as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow(["participant", "condition", "offset_cm", "repetition", "rating", "est_x_cm", "est_y_cm",
                    "true_x_cm", "true_y_cm", "looks"])
        for who, t, j in details:
            est = ("", "") if j.estimate is None else (f"{j.estimate[0] * 100:.2f}", f"{j.estimate[1] * 100:.2f}")
            w.writerow([who, t.condition.name, f"{t.offset_cm:g}", t.repetition, j.rating, *est,
                        f"{j.truth[0] * 100:.2f}", f"{j.truth[1] * 100:.2f}", j.looks])


def plot_accuracy(details: list[tuple[Trial, Judgement]], path: Path, title: str = "") -> Path:
    """Where the observer put each trial's gaze against where the rendered eyes really looked."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from gazelink.study.analyse import condition_color, condition_order

    names = sorted(dict.fromkeys(t.condition.name for t, _ in details), key=condition_order)
    fig, axes = plt.subplots(1, len(names), figsize=(4.0 * len(names), 4.2), dpi=110, squeeze=False)
    for i, (ax, name) in enumerate(zip(axes[0], names, strict=True)):
        rows = [(j.truth[0] * 100, j.estimate[0] * 100, j.estimate[1] * 100) for t, j in details
                if t.condition.name == name and j.estimate is not None]
        if not rows:
            continue
        a = np.array(rows)
        lim = 22
        for limit, alpha in zip(THRESHOLDS_CM[:2], (0.18, 0.09), strict=True):
            ax.axhspan(-limit, limit, color="#f2c14e", alpha=alpha, lw=0)
        ax.plot([-lim, lim], [-lim, lim], color="0.4", lw=0.8)
        ax.scatter(a[:, 0], a[:, 1], s=12, color=condition_color(name, i), label="x (horizontal)", zorder=3)
        ax.scatter(a[:, 0], a[:, 2], s=10, marker="x", color="0.35", label="y (vertical; truth 0)", zorder=3)
        err = a[:, 1] - a[:, 0]
        ax.set_title(f"{name}: x error {err.mean():+.1f} ± {err.std():.1f} cm", fontsize=9)
        ax.set_xlim(-lim, lim)
        ax.set_ylim(-lim, lim)
        ax.set_xlabel("true gaze point on the face plane, x (cm)")
        if i == 0:
            ax.set_ylabel("observer's estimate (cm)")
        ax.grid(alpha=0.25)
        ax.legend(fontsize=7, loc="upper left")
    suffix = f" — {title}" if title else ""
    fig.suptitle("Model observer: estimated vs. rendered gaze (bands: rated 5 / 4)" + suffix,
                 fontsize=10)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path


def _errors(details: list[tuple[Trial, Judgement]]) -> dict[str, dict[str, float]]:
    """Per condition: estimate − truth (cm), over trials whose truth is not clamped far off."""
    out: dict[str, dict[str, float]] = {}
    by: dict[str, list[tuple[float, float]]] = {}
    for t, j in details:
        if j.estimate is not None and math.isfinite(j.truth[0]):
            by.setdefault(t.condition.name, []).append((j.estimate[0] - j.truth[0], j.estimate[1] - j.truth[1]))
    for name, e in by.items():
        a = np.array(e) * 100
        out[name] = {"n": len(a), "mean_x": round(float(a[:, 0].mean()), 2), "sd_x": round(float(a[:, 0].std()), 2),
                     "mean_y": round(float(a[:, 1].mean()), 2), "sd_y": round(float(a[:, 1].std()), 2)}
    return out

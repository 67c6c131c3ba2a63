"""Scripted test clips for the closed loop: what the simulated participant does, frame by frame,
with the truth it was rendered with. Used by bench/make_test_clips.py (lossless clips on disk),
bench/bench_accuracy.py and the tests (small sets rendered on the fly).

A clip is a list of `Shot`s (head pose, fixation, lids, lighting) at a frame rate; rendering it
through a `WebcamSimulator` gives BGR frames. Files: FFV1 in Matroska (bit-exact; OpenCV reads it
back frame-exact) plus a JSON truth file with one record per frame.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path

import cv2
import numpy as np

from gazelink.camera_sim import Lighting, WebcamSimulator, head_rotation
from gazelink.protocol.layout import Site
from gazelink.receiver.animation import blink_open_fraction, Blink
from gazelink.protocol.messages import Eyes
from gazelink.sender.calibration import TargetList


@dataclass(frozen=True)
class Shot:
    """One frame's truth. Positions in the room frame; the head pose is relative to the seat."""

    eye_display: tuple[float, float, float]   # the eye midpoint, display frame
    yaw_deg: float = 0.0
    pitch_deg: float = 0.0
    fixation: tuple[float, float, float] = (0.0, 0.0, 0.0)  # room
    screen_target: tuple[float, float] | None = None  # the on-screen point looked at (display frame)
    openness: tuple[float, float] = (1.0, 1.0)  # (left, right) lid weight
    target: str = ""                          # the remote participant looked at, if any
    blink: int = 0                            # 1-based index of the blink in progress, 0 none
    lighting: Lighting = field(default_factory=Lighting)
    label: str = ""


def to_room(site: Site, p_display: Sequence[float]) -> np.ndarray:
    centre, rot = site.display_pose()
    return centre + rot @ np.asarray(p_display, np.float64)


def render(sim: WebcamSimulator, shots: Sequence[Shot]) -> Iterator[tuple[np.ndarray, Shot]]:
    """The BGR frame of each shot."""
    site = sim.site
    for shot in shots:
        eye = to_room(site, shot.eye_display)
        rot = head_rotation(site, shot.yaw_deg, shot.pitch_deg)
        frame, _ = sim.render(eye, rot, np.asarray(shot.fixation), shot.openness, shot.lighting)
        yield frame, shot


def look_at_screen(site: Site, eye_display: Sequence[float], point: Sequence[float], **kw: object) -> Shot:
    """A shot whose eyes fixate the on-screen point `point` (display frame x, y)."""
    fix = to_room(site, (point[0], point[1], 0.0))
    return Shot(tuple(float(v) for v in eye_display), fixation=tuple(float(v) for v in fix),  # type: ignore[arg-type]
                screen_target=(float(point[0]), float(point[1])), **kw)  # type: ignore[arg-type]


def fixations(site: Site, eye_display: Sequence[float], points: Sequence[Sequence[float]], frames_each: int,
              *, yaw_deg: float = 0.0, pitch_deg: float = 0.0, lighting: Lighting = Lighting(),
              label: str = "", noise_seed: int | None = None) -> list[Shot]:
    """Fixate each on-screen point for `frames_each` frames (sensor noise re-drawn per frame
    when `noise_seed` is given)."""
    out = []
    for i, p in enumerate(points):
        for j in range(frames_each):
            light = lighting
            if noise_seed is not None:
                light = Lighting(**{**asdict(lighting), "seed": noise_seed + i * frames_each + j})
            out.append(look_at_screen(site, eye_display, p, yaw_deg=yaw_deg, pitch_deg=pitch_deg,
                                      lighting=light, label=label))
    return out


def calibration_clip(site: Site, targets: TargetList, fps: float, eye_display: Sequence[float], *,
                     yaw_deg: float = 0.0, lighting: Lighting = Lighting(), noise_seed: int = 0,
                     poses: Mapping[str, tuple[Sequence[float], float]] | None = None) -> list[Shot]:
    """The participant follows a calibration target list: looks at each target from its start
    (after a 2-frame saccade from the previous one) to its end. `poses` gives the eye position
    and head yaw held for each pose label of the targets (`CalibrationTarget.pose`; the rest
    pose "" is `eye_display` and `yaw_deg`); between targets the participant keeps looking at
    the last one, in the pose of the next."""
    where = {"": (tuple(eye_display), yaw_deg), **(poses or {})}
    end = max(t.end_s for t in targets.targets)
    n = int(math.ceil(end * fps))
    out = []
    prev = targets.targets[0]
    for i in range(n):
        t = i / fps
        current = next((tg for tg in targets.targets if tg.start_s <= t < tg.end_s), None)
        upcoming = current or next((tg for tg in targets.targets if tg.start_s > t), prev)
        if current is None:
            shown = prev
        else:
            shown = current if (t - current.start_s) * fps >= 2 or current is prev else prev
            prev = current
        eye, yaw = where[upcoming.pose]
        light = Lighting(**{**asdict(lighting), "seed": noise_seed + i})
        out.append(look_at_screen(site, eye, (shown.x, shown.y), yaw_deg=yaw, lighting=light,
                                  label="calibration"))
    return out


def blink_clip(site: Site, eye_display: Sequence[float], n_frames: int, fps: float, rng: np.random.Generator,
               *, yaw_deg: float = 0.0, lighting: Lighting = Lighting(), interval_s: tuple[float, float] = (1.0, 2.5),
               duration_s: tuple[float, float] = (0.15, 0.35)) -> tuple[list[Shot], list[tuple[int, int]]]:
    """Blinks at random intervals while the gaze wanders over the screen (a new point every
    ~0.7 s); each blink closes and reopens both lids on the animation's profile (closing in 40 %
    of its time). Returns the shots and each blink's (first frame below open, last frame)."""
    period = 1.0 / fps
    blinks: list[tuple[float, float]] = []
    t = rng.uniform(*interval_s) * 0.5
    while t < n_frames * period - 0.5:
        d = rng.uniform(*duration_s)
        blinks.append((t, d))
        t += d + rng.uniform(*interval_s)
    points, t_next, point = [], 0.0, (0.0, 0.0)
    shots = []
    for i in range(n_frames):
        ti = i * period
        if ti >= t_next:
            point = (rng.uniform(-0.2, 0.2), rng.uniform(-0.1, 0.1))
            t_next = ti + rng.uniform(0.5, 0.9)
        o, index = 1.0, 0
        for k, (start, dur) in enumerate(blinks):
            f = blink_open_fraction(Blink(int(start * 1e9), int(dur * 1e9), Eyes.BOTH), int(ti * 1e9), 0.4)
            if f < 1.0:
                o, index = f, k + 1
        light = Lighting(**{**asdict(lighting), "seed": 1000 + i})
        shots.append(look_at_screen(site, eye_display, point, yaw_deg=yaw_deg, openness=(o, o), blink=index,
                                    lighting=light, label="blink"))
        points.append(point)
    truth = []
    for k in range(len(blinks)):
        frames = [i for i, s in enumerate(shots) if s.blink == k + 1]
        if frames:
            truth.append((frames[0], frames[-1]))
    return shots, truth


# --- files ----------------------------------------------------------------------------------------


def shot_record(shot: Shot, index: int, fps: float) -> dict[str, object]:
    d = asdict(shot)
    d["frame"] = index
    d["t_s"] = index / fps
    return d


def shot_from_record(d: dict[str, object]) -> Shot:
    d = dict(d)
    d.pop("frame", None)
    d.pop("t_s", None)
    light = Lighting(**{k: tuple(v) if isinstance(v, list) else v for k, v in d.pop("lighting").items()})  # type: ignore[union-attr]
    kw = {k: tuple(v) if isinstance(v, list) else v for k, v in d.items()}
    return Shot(lighting=light, **kw)  # type: ignore[arg-type]


def write_clip(path: Path, sim: WebcamSimulator, shots: Sequence[Shot], fps: float) -> Path:
    """Render `shots` into `path` (.mkv, FFV1, lossless) and its truth next to it (.json)."""
    path = Path(path)
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"FFV1"), fps, (sim.camera.width, sim.camera.height))
    if not writer.isOpened():
        raise OSError(f"{path}: cannot write an FFV1 video here")
    try:
        for frame, _ in render(sim, shots):
            writer.write(frame)
    finally:
        writer.release()
    truth = {"fps": fps, "site": sim.site.id, "camera": asdict(sim.camera),
             "frames": [shot_record(s, i, fps) for i, s in enumerate(shots)]}
    path.with_suffix(".json").write_text(json.dumps(truth, indent=1))
    return path


def read_truth(path: Path) -> tuple[float, list[Shot]]:
    doc = json.loads(Path(path).with_suffix(".json").read_text())
    return float(doc["fps"]), [shot_from_record(r) for r in doc["frames"]]

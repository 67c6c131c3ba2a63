"""The estimator: one camera frame and its capture time in, the participant's protocol messages out.

    frame ─ landmarks (detect, then track) ─ head pose ─ lids ─ blinks ─ gaze rays (trusted eyes)
          ─ screen point (+ the user's calibration) ─ fixation filter ─ room: snapping or ray cast
          ─ GazeState + BlinkEvents + HeadPose

Pure estimation: no I/O, no clock of its own (capture times come with the frames; a stage timer
may be injected for the latency benchmark). State between frames: the tracked face, the previous
head pose, the lid normalisers, the blink detector, the fixation filter and the target snapper.

Frames of reference: landmarks are image pixels; the head pose and the eye rays are solved in
the camera frame and mapped to the display frame by the camera's configured pose
(sender.camera_config); the calibration correction works on the screen plane (display frame);
the fixation is published in the room frame (protocol.layout).

With no face in view the gaze state says LOST (the last fixation and lids, confidence 0), and it
is still produced every frame, so receivers see the participant idle rather than a silence.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, replace

import numpy as np

from gazelink.protocol.layout import SessionLayout
from gazelink.protocol.messages import BlinkEvent, GazeState, HeadPose
from gazelink.sender.blinks import BlinkDetector, BlinkParams, blink_message
from gazelink.sender.calibration import Profile
from gazelink.sender.camera_config import CameraConfig
from gazelink.sender.capture import HidSample
from gazelink.sender.fixation import FixationParams
from gazelink.sender.gaze_tail import GazeTail
from gazelink.sender.gaze import EyeModel, Ray, combined_ray, eye_rays, plausible_eye, ray_through, screen_hit
from gazelink.sender.head_pose import HeadEstimate, HeadPoseEstimator, PoseParams, head_yaw_deg
from gazelink.sender.landmarks import (LEFT_EYE_CORNERS, RIGHT_EYE_CORNERS, Detection, Eye, Face, FaceOnly,
                                       Landmarker, LandmarkEstimate, Stage, eyes_of)
from gazelink.sender.lids import (FACE_MESH_EYES, IRIS_CONTOUR, EyeContour, EyeSide, LidEstimator, LidParams,
                                  contour_from_landmarks)
from gazelink.sender.limbus import refine_irises
from gazelink.sender.pupil import refine_pupil
from gazelink.sender.room_hit import Hit
from gazelink.sender.snapping import SnapParams, SnapResult

#: Stage names of `FrameResult.timings`, in order (each the stage's end; "start" first).
STAGES = ("start", "landmarks", "head_pose", "lids", "blinks", "gaze", "fixation", "resolve", "end")


@dataclass(frozen=True)
class EstimatorConfig:
    eye: EyeModel = field(default_factory=EyeModel)
    pose: PoseParams = field(default_factory=PoseParams)
    lids: LidParams = field(default_factory=LidParams)
    blinks: BlinkParams = field(default_factory=BlinkParams)
    fixation: FixationParams = field(default_factory=FixationParams)
    snap: SnapParams = field(default_factory=SnapParams)
    #: The gaze error (degrees) snapping allows for when no calibration profile measured one.
    gaze_error_deg: float = 4.0
    #: Never assume the error smaller than this (a profile's leave-one-out error on nine points
    #: can be optimistic).
    min_error_deg: float = 1.5
    #: When the detector finds no face on the whole frame, look again on overlapping half-size
    #: tiles (a face beyond ~1.3 m is too small for the detector's 128×128 input otherwise):
    #: this many tiles per frame, taking turns over the nine (so a frame with nobody in view
    #: costs at most this many more detector runs, and a far face is found within 9 / n frames).
    redetect_tiles_per_frame: int = 1
    tiled_redetect: bool = True
    #: Take each eye's pupil centre from the frame's own pixels (sender.pupil: the dark blob
    #: nearest the iris model's iris centre, sub-pixel) instead of the iris model's iris centre.
    #: Its thresholds are set for our rendered avatar; off by default (docs/sender.md: measured).
    pupil_refinement: bool = False
    #: With `pupil_refinement`, the eyeball model's `iris_depth` is this: the refined point is the
    #: pupil's centre as drawn on the eyeball's surface (our avatar: 12 mm · cos 9°), not the
    #: limbus' centre (bench/bench_accuracy.py --quick: whole set 7.9° → 7.3° median against 10.5 mm).
    pupil_depth: float = 0.0119
    #: Refine each eye's iris centre from the frame's pixels: the limbus edge found along rays
    #: and fitted (sender.limbus); the iris model's centre where that fails.
    limbus_refinement: bool = True

    def __post_init__(self) -> None:
        if not 0 < self.gaze_error_deg <= 45 or not 0 < self.min_error_deg <= 45:
            raise ValueError("gaze_error_deg and min_error_deg must be within 0 .. 45")
        if not 1 <= self.redetect_tiles_per_frame <= 9:
            raise ValueError("redetect_tiles_per_frame must be within 1 .. 9")
        if not 0.003 <= self.pupil_depth <= 0.02:
            raise ValueError("pupil_depth must be within 3 .. 20 mm")


@dataclass(frozen=True, kw_only=True)
class FrameResult:
    """Everything the estimator concluded from one frame (keyword-only: many look alike)."""

    t_ns: int
    gaze: GazeState
    blinks: tuple[BlinkEvent, ...]
    head: HeadPose | None
    landmarks: LandmarkEstimate = LandmarkEstimate(None, Stage.DETECT)
    head_estimate: HeadEstimate | None = None
    #: The combined gaze on the screen plane (display frame, metres) before calibration, and
    #: after calibration and the fixation filter.
    screen_raw: tuple[float, float] | None = None
    screen_point: tuple[float, float] | None = None
    #: The combined gaze direction (display frame, unit) before calibration.
    direction_raw: np.ndarray | None = None
    #: The filtered gaze ray in the room frame (from the eye midpoint).
    ray_room: Ray | None = None
    hit: Hit | None = None
    snap: SnapResult | None = None
    trusted: tuple[bool, bool] = (False, False)
    #: Lid openness as measured this frame (left, right; NaN where unmeasured).
    openness: tuple[float, float] = (math.nan, math.nan)
    #: perf-counter ns at the end of each stage (`STAGES`); a skipped stage repeats the last.
    timings: dict[str, int] = field(default_factory=dict)
    #: The combined gaze on the screen plane after the user's calibration (weighted by the head's
    #: nearness to the calibration pose), before the fixation filter; the raw point without one.
    screen_calibrated: tuple[float, float] | None = None

    @property
    def messages(self) -> list[GazeState | BlinkEvent | HeadPose]:
        """What to publish for this frame: blink events first, then the state and head pose."""
        out: list[GazeState | BlinkEvent | HeadPose] = list(self.blinks)
        out.append(self.gaze)
        if self.head is not None:
            out.append(self.head)
        return out


@dataclass(frozen=True)
class FrameStart:
    """A frame with its face found (`GazeEstimator.start`), waiting for `GazeEstimator.finish`."""

    frame: np.ndarray  # as the estimator sees it (mirrored where the camera is)
    t_ns: int
    face: FaceOnly
    start_ns: int      # the stage timer when the frame was started


def calibrated_direction(profile: Profile | None, eye_display: np.ndarray, raw_point: tuple[float, float],
                         head_rotation_display: np.ndarray | None = None) -> np.ndarray:
    """The gaze direction from the eyes (display frame) through the user's calibration-corrected
    on-screen point (through the raw point without a profile). Given the head's rotation in the
    display frame, the correction is weighted by how near the head is to the calibration pose
    (`Profile.apply_at`: the eyes' distance from the screen, the head's signed turn from facing it)."""
    p = corrected_point(profile, eye_display, raw_point, head_rotation_display)
    return ray_through(eye_display, np.array([p[0], p[1], 0.0])).direction


def corrected_point(profile: Profile | None, eye_display: np.ndarray, raw_point: tuple[float, float],
                    head_rotation_display: np.ndarray | None = None) -> np.ndarray:
    """The on-screen point after the user's calibration (see `calibrated_direction`)."""
    p = np.asarray(raw_point, np.float64)
    if profile is None:
        return p
    if head_rotation_display is None:
        return profile.apply(p)
    return profile.apply_at(p, float(np.asarray(eye_display)[2]), head_yaw_deg(head_rotation_display))


def _tiles(width: int, height: int) -> list[tuple[int, int, int, int]]:
    """Half-size tiles at quarter strides (3 × 3), the centre first: any face smaller than a
    quarter of the frame lies wholly inside one."""
    tw, th = width // 2, height // 2
    xs, ys = (0, width // 4, width - tw), (0, height // 4, height - th)
    tiles = [(x, y, tw, th) for y in ys for x in xs]
    tiles.sort(key=lambda t: (t[0] != xs[1] or t[1] != ys[1]))
    return tiles


def _shifted(det: Detection, dx: float, dy: float) -> Detection:
    x0, y0, x1, y1 = det.box
    kp = np.asarray(det.keypoints, np.float64) + (dx, dy)
    return Detection(det.score, (x0 + dx, y0 + dy, x1 + dx, y1 + dy), kp)


class GazeEstimator:
    """One participant's estimator. `layout`/`site_id` place the camera, screen and room;
    `profile` is the user's calibration (None: uncalibrated); `timer` stamps the stages."""

    def __init__(self, landmarker: Landmarker, camera: CameraConfig, layout: SessionLayout, site_id: str,
                 profile: Profile | None = None, config: EstimatorConfig | None = None,
                 timer: Callable[[], int] = time.perf_counter_ns) -> None:
        self.config = config or EstimatorConfig()
        self.landmarker = landmarker
        self.layout = layout
        self.site = layout.site(site_id)
        self.camera = camera
        self.profile = profile
        self.pose = HeadPoseEstimator(camera, self.site, self.config.pose)
        self.lids = LidEstimator(self.config.lids)
        self.blink_detector = BlinkDetector(self.config.blinks)
        self.tail = _tail(layout, site_id, profile, self.config)
        self.fixation, self.room = self.tail.fixation, self.tail.room
        self._eye_model = (replace(self.config.eye, iris_depth=self.config.pupil_depth)
                           if self.config.pupil_refinement else self.config.eye)
        self._timer = timer
        # `start`'s state (the face tracked from frame to frame) and `finish`'s (the last eyes),
        # apart: the two halves may run on two threads (sender.pipeline)
        self._previous: LandmarkEstimate | None = None  # the last frame's face, without eyes
        self._previous_frame: np.ndarray | None = None  # the frame `_previous` was made from
        self._previous_half: FaceOnly | None = None     # the same, as `Landmarker.face` left it
        self._eyes_before: tuple[Eye | None, Eye | None] = (None, None)
        self._tile_turn = 0
        self._openness = (1.0, 1.0)
        self.frames = 0
        self.lost_frames = 0

    # --- configuration that may change while running -----------------------------------------

    def set_remote_heads(self, heads: Mapping[str, tuple[np.ndarray, np.ndarray]]) -> None:
        """The remote participants' eye midpoints and head rotations (room frame), e.g. from their
        latest HeadPose messages; by default their seats."""
        self.room.set_remote_heads(heads)

    def set_profile(self, profile: Profile | None) -> None:
        """Calibrate from now on with `profile` (a live calibration's fit); the snapping's allowed
        error follows its measured error."""
        self.profile = self.tail.profile = profile

    def set_camera(self, camera: CameraConfig) -> None:
        """The camera delivers frames of another size than configured: rescale its intrinsics."""
        self.camera = camera
        self.pose.set_camera(camera)

    @property
    def blink_count(self) -> int:
        return self.tail.blink_count

    def error_deg(self) -> float:
        """The gaze error snapping allows for (`GazeTail.error_deg`)."""
        return self.tail.error_deg()

    # --- the pipeline ------------------------------------------------------------------------

    def process(self, frame: np.ndarray, t_ns: int) -> FrameResult:
        """One BGR frame captured at `t_ns` (monotonic ns)."""
        return self.finish(self.start(frame, t_ns))

    def start(self, frame: np.ndarray, t_ns: int) -> FrameStart:
        """`process`'s first half: the face in `frame` (detection or tracking, the face mesh or
        its reuse), its eyes not yet. Frames are started in order, each finished after its start;
        the next frame may be started before this one is finished (on another thread: the two
        halves share no state)."""
        start_ns = self._timer()
        self.frames += 1
        if self.camera.mirrored:
            frame = np.ascontiguousarray(frame[:, ::-1])
        self._make_reference()  # where no `idle` came between the frames
        half = self._landmarks(frame)
        self._previous, self._previous_half, self._previous_frame = half.estimate, half, frame
        return FrameStart(frame, t_ns, half, start_ns)

    def _make_reference(self) -> None:
        """The last mesh run's motion reference, left due by `start` (`Landmarker.face`'s
        `defer_reference`): made from the frame the mesh ran on, before the next frame needs it."""
        half = self._previous_half
        if half is not None and half.reference_due and self._previous_frame is not None:
            half = self.landmarker.with_reference(self._previous_frame, half)
            self._previous, self._previous_half = half.estimate, half

    def finish(self, begun: FrameStart) -> FrameResult:
        """`process`'s second half: the eyes (iris model, or its reuse), head pose, lids, blinks,
        gaze, the fixation filter and the room, for frames in the order they were started."""
        stamps = {"start": begun.start_ns}
        frame, t_ns = begun.frame, begun.t_ns
        if self.camera.width != frame.shape[1] or self.camera.height != frame.shape[0]:
            self.set_camera(self.camera.for_frame(frame.shape[1], frame.shape[0]))
        estimate = self.landmarker.with_eyes(frame, begun.face, self._eyes_before)
        self._eyes_before = eyes_of(estimate)
        stamps["landmarks"] = self._timer()
        face = estimate.face
        if face is None:
            return self._lost(t_ns, estimate, stamps)
        if estimate.stage is Stage.DETECT:  # a face found anew: its pose may be any
            self.pose.reset()
        head = self.pose.estimate(face.landmarks)
        stamps["head_pose"] = self._timer()
        left_contour, right_contour = self._contours(face)
        lid = self.lids.update(t_ns, left_contour, right_contour)
        openness = (lid.openness_left, lid.openness_right)
        stamps["lids"] = self._timer()
        step = self.blink_detector.update(t_ns, *openness)
        events = []
        for event in step.events:
            if event.publish:
                events.append(blink_message(event, self.tail.next_blink()))
        stamps["blinks"] = self._timer()
        left, right = (o if math.isfinite(o) else prev for o, prev in zip(openness, self._openness, strict=True))
        self._openness = (left, right)
        direction, direction_raw, raw, eye_display = None, None, None, None
        screen_calibrated = None
        if head is not None:
            eye_display = head.display.position
            le, re_ = face.left_eye, face.right_eye
            iris_l, iris_r = self.iris_centres(frame, face)
            rays = eye_rays(head.camera, self.camera, iris_l, iris_r, self._eye_model,
                            aperture_left_px=None if le is None else le.lid_contour[:, :2],
                            aperture_right_px=None if re_ is None else re_.lid_contour[:, :2])
            usable = (step.trusted[0] and le is not None and plausible_eye(le.lid_contour, le.iris_center),
                      step.trusted[1] and re_ is not None and plausible_eye(re_.lid_contour, re_.iris_center))
            ray_cam = combined_ray(rays, head.camera, usable)
            if ray_cam is not None:
                c_pos, c_rot = self.pose.cam_in_display
                ray_d = ray_cam.transformed(c_pos, c_rot)
                raw = screen_hit(ray_d)
                if raw is not None:
                    direction_raw = ray_d.direction
                    corrected = corrected_point(self.profile, eye_display, raw, head.display.rotation)
                    screen_calibrated = (float(corrected[0]), float(corrected[1]))
                    direction = ray_through(eye_display, np.array([corrected[0], corrected[1], 0.0])).direction
        stamps["gaze"] = self._timer()
        sample = self.tail.filter(t_ns, direction, face.score)
        stamps["fixation"] = self._timer()
        out = self.tail.resolve(sample, eye_display, self._openness)
        stamps["resolve"] = self._timer()
        head_msg = head.message() if head is not None else None
        stamps["end"] = self._timer()
        return FrameResult(t_ns=t_ns, gaze=out.gaze, blinks=tuple(events), head=head_msg, landmarks=estimate,
                           head_estimate=head, screen_raw=raw, screen_point=out.screen_point,
                           direction_raw=direction_raw, ray_room=out.ray_room, hit=out.hit, snap=out.snap,
                           trusted=step.trusted, openness=openness, timings=_fill(stamps),
                           screen_calibrated=screen_calibrated if screen_calibrated is not None else raw)

    def idle(self) -> None:
        """Between frames (after the last one's messages went out): work the next frame would
        otherwise do on its way to a published sample, done now — the motion reference of the
        last frame's mesh run, made off the path of the frames the mesh runs on (the slowest:
        the p99's), and the face mesh's periodic refresh, run on the last frame
        (`Landmarker.refresh`). Nothing when none is due."""
        self._make_reference()
        if self._previous is not None and self._previous_frame is not None \
                and self.landmarker.refresh_due(self._previous):
            self._previous = self.landmarker.refresh(self._previous_frame, self._previous)
        self._previous_frame = None  # once per frame

    def warm_up(self) -> None:
        """Just before a frame is due (a few milliseconds): a throw-away run of the landmark
        models every frame needs, so the frame does not find their threads asleep and their
        weights out of the caches (`Landmarker.warm_up`)."""
        self.landmarker.warm_up()

    def _landmarks(self, frame: np.ndarray) -> FaceOnly:
        half = self.landmarker.face(frame, self._previous, defer_reference=True)
        if half.estimate.face is not None or not self.config.tiled_redetect:
            return half
        h, w = frame.shape[:2]
        tiles = _tiles(w, h)
        turn = [tiles[(self._tile_turn + k) % len(tiles)] for k in range(self.config.redetect_tiles_per_frame)]
        self._tile_turn = (self._tile_turn + len(turn)) % len(tiles)
        for x, y, tw, th in turn:
            found = self.landmarker.detector.detect(np.ascontiguousarray(frame[y:y + th, x:x + tw]))
            if not found:
                continue
            det = _shifted(found[0], x, y)
            roi = det.roi(self.landmarker.config.face_roi_scale)
            # seed tracking with the tile's detection: the landmarker tracks from `next_roi`
            seed = Face(np.zeros((468, 3), np.float32), det.score, roi, roi, None, None)
            tracked = self.landmarker.face(frame, LandmarkEstimate(seed, Stage.DETECT, det), defer_reference=True)
            if tracked.estimate.face is not None:
                self._tile_turn = 0  # next time, the centre first again
                return FaceOnly(LandmarkEstimate(tracked.estimate.face, Stage.DETECT, det), tracked.mesh_landmarks,
                                tracked.reference_due)
            break  # the mesh rejected the detector's face: nothing better on the other tiles
        return half

    def iris_centres(self, frame: np.ndarray, face: Face) -> tuple[np.ndarray | None, np.ndarray | None]:
        """Per eye (left, right): the iris model's iris centre, or the pupil refined from the
        frame's pixels where that is configured and a pupil is seen."""
        out: list[np.ndarray | None] = []
        sides = ((face.left_eye, LEFT_EYE_CORNERS), (face.right_eye, RIGHT_EYE_CORNERS))
        seen = [eye for eye, _ in sides if eye is not None]
        # both eyes in one pass (sender.limbus.refine_irises: the same result as one at a time)
        limbi = iter(refine_irises(frame, [(eye.iris_center, eye.iris_radius, eye.lid_contour[:, :2]) for eye in seen])
                     if self.config.limbus_refinement else [None] * len(seen))
        for eye, corners in sides:
            if eye is None:
                out.append(None)
                continue
            centre = eye.iris_center
            limbus = next(limbi)
            if limbus is not None:
                centre = limbus.centre
            if self.config.pupil_refinement:
                refined = refine_pupil(frame, face.landmarks[list(corners), :2], centre)
                if refined is not None:
                    centre = refined
            out.append(centre)
        return out[0], out[1]

    @staticmethod
    def _contours(face: Face) -> tuple[EyeContour, EyeContour]:
        """Per eye (left, right): the iris model's finer lid contour, or the face mesh's."""
        sides: tuple[tuple[Eye | None, EyeSide], ...] = ((face.left_eye, "left"), (face.right_eye, "right"))
        out = []
        for eye, side in sides:
            if eye is not None:
                out.append(contour_from_landmarks(eye.contour, IRIS_CONTOUR))
            else:
                out.append(contour_from_landmarks(face.landmarks, FACE_MESH_EYES[side]))
        return out[0], out[1]

    def _lost(self, t_ns: int, estimate: LandmarkEstimate, stamps: dict[str, int]) -> FrameResult:
        self.lost_frames += 1
        self.pose.reset()
        self.blink_detector.reset()
        out = self.tail.lost(t_ns, self._openness)
        stamps["end"] = self._timer()
        return FrameResult(t_ns=t_ns, gaze=out.gaze, blinks=(), head=None, landmarks=estimate, snap=out.snap,
                           timings=_fill(stamps))


def _tail(layout: SessionLayout, site_id: str, profile: Profile | None, config: EstimatorConfig) -> GazeTail:
    return GazeTail(layout, site_id, profile, fixation=config.fixation, snap=config.snap,
                    gaze_error_deg=config.gaze_error_deg, min_error_deg=config.min_error_deg)


def _fill(stamps: dict[str, int]) -> dict[str, int]:
    out, last = {}, stamps["start"]
    for name in STAGES:
        last = stamps.get(name, last)
        out[name] = last
    out["end"] = stamps.get("end", last)
    return out


class HidEstimator:
    """The HID eye tracker's samples (sender.capture.HidSample: gaze point on the screen, eye
    positions, blinks — all in the display frame already) through the same tail as the camera
    pipeline (`GazeTail`: fixation filter, room resolution, blink counter, LOST)."""

    def __init__(self, layout: SessionLayout, site_id: str, profile: Profile | None = None,
                 config: EstimatorConfig | None = None,
                 timer: Callable[[], int] = time.perf_counter_ns) -> None:
        self.config = config or EstimatorConfig()
        self.site = layout.site(site_id)
        self.profile = profile
        self.tail = _tail(layout, site_id, profile, self.config)
        self.fixation, self.room = self.tail.fixation, self.tail.room
        self._timer = timer
        self._eye = self.site.default_viewer_eye()

    @property
    def blink_count(self) -> int:
        return self.tail.blink_count

    def error_deg(self) -> float:
        return self.tail.error_deg()

    def process(self, sample: HidSample | None, t_ns: int) -> FrameResult:
        """One HidSample (None: the tracker sent nothing in time — LOST)."""
        stamps = {"start": self._timer()}
        if sample is None:
            out = self.tail.lost(t_ns, (1.0, 1.0))
            stamps["end"] = self._timer()
            return FrameResult(t_ns=t_ns, gaze=out.gaze, blinks=(), head=None, snap=out.snap, timings=_fill(stamps))
        s = sample
        events = [BlinkEvent(max(int(start), 0), min(int(duration), 5_000_000_000), eyes, self.tail.next_blink())
                  for eyes, start, duration in s.blinks]
        present = [np.asarray(e, np.float64) for e in (s.left_eye, s.right_eye) if e is not None]
        if present:
            self._eye = np.mean(present, axis=0)
        elif s.head is not None:
            self._eye = np.asarray(s.head, np.float64)
        openness = (1.0 if s.left_eye is not None else 0.0, 1.0 if s.right_eye is not None else 0.0)
        direction, direction_raw, raw = None, None, s.gaze
        if raw is not None and present and self._eye[2] > 0.05:
            direction_raw = ray_through(self._eye, np.array([raw[0], raw[1], 0.0])).direction
            direction = calibrated_direction(self.profile, self._eye, raw)
        stamps["gaze"] = self._timer()
        fs = self.tail.filter(t_ns, direction, 1.0)
        stamps["fixation"] = self._timer()
        out = self.tail.resolve(fs, self._eye, openness)
        stamps["resolve"] = self._timer()
        stamps["end"] = self._timer()
        return FrameResult(t_ns=t_ns, gaze=out.gaze, blinks=tuple(events), head=None,
                           screen_raw=None if raw is None else (float(raw[0]), float(raw[1])),
                           screen_point=out.screen_point, direction_raw=direction_raw, ray_room=out.ray_room,
                           hit=out.hit, snap=out.snap, trusted=(s.left_eye is not None, s.right_eye is not None),
                           openness=openness, timings=_fill(stamps))

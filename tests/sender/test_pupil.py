"""sender.pupil on our avatar rendered with known gaze (gazelink.camera_sim), eye regions from the
real landmark models."""

from __future__ import annotations

import math

import numpy as np
import pytest

from tests.support import clips
from gazelink.camera_sim import head_rotation
from gazelink.sender.landmarks import LEFT_EYE_CORNERS, RIGHT_EYE_CORNERS
from gazelink.sender.pupil import measure_eye, refine_pupil
from tests.sender.closed_loop import REST, SITE, landmarker, layout, quiet, sim  # noqa: F401


def true_pupils(sim, shot) -> list[np.ndarray]:  # noqa: F811
    """The pupil's centre in the image per eye (left, right): the pupil disc's centre on each
    eyeball, which looks along the line to the fixation."""
    site = sim.site
    position = clips.to_room(site, shot.eye_display)
    rotation = head_rotation(site, shot.yaw_deg, shot.pitch_deg)
    fixation = np.asarray(shot.fixation, np.float64)
    eye = sim.model.eye
    out = []
    for c_head in sim.model.eye_centres:  # left eye (+x) first
        c = position + rotation @ c_head
        d = (fixation - c) / np.linalg.norm(fixation - c)
        out.append(sim.project(c + d * eye.radius * math.cos(math.radians(eye.pupil_angle_deg))))
    return out


@pytest.mark.parametrize("yaw,point", [(0.0, (0.0, 0.0)), (0.0, (-0.2, 0.1)), (20.0, (0.15, -0.08))])
def test_refined_pupil_lands_on_the_rendered_pupil(sim, landmarker, yaw, point):  # noqa: F811
    shot = clips.look_at_screen(sim.site, REST, point, yaw_deg=yaw, lighting=quiet())
    frame, _ = next(iter(clips.render(sim, [shot])))
    face = landmarker.estimate(frame).face
    assert face is not None
    for eye, corners, truth in ((face.left_eye, LEFT_EYE_CORNERS, 0), (face.right_eye, RIGHT_EYE_CORNERS, 1)):
        assert eye is not None
        want = true_pupils(sim, shot)[truth]
        got = refine_pupil(frame, face.landmarks[list(corners), :2], eye.iris_center)
        assert got is not None
        # across to within half a pixel (the iris model: up to ~1.2 px here); a little low, as the
        # upper lid, which follows the gaze, covers the pupil's top when the eyes look down
        err = got - want
        assert abs(err[0]) < 0.5 and -0.3 < err[1] < 0.8, (err, eye.iris_center - want)


def test_no_pupil_in_a_closed_eye_or_a_blank_patch(sim, landmarker):  # noqa: F811
    shot = clips.look_at_screen(sim.site, REST, (0.0, 0.0), openness=(0.0, 0.0), lighting=quiet())
    frame, _ = next(iter(clips.render(sim, [shot])))
    face = landmarker.estimate(frame).face
    assert face is not None
    corners = face.landmarks[list(LEFT_EYE_CORNERS), :2]
    assert refine_pupil(frame, corners, corners.mean(axis=0)) is None
    grey = np.full((120, 160, 3), 128, np.uint8)
    assert refine_pupil(grey, np.array([[60.0, 60.0], [100.0, 60.0]]), np.array([80.0, 60.0])) is None
    assert measure_eye(grey, (80.0, 60.0), 64.0, np.array([80.0, 60.0])) is None


def test_measure_eye_gives_pupil_inside_the_opening(sim, landmarker):  # noqa: F811
    shot = clips.look_at_screen(sim.site, REST, (0.1, 0.05), lighting=quiet())
    frame, _ = next(iter(clips.render(sim, [shot])))
    face = landmarker.estimate(frame).face
    c = face.landmarks[list(RIGHT_EYE_CORNERS), :2].astype(np.float64)
    size = 1.6 * float(np.linalg.norm(c[1] - c[0]))
    obs = measure_eye(frame, tuple(c.mean(axis=0)), size, face.right_eye.iris_center)
    assert obs is not None
    assert obs.pupil_area > 3 and obs.opening_area > 4 * obs.pupil_area
    assert np.allclose(obs.pupil, refine_pupil(frame, c, face.right_eye.iris_center))
    # the opening's reference: its centroid across, the lower lid below the pupil
    assert abs(obs.opening[0] - obs.pupil[0]) < 0.5 * size and obs.opening[1] > obs.pupil[1]

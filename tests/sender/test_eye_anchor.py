"""Why the raw gaze is compressed vertically, on our rendered avatar through the real models: the
iris model's lid contour — the eyeball centre's anchor (sender.gaze) — moves with its iris, up
and down as well as across, so a centre anchored on it follows the iris and the eye's turn is
measured short (bench/fit_eye_model.py's vertical-gain figures); and the refitted eye model
(sender.gaze.MESH_EYE_MODEL) with MESH_FACE's poses still follows the eyes both ways."""

from __future__ import annotations

import numpy as np

from tests.support import clips
from gazelink.sender.estimator import EstimatorConfig, GazeEstimator
from gazelink.sender.gaze import MESH_EYE_MODEL, EyeModel
from gazelink.sender.head_pose import MESH_FACE, PoseParams
from tests.sender.closed_loop import CAMERA, REST, SITE, landmarker, layout, quiet, render_shots, sim  # noqa: F401

MS = 1_000_000
#: Straight up and down the screen's middle, then across (display frame, metres).
POINTS = [(0.0, 0.12), (0.0, -0.12), (-0.22, 0.0), (0.22, 0.0)]
FRAMES_EACH = 3


def looks(sim, layout, landmarker, config: EstimatorConfig):
    """Per target: the mean raw on-screen point, and per eye the mean iris centre and lid-contour
    centroid (pixels), over its frames but the first (the saccade's)."""
    shots = clips.fixations(layout.site(SITE), REST, POINTS, FRAMES_EACH, lighting=quiet(), noise_seed=5)
    est = GazeEstimator(landmarker, CAMERA, layout, SITE, config=config)
    raw, iris, lids = [], [], []
    for i, frame in enumerate(render_shots(sim, shots)):
        r = est.process(frame, i * 33 * MS)
        if i % FRAMES_EACH == 0:
            continue
        face = r.landmarks.face
        assert face is not None and face.left_eye is not None and face.right_eye is not None
        assert r.screen_raw is not None
        raw.append(r.screen_raw)
        iris.append(np.array(est.iris_centres(frame, face)))
        lids.append(np.array([face.left_eye.lid_contour[:, :2].mean(axis=0),
                              face.right_eye.lid_contour[:, :2].mean(axis=0)]))
    n = FRAMES_EACH - 1
    return (np.array(raw).reshape(len(POINTS), n, 2).mean(axis=1),
            np.array(iris).reshape(len(POINTS), n, 2, 2).mean(axis=1),
            np.array(lids).reshape(len(POINTS), n, 2, 2).mean(axis=1))


def test_the_lid_contour_follows_the_iris_so_the_anchored_gaze_is_short_vertically(sim, layout, landmarker):
    raw, iris, lids = looks(sim, layout, landmarker, EstimatorConfig())
    # image y grows downwards: looking up puts the iris higher in the image, in both eyes
    iris_move = iris[1, :, 1] - iris[0, :, 1]
    lid_move = lids[1, :, 1] - lids[0, :, 1]
    assert np.all(iris_move > 1.5)
    # the lid contour's centroid goes with it most of the way (bench: 0.63 of it), in each eye
    assert np.all(lid_move > 0.5 * iris_move) and np.all(lid_move < 0.9 * iris_move)
    # and across, a smaller share (bench: 0.38); the camera faces the viewer, so looking to the
    # screen's right moves the iris to the image's left
    across = (iris[2, :, 0] - iris[3, :, 0], lids[2, :, 0] - lids[3, :, 0])
    assert np.all(across[0] > 3.0) and np.all(across[1] > 0.15 * across[0]) and np.all(across[1] < 0.6 * across[0])
    # the anchored gaze (the default model) spans well under half of the 24 cm looked up and down;
    # the centres from the head pose alone span more of it
    span = raw[0, 1] - raw[1, 1]
    assert 0.02 < span < 0.5 * 0.24
    unanchored, _, _ = looks(sim, layout, landmarker,
                             EstimatorConfig(eye=EyeModel(anchor_weight=0.0, anchor_weight_vertical=0.0)))
    assert unanchored[0, 1] - unanchored[1, 1] > span + 0.06


def test_the_refitted_pair_follows_the_eyes_both_ways(sim, layout, landmarker):
    raw, _, _ = looks(sim, layout, landmarker,
                      EstimatorConfig(eye=MESH_EYE_MODEL, pose=PoseParams(face_model=MESH_FACE)))
    today, _, _ = looks(sim, layout, landmarker, EstimatorConfig())
    span = raw[0, 1] - raw[1, 1]
    assert 0.06 < span < 0.6 * 0.24
    # its 12.5 mm limbus depth (10.5 mm today) shortens each eye turn: the 44 cm across spans
    # less than today's (measured 30.1 against 33.8 cm)
    across, across_today = raw[3, 0] - raw[2, 0], today[3, 0] - today[2, 0]
    assert 0.25 < across < across_today - 0.02

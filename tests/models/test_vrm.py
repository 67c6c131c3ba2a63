"""VRM 0.x lookAt degree maps: their Hermite `curve` evaluated as UniVRM (Unity's AnimationCurve)
does, on curves whose values are known in closed form, and on a real file's maps."""

import copy
import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from gazelink.models.gltf import load_avatar
from gazelink.models.gltf_document import GltfDocument
from gazelink.models.vrm import LINEAR_CURVE, FaceError, RangeMap, describe_range, hermite_curve, read_face

AVATARS = Path(__file__).parents[1] / "assets" / "avatars"
XS = np.linspace(0.0, 1.0, 41)
#: Both end slopes 0: Hermite's h01, the smoothstep 3x² − 2x³.
EASE = (0.0, 0.0, 0.0, 0.0, 1.0, 1.0, 0.0, 0.0)


def cubic_keys(times):
    """Keys on f(x) = x³ (value and slope 3x² at each time): a cubic Hermite spline
    reproduces a cubic exactly, whatever the spacing of its keys."""
    return tuple(v for t in times for v in (t, t ** 3, 3 * t * t, 3 * t * t))


def test_the_linear_curve_univrm_writes_is_the_line():
    assert [hermite_curve(LINEAR_CURVE, x) for x in XS] == pytest.approx(list(XS), abs=1e-12)


def test_zero_end_slopes_give_smoothstep():
    assert [hermite_curve(EASE, x) for x in XS] == pytest.approx([3 * x * x - 2 * x ** 3 for x in XS], abs=1e-12)
    assert hermite_curve(EASE, 0.25) == pytest.approx(0.15625)


@pytest.mark.parametrize("times", [(0.0, 1.0), (0.0, 0.3, 1.0), (0.0, 0.1, 0.55, 0.6, 1.0)])
def test_a_cubic_is_reproduced_across_unevenly_spaced_keys(times):
    keys = cubic_keys(times)
    assert [hermite_curve(keys, x) for x in XS] == pytest.approx([x ** 3 for x in XS], abs=1e-12)


def test_keys_are_taken_in_time_order():
    keys = cubic_keys((0.0, 0.3, 1.0))
    shuffled = keys[8:] + keys[:4] + keys[4:8]
    assert [hermite_curve(shuffled, x) for x in XS] == pytest.approx([x ** 3 for x in XS], abs=1e-12)


def test_outside_its_keys_the_curve_holds_the_end_values():
    keys = (0.2, 0.1, 0.0, 1.0, 0.8, 0.7, 1.0, 0.0)
    assert hermite_curve(keys, 0.0) == 0.1 and hermite_curve(keys, 0.19) == 0.1
    assert hermite_curve(keys, 0.81) == 0.7 and hermite_curve(keys, 1.0) == 0.7
    assert hermite_curve((0.5, 0.4, 0.0, 0.0), 0.9) == 0.4  # one key: a constant
    assert hermite_curve((), 0.5) == 0.0  # no keys: Unity's empty curve


def test_an_infinite_tangent_is_a_step():
    keys = (0.0, 0.2, 0.0, math.inf, 1.0, 0.9, 0.0, 0.0)
    assert hermite_curve(keys, 0.5) == 0.2 and hermite_curve(keys, 0.999) == 0.2
    assert hermite_curve(keys, 1.0) == 0.9


def test_a_map_scales_its_curve_by_the_ranges_and_clamps():
    m = RangeMap(input_deg=45.0, output=10.0, curve=EASE)
    assert m.map(22.5) == pytest.approx(5.0)
    assert m.map(11.25) == pytest.approx(1.5625)
    assert m.map(-11.25) == pytest.approx(1.5625)  # the angle's size, as UniVRM passes it
    assert m.map(80.0) == pytest.approx(10.0)
    assert m.limit == pytest.approx(10.0)
    assert RangeMap(0.0, 10.0, EASE).map(5.0) == 0.0 and RangeMap(0.0, 10.0, EASE).limit == 0.0


def test_the_limit_of_a_curve_that_overshoots_is_its_highest_point():
    # slope 4 leaving (0, 0), flat into (1, 1): f = 2x³ − 5x² + 4x, highest at x = 2/3 (28/27)
    m = RangeMap(90.0, 12.0, (0.0, 0.0, 0.0, 4.0, 1.0, 1.0, 0.0, 0.0))
    assert m.map(60.0) == pytest.approx(12.0 * 28 / 27)
    assert m.limit == pytest.approx(12.0 * 28 / 27, rel=1e-5)
    assert "outer 90°→12° on a curve, at most 12.4" in describe_range(_look_with(horizontal_outer=m))


def _suzanne():
    return GltfDocument(AVATARS / "vrm0_suzanne.vrm").doc


def _look_with(**maps):
    return replace(read_face(_suzanne()).look_at, **maps)


def test_a_real_files_maps_are_univrms_lines():
    """vrm0_suzanne.vrm (VRM Add-on for Blender's export) writes UniVRM's linear curve on all
    four maps: read as keyframes, each map is the straight line to its yRange."""
    look = read_face(_suzanne()).look_at
    maps = {"inner": (look.horizontal_inner, 8.0), "outer": (look.horizontal_outer, 12.0),
            "down": (look.vertical_down, 10.0), "up": (look.vertical_up, 10.0)}
    for name, (m, y_range) in maps.items():
        assert m.curve == LINEAR_CURVE, name
        assert m.input_deg == 90.0 and m.output == y_range, name
        for angle in (0.0, 7.5, 30.0, 61.0, 90.0, 130.0):
            assert m.map(angle) == pytest.approx(min(angle, 90.0) / 90.0 * y_range, abs=1e-9), (name, angle)
        assert m.limit == pytest.approx(y_range)
    assert "curve" not in describe_range(look)


def test_a_real_file_with_a_curve_read_from_its_json():
    """The same file with an ease curve on its outer map: the map follows the curve, and the
    note says the curve bounds the bone turn."""
    doc = copy.deepcopy(_suzanne())
    doc["extensions"]["VRM"]["firstPerson"]["lookAtHorizontalOuter"]["curve"] = list(EASE)
    face = read_face(doc)
    assert face.look_at.horizontal_outer.map(45.0) == pytest.approx(6.0)
    assert face.look_at.horizontal_outer.map(22.5) == pytest.approx(12.0 * 0.15625)
    assert face.look_at.horizontal_inner.curve == LINEAR_CURVE
    assert any("curve" in n for n in face.notes)


@pytest.mark.parametrize("curve", [[0, 0, 0], [0, 0, 0, 1, 1], "linear", [0, 0, 0, True], [0, float("nan"), 0, 1]])
def test_a_malformed_curve_is_named(curve):
    doc = json.loads(json.dumps(_suzanne()))
    doc["extensions"]["VRM"]["firstPerson"]["lookAtVerticalUp"]["curve"] = curve
    with pytest.raises(FaceError, match="lookAtVerticalUp curve"):
        read_face(doc)


def test_a_bone_eye_stops_where_its_curve_peaks():
    """A bone-lookAt VRM 0.x avatar whose outer map overshoots: the left eye, sent far to its
    left, turns to the curve's highest point (12° · 28/27), not to the map's end (12°)."""
    from gazelink.receiver import animation, scene

    model = load_avatar(AVATARS / "derived" / "vrm0_suzanne_face.vrm")
    peak = RangeMap(90.0, 12.0, (0.0, 0.0, 0.0, 4.0, 1.0, 1.0, 0.0, 0.0))
    model = replace(model, look_at=replace(model.look_at, horizontal_outer=peak))
    state = replace(animation.initial_state(np.zeros(3), np.eye(3)), fixation=np.array([1.0, 0.0, 0.8]))
    left = scene.eye_lines_head(state, model)[0]
    assert math.degrees(math.atan2(left[0], left[2])) == pytest.approx(12.0 * 28 / 27, abs=0.01)


def test_a_real_files_curves_pass_through_their_keys_with_their_slopes():
    """vrm0_godette.vrm (UniVRM-era export, used unchanged) curves two of its maps: the curve
    meets each key's value, leaves and reaches each key at its tangent, and the map scales it
    by xRange and yRange; its linear maps stay lines."""
    look = read_face(GltfDocument(AVATARS / "vrm0_godette.vrm").doc).look_at
    outer, up = look.horizontal_outer, look.vertical_up
    assert (outer.input_deg, outer.output, up.output) == (90.0, 7.1, 2.9)
    assert look.horizontal_inner.curve is None and look.vertical_down.curve == LINEAR_CURVE
    for m in (outer, up):
        keys = np.asarray(m.curve).reshape(-1, 4)
        assert len(keys) == 3
        for t, v, tan_in, tan_out in keys:
            assert hermite_curve(m.curve, t) == pytest.approx(v, abs=1e-9)
            assert m.map(t * 90.0) == pytest.approx(v * m.output, abs=1e-7)
            h = 1e-6
            if t > 0:
                assert (v - hermite_curve(m.curve, t - h)) / h == pytest.approx(tan_in, abs=1e-4)
            if t < 1:
                assert (hermite_curve(m.curve, t + h) - v) / h == pytest.approx(tan_out, abs=1e-4)
        values = [hermite_curve(m.curve, x) for x in XS]
        assert all(b >= a for a, b in zip(values, values[1:], strict=False))  # these two rise throughout
    assert outer.limit == pytest.approx(1.050003 * 7.1, rel=1e-6)

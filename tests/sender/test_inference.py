"""sender.inference: what the OpenVINO path returns — the graph's outputs, equal to OpenVINO's own
infer() dict, owned by the caller (a later run does not change them) — on the real models."""

from __future__ import annotations

import numpy as np
import pytest

from gazelink.models import registry
from gazelink.sender import inference

pytestmark = pytest.mark.skipif("openvino" not in inference.available_backends(),
                                reason="openvino is not installed")


def _inputs(model: inference.InferenceModel, n: int) -> list[np.ndarray]:
    rng = np.random.default_rng(17)
    return [rng.random(model.input_shape, dtype=np.float32) for _ in range(n)]


def _reference(model: inference.OpenVinoModel, x: np.ndarray) -> tuple[np.ndarray, ...]:
    """OpenVINO's high-level call: inputs dispatched by the dict, outputs copied out."""
    result = model._request.infer({0: x})
    return tuple(result[o] for o in model._outputs)


@pytest.mark.parametrize("name", [registry.IRIS_LANDMARKS, registry.FACE_LANDMARKS])
def test_openvino_outputs_equal_its_infer_dict_and_belong_to_the_caller(name):
    model = inference.load_model(registry.model_path(name), "openvino")
    assert isinstance(model, inference.OpenVinoModel)
    a, b = _inputs(model, 2)
    first = model(a)
    kept = tuple(o.copy() for o in first)
    second = model(b)
    for got, want in zip(first, kept, strict=True):
        np.testing.assert_array_equal(got, want)  # not overwritten by the second run
    for got, want in zip(second, _reference(model, b), strict=True):
        assert got.dtype == want.dtype and got.shape == want.shape
        np.testing.assert_array_equal(got, want)
    assert not np.array_equal(first[0], second[0])


def test_openvino_lanes_give_each_input_its_own_outputs():
    path = registry.model_path(registry.IRIS_LANDMARKS)
    one = inference.load_model(path, "openvino")
    two = inference.load_model(path, "openvino", lanes=2)
    xs = _inputs(one, 3)  # an odd count: the last chunk uses one lane
    for got, want in zip(two.run_many(xs), [one(x) for x in xs], strict=True):
        for g, w in zip(got, want, strict=True):
            np.testing.assert_allclose(g, w, rtol=0, atol=1e-4)


def test_a_float64_or_strided_input_is_taken_as_float32():
    model = inference.load_model(registry.model_path(registry.IRIS_LANDMARKS), "openvino")
    x = _inputs(model, 1)[0]
    wide = np.repeat(x.astype(np.float64), 2, axis=-1)[..., ::2]  # float64, not contiguous
    for got, want in zip(model(wide), model(x), strict=True):
        np.testing.assert_array_equal(got, want)


@pytest.mark.parametrize("name", [registry.IRIS_LANDMARKS, registry.quantized(registry.IRIS_LANDMARKS)])
def test_openvino_pairs_run_two_inputs_as_one_batch_with_each_ones_own_outputs(name):
    path = registry.model_path(name)
    one = inference.load_model(path, "openvino")
    paired = inference.load_model(path, "openvino", pairs=True)
    a, b, c = _inputs(one, 3)
    got = paired.run_many([a, b])
    assert len(got) == 2
    for outputs, x in zip(got, (a, b), strict=True):
        for g, w in zip(outputs, one(x), strict=True):
            assert g.shape == w.shape and g.dtype == w.dtype
            np.testing.assert_array_equal(g, w)  # batching changes no output: bit for bit
    kept = [tuple(o.copy() for o in outputs) for outputs in got]
    paired.run_many([c, a])  # the outputs belong to the caller: a later pair leaves them alone
    for outputs, want in zip(got, kept, strict=True):
        for g, w in zip(outputs, want, strict=True):
            np.testing.assert_array_equal(g, w)
    for g, w in zip(paired.run_many([c])[0], one(c), strict=True):  # one input: the batch-1 network
        np.testing.assert_array_equal(g, w)


def _astronaut_crop(n: int) -> np.ndarray:
    """A real BGR uint8 crop of the astronaut photo's face, n×n."""
    import cv2
    from skimage import data

    from gazelink.sender.landmarks import Roi

    frame = np.ascontiguousarray(cv2.cvtColor(data.astronaut(), cv2.COLOR_RGB2BGR))
    return Roi((224.0, 128.0), 140.0, 0.05).crop(frame, n)


@pytest.mark.parametrize("name,value_range", [(registry.FACE_LANDMARKS, (0.0, 1.0)),
                                              (registry.ATTENTION_LANDMARKS, (0.0, 1.0)),
                                              (registry.quantized(registry.IRIS_LANDMARKS), (0.0, 1.0)),
                                              (registry.FACE_DETECTOR, (-1.0, 1.0))])
def test_a_u8_model_scales_the_crop_in_its_graph_as_the_float_blob_does(name, value_range):
    from gazelink.sender.landmarks.models import _blob

    path = registry.model_path(name)
    plain = inference.load_model(path, "openvino", precision="int8" if "int8" in name else "f32")
    u8 = inference.load_model(path, "openvino", precision="int8" if "int8" in name else "f32", u8_range=value_range)
    assert plain.input_dtype == np.float32 and u8.input_dtype == np.uint8
    n = plain.input_shape[2]
    assert u8.input_shape == (1, n, n, 3)  # NHWC: the crop as OpenCV gives it
    crop = _astronaut_crop(n)
    got, want = u8(crop[None]), plain(_blob(crop, *value_range))
    for g, w in zip(got, want, strict=True):
        assert g.shape == w.shape and g.dtype == w.dtype
        if "int8" in name:  # its quantized first layer takes the same values either way
            np.testing.assert_array_equal(g, w)
        # the f32 graphs: the same inputs in another order of float operations, outputs within a
        # few 1e-4 of their own scale (landmarks in crop pixels, scores as logits)
        np.testing.assert_allclose(g, w, rtol=0, atol=2e-3 * max(1.0, float(np.abs(w).max())))
    # a channel swap, or a wrong range, would move the outputs far more than that
    swapped = u8(np.ascontiguousarray(crop[None, ..., ::-1]))
    assert max(float(np.abs(s - w).max()) for s, w in zip(swapped, want, strict=True)) > 0.05


def test_a_u8_pair_gives_each_crop_its_batch_of_one_outputs():
    path = registry.model_path(registry.quantized(registry.IRIS_LANDMARKS))
    one = inference.load_model(path, "openvino", precision="int8", u8_range=(0.0, 1.0))
    paired = inference.load_model(path, "openvino", precision="int8", u8_range=(0.0, 1.0), pairs=True)
    a = _astronaut_crop(64)[None]
    b = np.ascontiguousarray(a[:, :, ::-1])  # the mirrored crop, as the left eye's
    for outputs, x in zip(paired.run_many([a, b]), (a, b), strict=True):
        for g, w in zip(outputs, one(x), strict=True):
            np.testing.assert_array_equal(g, w)


def test_onnxruntime_refuses_a_u8_range():
    with pytest.raises(ValueError, match="u8_range needs openvino"):
        inference.load_model(registry.model_path(registry.IRIS_LANDMARKS), "onnxruntime", u8_range=(0.0, 1.0))


def test_the_landmark_stage_gives_uint8_crops_to_the_int8_iris_model_only():
    from gazelink.sender.landmarks import load_landmarker

    lmk = load_landmarker("openvino")  # int8: the iris model's quantized file
    assert lmk.iris.inference.input_dtype == np.uint8 and lmk.iris.inference.input_shape == (1, 64, 64, 3)
    assert lmk.mesh.inference.input_dtype == np.float32 and lmk.detector._model.input_dtype == np.float32
    assert load_landmarker("openvino", precision="f32").iris.inference.input_dtype == np.float32


def test_u8_lanes_give_each_crop_its_own_outputs():
    path = registry.model_path(registry.quantized(registry.IRIS_LANDMARKS))
    one = inference.load_model(path, "openvino", precision="int8", u8_range=(0.0, 1.0))
    two = inference.load_model(path, "openvino", precision="int8", u8_range=(0.0, 1.0), lanes=2)
    a = _astronaut_crop(64)[None]
    b = np.ascontiguousarray(a[:, :, ::-1])
    for got, x in zip(two.run_many([a, b, a]), (a, b, a), strict=True):
        for g, w in zip(got, one(x), strict=True):
            np.testing.assert_allclose(g, w, rtol=0, atol=1e-4)
    two.close()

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

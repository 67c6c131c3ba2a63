"""Reading glTF by content: binary whatever the extension, JSON with data: URIs, sparse accessors."""

import base64
import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from gazelink.models.gltf import load_avatar
from gazelink.models.gltf_document import DocumentError, GltfDocument
from gazelink.models.vrm import RangeMap

DERIVED = Path(__file__).parents[1] / "assets" / "avatars" / "derived"


@pytest.mark.parametrize("suffix", [".glb", ".gltf", ".vrm", ".bin", ""])
def test_binary_loads_whatever_its_name(tmp_path, suffix):
    path = tmp_path / f"avatar{suffix}"
    shutil.copy(DERIVED / "vrm1_robot_face.vrm", path)
    assert load_avatar(path).source == "VRM 1.0"


def test_json_loads_under_a_binary_name(tmp_path):
    shutil.copy(DERIVED / "vrm1_example_face.bin", tmp_path)
    path = tmp_path / "named_like_a.vrm"
    shutil.copy(DERIVED / "vrm1_example_face.gltf", path)
    assert load_avatar(path).look_at.kind == "expression"


def sparse_doc(values_at: dict[int, tuple[float, float, float]]) -> dict:
    base = np.arange(12, dtype="f4").reshape(4, 3)
    idx = np.array(sorted(values_at), dtype="u2")
    vals = np.array([values_at[i] for i in sorted(values_at)], dtype="f4")
    blob = base.tobytes() + idx.tobytes() + b"\0" * (-idx.nbytes % 4) + vals.tobytes()
    idx_at = base.nbytes
    val_at = idx_at + idx.nbytes + (-idx.nbytes % 4)
    uri = "data:application/octet-stream;base64," + base64.b64encode(blob).decode()
    return {"asset": {"version": "2.0"}, "buffers": [{"uri": uri, "byteLength": len(blob)}],
            "bufferViews": [{"buffer": 0, "byteOffset": 0, "byteLength": base.nbytes},
                            {"buffer": 0, "byteOffset": idx_at, "byteLength": idx.nbytes},
                            {"buffer": 0, "byteOffset": val_at, "byteLength": vals.nbytes}],
            "accessors": [{"bufferView": 0, "componentType": 5126, "count": 4, "type": "VEC3",
                           "sparse": {"count": len(idx), "indices": {"bufferView": 1, "componentType": 5123},
                                      "values": {"bufferView": 2}}},
                          {"componentType": 5126, "count": 4, "type": "VEC3",
                           "sparse": {"count": len(idx), "indices": {"bufferView": 1, "componentType": 5123},
                                      "values": {"bufferView": 2}}}]}


def test_sparse_accessors_over_data_and_over_zeros(tmp_path):
    path = tmp_path / "sparse.gltf"
    path.write_text(json.dumps(sparse_doc({1: (-1.0, -2.0, -3.0), 3: (7.0, 8.0, 9.0)})))
    d = GltfDocument(path)
    over_data = d.accessor(0)
    assert over_data.tolist() == [[0, 1, 2], [-1, -2, -3], [6, 7, 8], [7, 8, 9]]
    over_zeros = d.accessor(1)
    assert over_zeros.tolist() == [[0, 0, 0], [-1, -2, -3], [0, 0, 0], [7, 8, 9]]


def test_a_sparse_index_past_the_end_is_named(tmp_path):
    path = tmp_path / "sparse.gltf"
    path.write_text(json.dumps(sparse_doc({9: (1.0, 1.0, 1.0)})))
    with pytest.raises(DocumentError, match="sparse index is past its 4 elements"):
        GltfDocument(path).accessor(0)


def test_remote_buffers_are_never_fetched(tmp_path):
    path = tmp_path / "remote.gltf"
    path.write_text(json.dumps({"asset": {"version": "2.0"},
                                "buffers": [{"uri": "https://example.com/x.bin", "byteLength": 4}]}))
    with pytest.raises(DocumentError, match="not a local file"):
        GltfDocument(path)


def test_range_maps_are_linear_and_saturate():
    m = RangeMap(input_deg=90.0, output=10.0)
    assert m.map(45.0) == pytest.approx(5.0)
    assert m.map(-45.0) == pytest.approx(5.0)
    assert m.map(180.0) == pytest.approx(10.0)

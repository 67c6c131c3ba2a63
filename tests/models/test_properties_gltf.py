"""Property tests of the glTF avatar loader: any edit of the bundled avatar's JSON (indices,
counts, offsets, names) or its bytes is an AvatarError naming the file, or a finite model."""

from __future__ import annotations

import json
import struct
import tempfile
from pathlib import Path

from hypothesis import given
from hypothesis import strategies as st

from gazelink.models.gltf import AvatarError, default_avatar_path, load_avatar
from tests.support.fuzz import PROPERTY_SETTINGS, all_finite, mutations

GLB = default_avatar_path().read_bytes()
JSON_LEN = struct.unpack_from("<I", GLB, 12)[0]
DOC = json.loads(GLB[20:20 + JSON_LEN])
BIN = GLB[20 + JSON_LEN:]


def _paths(value, prefix=()):
    """Every (path, value) of an int, float or str leaf in the glTF JSON."""
    if isinstance(value, dict):
        for k, v in value.items():
            yield from _paths(v, (*prefix, k))
    elif isinstance(value, list):
        for i, v in enumerate(value):
            yield from _paths(v, (*prefix, i))
    elif isinstance(value, int | float | str) and not isinstance(value, bool):
        yield prefix, value


LEAVES = [p for p, _ in _paths(DOC)]
REPLACEMENT = st.sampled_from([-1, 0, 1, 2, 3, 7, 99, 2**31, 1e30, -0.5, "x", None, [], {}, [0, 0]])


def _glb(doc: dict) -> bytes:
    text = json.dumps(doc).encode()
    text += b" " * (-len(text) % 4)
    body = struct.pack("<II", len(text), 0x4E4F534A) + text + BIN
    return struct.pack("<4sII", b"glTF", 2, 12 + len(body)) + body


def edited(edits: list[tuple[tuple, object]]) -> bytes:
    doc = json.loads(json.dumps(DOC))
    for path, value in edits:
        node = doc
        try:
            for key in path[:-1]:
                node = node[key]
            node[path[-1]] = value
        except (KeyError, IndexError, TypeError):
            pass  # an earlier edit replaced a parent
    return _glb(doc)


def _load(data: bytes) -> None:
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "a.glb"
        path.write_bytes(data)
        try:
            model = load_avatar(path)
        except AvatarError as exc:
            assert str(path) in str(exc)
            return
        assert all_finite(model)


@PROPERTY_SETTINGS
@given(st.lists(st.tuples(st.sampled_from(LEAVES), REPLACEMENT), min_size=1, max_size=3))
def test_any_edit_of_the_json_is_a_named_error_or_a_finite_model(edits):
    _load(edited(edits))


@PROPERTY_SETTINGS
@given(st.data())
def test_damaged_headers_are_named(data):
    head = data.draw(mutations(GLB[:4096]), label="damaged first 4096 bytes")
    _load(head + GLB[4096:])

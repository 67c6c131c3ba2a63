"""The shipped model files are the ones the registry pins; a changed or missing file is refused
with one clear line."""

from __future__ import annotations

import re
import shutil
from pathlib import Path

import pytest

from gazelink.models import registry
from gazelink.models.registry import ModelError, model_path
from gazelink.commands.common import run_command
from gazelink.sender.landmarks import load_landmarker

NOTICE = registry.MODEL_DIR / "NOTICE.md"


def test_every_shipped_model_verifies_and_its_notice_row_names_the_same_digest():
    notice = NOTICE.read_text()
    for name, digest in registry.MODELS.items():
        assert model_path(name) == registry.MODEL_DIR / name
        row = next(line for line in notice.splitlines() if line.startswith(f"| `{name}`"))
        assert f"`{digest}`" in row
        assert re.search(r"Apache-2\.0", row)
    assert (registry.MODEL_DIR / "LICENSE-mediapipe.txt").read_text().lstrip().startswith(
        "Apache License")


@pytest.fixture
def copied(tmp_path: Path) -> Path:
    for name in registry.MODELS:
        shutil.copy(registry.MODEL_DIR / name, tmp_path / name)
    return tmp_path


def test_a_flipped_byte_is_a_sha256_mismatch(copied):
    target = copied / registry.FACE_LANDMARKS
    data = bytearray(target.read_bytes())
    data[len(data) // 2] ^= 0x01
    target.write_bytes(bytes(data))
    assert model_path(registry.IRIS_LANDMARKS, copied)  # the others are still fine
    with pytest.raises(ModelError) as err:
        model_path(registry.FACE_LANDMARKS, copied)
    msg = str(err.value)
    assert msg.startswith(f"{target}: sha256 mismatch — the file is corrupt or was replaced")
    assert "\n" not in msg
    with pytest.raises(ModelError, match="face_landmark.onnx: sha256 mismatch"):
        load_landmarker("onnxruntime", model_dir=copied)


def test_a_missing_file_is_named(copied):
    (copied / registry.IRIS_LANDMARKS).unlink()
    with pytest.raises(ModelError, match=r"iris_landmark\.onnx: missing"):
        load_landmarker("onnxruntime", model_dir=copied)


def test_an_unknown_model_name_is_refused():
    with pytest.raises(ModelError, match="unknown model 'yunet.onnx'"):
        model_path("yunet.onnx")


def test_a_command_reports_a_corrupt_model_as_one_line(copied, capsys):
    (copied / registry.FACE_DETECTOR).write_bytes(b"not an onnx file")

    def command(argv):
        load_landmarker("onnxruntime", model_dir=copied)
        return 0

    assert run_command(command, []) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err
    assert err.startswith("gazelink: error: ") and "face_detection_short_range.onnx: sha256" in err

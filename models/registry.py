"""The model files shipped with gazelink, each pinned by its sha256 (provenance: NOTICE.md).

`model_path(name)` is the only way the code reaches a model file: it returns the path once the
file's digest matches the table, and raises `ModelError` (one clear line) when the file is
missing, unknown or was changed. The f32 files are rebuilt by `tools/convert_mediapipe.py`, their
int8 versions (`*.int8.onnx`) by `tools/quantize_models.py`.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

from gazelink.errors import UserError

MODEL_DIR = Path(__file__).resolve().parent

# file name -> sha256 of the shipped bytes (printed by convert_mediapipe.py)
MODELS: dict[str, str] = {
    "face_detection_short_range.onnx":
        "4f730a56bc7d631350e7cc21ff99dd50c63c89343aeb3a3a69d2afd9a2f095e2",
    "face_landmark.onnx": "e7ca7375030895dddf28a7102cb9303ece7db813892d804759d105a9c6b0a93b",
    "iris_landmark.onnx": "700998a8b322a2bf212d5434694715740e1a197b45f38f13d09f99b6be6b6322",
    # MediaPipe's one-pass mesh with irises (refine_landmarks), our own translation of its custom ops
    "face_landmark_with_attention.onnx":
        "c7cd8631f187e0c907b5f4a6659ee37b3e9e7c268443185bd388ca2f1e78d0c4",
    # int8 (tools/quantize_models.py): the iris model only — the face mesh's and the detector's
    # int8 files were no faster on an AVX2 CPU (bench/results/networks.json)
    "iris_landmark.int8.onnx": "a89fbabd78c726a5b4f43a6bd0ebda93747e80b85076bfee8c8a9d32de8e1317",
}

FACE_DETECTOR = "face_detection_short_range.onnx"
FACE_LANDMARKS = "face_landmark.onnx"
IRIS_LANDMARKS = "iris_landmark.onnx"
ATTENTION_LANDMARKS = "face_landmark_with_attention.onnx"


def quantized(name: str) -> str | None:
    """The int8 file made from the shipped model `name` by tools/quantize_models.py
    (`face_landmark.onnx` → `face_landmark.int8.onnx`), or None where it has none (the detector:
    bench/bench_networks.py)."""
    candidate = name.removesuffix(".onnx") + ".int8.onnx"
    return candidate if candidate in MODELS else None


class ModelError(UserError, ValueError):
    """A model file is missing, unknown or not the shipped one: a UserError, so commands report
    it as one line (gazelink.commands.common.run_command)."""


def _shown(path: Path) -> str:
    """`models/x.onnx` for the shipped files, the full path for any other directory."""
    try:
        return str(path.relative_to(MODEL_DIR.parent))
    except ValueError:
        return str(path)


def sha256_of(path: Path) -> str:
    digest = hashlib.sha256()
    with path.open("rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def model_path(name: str, directory: Path | None = None) -> Path:
    """The verified path of the shipped model `name`, looked for in `directory` (default: this
    package's folder). Raises ModelError when it is unknown, missing or its sha256 differs."""
    expected = MODELS.get(name)
    if expected is None:
        raise ModelError(f"unknown model {name!r}; known: {', '.join(sorted(MODELS))}")
    path = (directory if directory is not None else MODEL_DIR) / name
    if not path.is_file():
        raise ModelError(f"{_shown(path)}: missing — reinstall gazelink (the model files ship "
                         "with it) or rebuild them with models/convert_mediapipe.py")
    got = sha256_of(path)
    if got != expected:
        raise ModelError(f"{_shown(path)}: sha256 mismatch — the file is corrupt or was "
                         "replaced; reinstall gazelink or rebuild it with "
                         f"models/convert_mediapipe.py (expected {expected[:12]}…, "
                         f"got {got[:12]}…)")
    return path

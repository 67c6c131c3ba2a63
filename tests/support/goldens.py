"""Golden images: a frame is compared with its committed PNG loosely overall and tightly in the
regions that carry the test's meaning (the eyes, where a 1° turn moves a few dozen pixels).

A missing golden fails; only a run with `pytest --regen-goldens` (the `regen_goldens` fixture)
writes one. Images are RGB uint8 arrays.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

REGEN_HINT = "pytest --regen-goldens <this test>, then look at `git diff` before committing"


@dataclass(frozen=True)
class Box:
    """Pixel rows and columns [y0, y1) x [x0, x1), clipped to the image when used."""

    x0: int
    y0: int
    x1: int
    y1: int

    @staticmethod
    def around(x: float, y: float, half_w: int, half_h: int) -> Box:
        return Box(round(x) - half_w, round(y) - half_h, round(x) + half_w + 1, round(y) + half_h + 1)

    def slices(self, shape: tuple[int, ...]) -> tuple[slice, slice]:
        return slice(max(0, self.y0), min(shape[0], self.y1)), slice(max(0, self.x0), min(shape[1], self.x1))


@dataclass(frozen=True)
class Tolerance:
    """Loose (whole frame): mean difference and share of pixels off by more than `loose_level`.
    Tight (each box): at most `tight_pixels` pixels off by more than `tight_level`."""

    loose_mean: float = 1.5
    loose_share: float = 0.005
    loose_level: int = 40
    # measured at 320x180 (tests/receiver/test_golden_images.py): a 1° turn of the eyes moves
    # 9-30 pixels of an eye box by more than 4 levels, a 0.5° turn at most 3 in mono
    tight_level: int = 4
    tight_pixels: int = 4


def differences(img: np.ndarray, golden: np.ndarray, boxes: tuple[Box, ...] = (),
                tol: Tolerance = Tolerance()) -> list[str]:
    """What makes `img` differ from `golden` beyond the tolerance; empty where it matches."""
    if img.shape != golden.shape:
        return [f"shape {img.shape} is not the golden's {golden.shape}"]
    diff = np.abs(img.astype(np.int16) - golden.astype(np.int16)).max(axis=2)
    problems = []
    if diff.mean() >= tol.loose_mean:
        problems.append(f"mean difference {diff.mean():.2f} >= {tol.loose_mean}")
    share = float((diff > tol.loose_level).mean())
    if share >= tol.loose_share:
        problems.append(f"{share:.2%} of pixels differ by more than {tol.loose_level}")
    for box in boxes:
        off = int((diff[box.slices(diff.shape)] > tol.tight_level).sum())
        if off > tol.tight_pixels:
            problems.append(f"{off} pixels in {box} differ by more than {tol.tight_level}")
    return problems


def read_png(path: Path) -> np.ndarray:
    import cv2  # here, not at the top: conftest imports this module for every test run

    bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
    assert bgr is not None, f"cannot read {path}"
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)


def write_png(path: Path, img: np.ndarray) -> None:
    import cv2

    path.parent.mkdir(parents=True, exist_ok=True)
    assert cv2.imwrite(str(path), cv2.cvtColor(img, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_PNG_COMPRESSION, 9])


def check_image(path: Path, img: np.ndarray, regen: bool, boxes: tuple[Box, ...] = (),
                tol: Tolerance = Tolerance()) -> None:
    """Assert `img` matches the golden PNG at `path` (rewritten first when `regen`)."""
    if regen:
        write_png(path, img)
    assert path.exists(), f"missing golden image {path}; to create it: {REGEN_HINT}"
    problems = differences(img, read_png(path), boxes, tol)
    assert not problems, f"{path.name}: " + "; ".join(problems)

"""The short-range face detector's decoding: its 896 SSD anchors and MediaPipe's weighted
non-maximum suppression."""

from __future__ import annotations

import numpy as np

def ssd_anchors() -> np.ndarray:
    """(896, 2) anchor centres of the short-range detector, in its input's unit square:
    a 16×16 grid with 2 anchors per cell (stride 8), then 8×8 with 6 (three stride-16 layers)."""
    centres = []
    for grid, per_cell in ((16, 2), (8, 6)):
        c = (np.arange(grid) + 0.5) / grid
        yy, xx = np.meshgrid(c, c, indexing="ij")
        centres.append(np.repeat(np.stack([xx.ravel(), yy.ravel()], axis=1), per_cell, axis=0))
    return np.concatenate(centres).astype(np.float32)


def weighted_nms(boxes: np.ndarray, scores: np.ndarray, values: np.ndarray,
                 iou: float) -> list[tuple[float, np.ndarray]]:
    """MediaPipe's weighted suppression: each cluster of boxes overlapping the best remaining
    one by more than `iou` becomes one result, its `values` (box + keypoints) the
    score-weighted mean and its score the best one's. boxes: (N, 4) x0 y0 x1 y1."""
    order = np.argsort(-scores)
    boxes, scores, values = boxes[order], scores[order], values[order]
    area = np.maximum(boxes[:, 2] - boxes[:, 0], 0) * np.maximum(boxes[:, 3] - boxes[:, 1], 0)
    out = []
    remaining = np.arange(len(scores))
    while remaining.size:
        top = remaining[0]
        b = boxes[remaining]
        lo = np.maximum(b[:, :2], boxes[top, :2])
        hi = np.minimum(b[:, 2:], boxes[top, 2:])
        inter = np.prod(np.clip(hi - lo, 0, None), axis=1)
        overlap = inter / np.maximum(area[remaining] + area[top] - inter, 1e-12)
        cluster = remaining[overlap > iou]
        if cluster.size == 0:  # degenerate top box: keep it alone
            cluster = remaining[:1]
        w = scores[cluster][:, None]
        out.append((float(scores[top]), (values[cluster] * w).sum(0) / w.sum()))
        # setdiff1d sorts the indices, which keeps them in descending score order
        remaining = np.setdiff1d(remaining, cluster, assume_unique=True)
    return out

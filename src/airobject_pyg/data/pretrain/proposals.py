"""Region proposals for unlabelled frames: textured grid cells as pseudo-objects (docs/METHOD.md 5).

A frame is cut into a ``rows x cols`` grid; each cell proposes a random sub-rectangle of itself (60-100% of each
side, so regions differ in shape and never overlap), kept when it holds at least ``min_corners`` Shi-Tomasi
corners: a region a keypoint detector finds nothing in would give no graph. Distinct cells of one frame are
distinct pseudo-objects, the negatives of each other.
"""

from __future__ import annotations

import cv2
import numpy as np


def grid_regions(
    grey: np.ndarray,
    rng: np.random.Generator,
    rows: int = 3,
    cols: int = 4,
    min_corners: int = 12,
    max_regions: int | None = None,
) -> dict[int, np.ndarray]:
    """Textured grid-cell regions of a grey frame.

    Args:
        grey: The frame, uint8.
        rng: Draws each cell's sub-rectangle (and which regions are kept beyond ``max_regions``).
        rows: Grid rows.
        cols: Grid columns.
        min_corners: Corners a region needs to be kept.
        max_regions: Keep at most this many (a random subset), None for all.

    Returns:
        Region id (1, 2, ... in cell order) -> boolean mask; empty if no cell is textured.

    Shapes:
        grey ``[H, W]`` -> masks ``[H, W]``.
    """
    if grey.ndim != 2:
        raise ValueError(f"grey must have shape [H, W], got {list(grey.shape)}")
    if rows < 1 or cols < 1:
        raise ValueError(f"rows and cols must be >= 1, got {rows} and {cols}")
    height, width = grey.shape
    corners = cv2.goodFeaturesToTrack(grey, maxCorners=4096, qualityLevel=0.01, minDistance=3)
    corners = np.zeros((0, 2), np.float32) if corners is None else corners.reshape(-1, 2)
    ys = np.linspace(0, height, rows + 1).astype(int)
    xs = np.linspace(0, width, cols + 1).astype(int)
    regions = []
    for r in range(rows):
        for c in range(cols):
            ch, cw = ys[r + 1] - ys[r], xs[c + 1] - xs[c]
            h, w = max(1, int(ch * rng.uniform(0.6, 1.0))), max(1, int(cw * rng.uniform(0.6, 1.0)))
            y0 = ys[r] + int(rng.integers(0, ch - h + 1))
            x0 = xs[c] + int(rng.integers(0, cw - w + 1))
            inside = (corners[:, 0] >= x0) & (corners[:, 0] < x0 + w) & (corners[:, 1] >= y0) & (corners[:, 1] < y0 + h)
            if inside.sum() >= min_corners:
                mask = np.zeros((height, width), bool)
                mask[y0 : y0 + h, x0 : x0 + w] = True
                regions.append(mask)
    if max_regions is not None and len(regions) > max_regions:
        keep = np.sort(rng.choice(len(regions), max_regions, replace=False))
        regions = [regions[i] for i in keep]
    return {i + 1: mask for i, mask in enumerate(regions)}

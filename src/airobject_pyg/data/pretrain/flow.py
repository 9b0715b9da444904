"""Temporal pseudo-objects: regions followed through neighbouring frames by dense optical flow (docs/METHOD.md 5).

Each region mask of the first frame is carried to the next frame through OpenCV's Farneback flow computed backwards
(from frame t to frame t-1: for every pixel of frame t, where it was in frame t-1), so the warped mask is a plain
nearest-neighbour lookup with no holes. A region whose area falls below ``min_area_ratio`` of its first area
(occluded, leaving the frame, or torn by bad flow) ends there: it is absent from that frame on.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np


@dataclass(frozen=True)
class FlowParams:
    """Farneback settings (OpenCV's names) and the end-of-track rule."""

    pyr_scale: float = 0.5
    levels: int = 4
    winsize: int = 21
    iterations: int = 3
    poly_n: int = 7
    poly_sigma: float = 1.5
    min_area_ratio: float = 0.5


def backward_flow(previous: np.ndarray, current: np.ndarray, params: FlowParams) -> np.ndarray:
    """Flow ``[H, W, 2]`` from ``current`` to ``previous``: pixel ``(x, y)`` of current was at ``(x, y) + flow``."""
    return cv2.calcOpticalFlowFarneback(
        current,
        previous,
        None,
        params.pyr_scale,
        params.levels,
        params.winsize,
        params.iterations,
        params.poly_n,
        params.poly_sigma,
        0,
    )


def carry_mask(mask: np.ndarray, flow: np.ndarray) -> np.ndarray:
    """A mask of the previous frame moved into the current one by a backward flow (nearest neighbour)."""
    height, width = mask.shape
    xs, ys = np.meshgrid(np.arange(width, dtype=np.float32), np.arange(height, dtype=np.float32))
    moved = cv2.remap(mask.astype(np.uint8), xs + flow[..., 0], ys + flow[..., 1], cv2.INTER_NEAREST, borderValue=0)
    return moved.astype(bool)


def follow_regions(
    greys: list[np.ndarray], masks: dict[int, np.ndarray], params: FlowParams | None = None
) -> list[dict[int, np.ndarray]]:
    """Follow the regions of the first frame through the others.

    Args:
        greys: The frames in time order, grey uint8, one size.
        masks: Region id -> boolean mask in the first frame.
        params: Flow settings.

    Returns:
        Per frame, the id -> mask of the regions still followed (frame 0: the given non-empty masks).

    Shapes:
        greys ``[H, W]`` each, masks ``[H, W]``.
    """
    params = params or FlowParams()
    if not greys:
        return []
    shape = greys[0].shape
    for i, grey in enumerate(greys):
        if grey.shape != shape or grey.ndim != 2:
            raise ValueError(f"greys[{i}] has shape {list(grey.shape)}, expected [H, W] = {list(shape)}")
    current = {obj: m for obj, m in masks.items() if m.any()}
    first_area = {obj: int(m.sum()) for obj, m in current.items()}
    out = [current]
    for t in range(1, len(greys)):
        if not current:
            out.append({})
            continue
        flow = backward_flow(greys[t - 1], greys[t], params)
        moved = {obj: carry_mask(m, flow) for obj, m in current.items()}
        current = {obj: m for obj, m in moved.items() if m.sum() >= params.min_area_ratio * first_area[obj]}
        out.append(current)
    return out

"""Instance masks held as their box and the pixels inside it: what the tracker keeps of every object it has seen.

A full-frame boolean mask costs ``H x W`` bytes whatever the object's size; a `BoxMask` costs its box's area, and
two of them are compared inside the overlap of their boxes only, so the cost of an IoU follows the objects' sizes
and a tracker that has seen 1,000 objects holds 1,000 small crops, not 1,000 frames.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class BoxMask:
    """A boolean mask as its box and the crop inside it.

    Attributes:
        y0, y1, x0, x1: The box, half-open pixel ranges (``mask[y0:y1, x0:x1]`` holds every pixel of the mask); all
            0 for an empty mask.
        crop: The mask inside the box, boolean ``[y1 - y0, x1 - x0]``.
        shape: ``(H, W)`` of the frame.
        area: Its number of pixels.
    """

    y0: int
    y1: int
    x0: int
    x1: int
    crop: np.ndarray
    shape: tuple[int, int]
    area: int

    @classmethod
    def from_mask(cls, mask: np.ndarray) -> BoxMask:
        """The `BoxMask` of a boolean ``[H, W]`` mask."""
        mask = np.asarray(mask, dtype=bool)
        if mask.ndim != 2:
            raise ValueError(f"mask must be [H, W], got shape {tuple(mask.shape)}")
        return cls._tight(mask, 0, 0, mask.shape)

    @classmethod
    def _tight(cls, region: np.ndarray, y: int, x: int, shape: tuple[int, int]) -> BoxMask:
        """The mask whose pixels are ``region`` placed at row ``y``, column ``x``, its box trimmed to them."""
        rows, cols = np.flatnonzero(region.any(1)), np.flatnonzero(region.any(0))
        if rows.size == 0:
            return cls(0, 0, 0, 0, np.zeros((0, 0), bool), tuple(shape), 0)
        r0, r1, c0, c1 = int(rows[0]), int(rows[-1]) + 1, int(cols[0]), int(cols[-1]) + 1
        crop = region[r0:r1, c0:c1].copy()
        return cls(y + r0, y + r1, x + c0, x + c1, crop, tuple(shape), int(np.count_nonzero(crop)))

    @property
    def box(self) -> tuple[float, float, float, float]:
        """``(x0, y0, x1, y1)`` with exclusive ends."""
        return float(self.x0), float(self.y0), float(self.x1), float(self.y1)

    def full(self) -> np.ndarray:
        """The full-frame boolean mask ``[H, W]``."""
        out = np.zeros(self.shape, bool)
        out[self.y0 : self.y1, self.x0 : self.x1] = self.crop
        return out

    def shifted(self, dx: int, dy: int) -> BoxMask:
        """The mask moved by ``(dx, dy)`` pixels; what leaves the frame is cut off."""
        height, width = self.shape
        y0, y1, x0, x1 = self.y0 + dy, self.y1 + dy, self.x0 + dx, self.x1 + dx
        cy0, cy1, cx0, cx1 = max(y0, 0), min(y1, height), max(x0, 0), min(x1, width)
        if self.area == 0 or cy0 >= cy1 or cx0 >= cx1:
            return BoxMask(0, 0, 0, 0, np.zeros((0, 0), bool), self.shape, 0)
        if (cy0, cy1, cx0, cx1) == (y0, y1, x0, x1):
            return BoxMask(y0, y1, x0, x1, self.crop, self.shape, self.area)
        return BoxMask._tight(self.crop[cy0 - y0 : cy1 - y0, cx0 - x0 : cx1 - x0], cy0, cx0, self.shape)


def as_box_mask(mask: np.ndarray | BoxMask) -> BoxMask:
    """A `BoxMask` of a boolean mask (a `BoxMask` is returned as it is)."""
    return mask if isinstance(mask, BoxMask) else BoxMask.from_mask(mask)


def intersection(a: BoxMask, b: BoxMask) -> int:
    """Pixels two masks share (0 between masks of frames of other sizes)."""
    if a.shape != b.shape:
        return 0
    y0, y1, x0, x1 = max(a.y0, b.y0), min(a.y1, b.y1), max(a.x0, b.x0), min(a.x1, b.x1)
    if y0 >= y1 or x0 >= x1:
        return 0
    inside_a = a.crop[y0 - a.y0 : y1 - a.y0, x0 - a.x0 : x1 - a.x0]
    inside_b = b.crop[y0 - b.y0 : y1 - b.y0, x0 - b.x0 : x1 - b.x0]
    return int(np.count_nonzero(inside_a & inside_b))


def mask_iou(a: list[np.ndarray | BoxMask], b: list[np.ndarray | BoxMask]) -> np.ndarray:
    """IoU of every mask of ``a`` with every mask of ``b`` (0 between masks of frames of other sizes, and with an
    empty mask).

    Only pairs whose boxes overlap are intersected, inside the overlap of the boxes.

    Shapes:
        Returns ``[len(a), len(b)]``.
    """
    a, b = [as_box_mask(m) for m in a], [as_box_mask(m) for m in b]
    out = np.zeros((len(a), len(b)))
    if not a or not b:
        return out
    box_a = np.array([(m.x0, m.y0, m.x1, m.y1) for m in a])
    box_b = np.array([(m.x0, m.y0, m.x1, m.y1) for m in b])
    apart = (box_a[:, None, 0] >= box_b[None, :, 2]) | (box_b[None, :, 0] >= box_a[:, None, 2])
    apart |= (box_a[:, None, 1] >= box_b[None, :, 3]) | (box_b[None, :, 1] >= box_a[:, None, 3])
    for i, j in zip(*np.nonzero(~apart)):
        inter = intersection(a[i], b[j])
        if inter:
            out[i, j] = inter / (a[i].area + b[j].area - inter)
    return out


def box_iou(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """IoU of every box of ``a`` with every box of ``b``, boxes ``(x0, y0, x1, y1)`` with exclusive ends.

    Shapes:
        ``a [N, 4]``, ``b [M, 4]`` -> ``[N, M]``.
    """
    a, b = np.asarray(a, dtype=float).reshape(-1, 4), np.asarray(b, dtype=float).reshape(-1, 4)
    x0 = np.maximum(a[:, None, 0], b[None, :, 0])
    y0 = np.maximum(a[:, None, 1], b[None, :, 1])
    x1 = np.minimum(a[:, None, 2], b[None, :, 2])
    y1 = np.minimum(a[:, None, 3], b[None, :, 3])
    inter = np.clip(x1 - x0, 0, None) * np.clip(y1 - y0, 0, None)
    area_a = (a[:, 2] - a[:, 0]) * (a[:, 3] - a[:, 1])
    area_b = (b[:, 2] - b[:, 0]) * (b[:, 3] - b[:, 1])
    union = area_a[:, None] + area_b[None, :] - inter
    return np.divide(inter, union, out=np.zeros_like(inter), where=union > 0)

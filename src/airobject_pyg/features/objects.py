"""An object's points in one frame: the frame's keypoints grouped by instance mask (docs/METHOD.md 1.1).

`object_points` is the one grouping of keypoints by mask: extraction (`airobject_pyg.features.extraction`) and the
tracker (`airobject_pyg.tracking`) both call it, so a cached training frame and a frame seen live give the same
points. `embed_objects` adds the objects' crop embeddings (`airobject_pyg.features.crops`).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from airobject_pyg.features.crops import CropEmbedder
from airobject_pyg.graphs import mask_box, points_in_mask

Box = tuple[float, float, float, float]


@dataclass(frozen=True)
class ObjectPoints:
    """One object in one frame.

    Attributes:
        keypoints: Pixel positions ``(x, y)`` of the frame's keypoints inside the object's mask, float32 ``[M, 2]``.
            M may be 0: a non-empty mask with no keypoint in it.
        descriptors: Their descriptors, float32 ``[M, D]``.
        box: The mask's bounding box ``(x0, y0, x1, y1)``: inclusive pixel extents (`airobject_pyg.graphs.mask_box`).
        embeddings: Object-level embeddings by name (`airobject_pyg.features.crops.CROP_KEYS`: the unit box-crop
            and masked-crop embeddings, float32 ``[C]`` each), empty without a crop embedder.
    """

    keypoints: np.ndarray
    descriptors: np.ndarray
    box: Box
    embeddings: dict[str, np.ndarray] = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.keypoints)


def object_points(
    keypoints: np.ndarray, descriptors: np.ndarray, masks: dict[int, np.ndarray]
) -> dict[int, ObjectPoints]:
    """Group a frame's keypoints by object mask.

    Args:
        keypoints: The frame's keypoints ``(x, y)`` in pixels.
        descriptors: Their descriptors.
        masks: Object id -> boolean mask; empty masks are left out of the result.

    Returns:
        Object id -> the keypoints inside its mask (`airobject_pyg.graphs.points_in_mask`: nearest pixel, inside
        the image), their descriptors and the mask box, in id order.

    Shapes:
        keypoints ``[N, 2]``, descriptors ``[N, D]``, masks ``[H, W]`` each.
    """
    result = {}
    for obj in sorted(masks):
        mask = masks[obj]
        if not mask.any():
            continue
        inside = points_in_mask(keypoints, mask)
        result[obj] = ObjectPoints(keypoints[inside], descriptors[inside], mask_box(mask))
    return result


def embed_objects(
    crops: CropEmbedder, image: np.ndarray, points: dict[int, ObjectPoints], masks: dict[int, np.ndarray]
) -> dict[int, ObjectPoints]:
    """The objects of a frame with their crop embeddings added (`CropEmbedder`; ``image`` is BGR)."""
    objects = list(points)
    embedded = crops(image, [points[o].box for o in objects], [masks[o] for o in objects])
    return {o: replace(points[o], embeddings={k: embedded[k][i] for k in crops.keys}) for i, o in enumerate(objects)}

"""The crop embedding: what a user would compute instead of AirObject, with no training at all.

An object's box crop, resized to the CNN's input resolution, through a frozen ImageNet network, pooled
(`EfficientNetLite.embed`): one vector per object and frame. Averaged over the frames of an evaluation item it is the
second untrained floor of every real-data table (`airobject_pyg.inference`), beside the mean of the keypoint
descriptors. A box crop carries its scene as well as its object, which helps across videos and hurts within one,
so the same crop with the background outside the mask set to the ImageNet mean colour (a zero input to the
network) can be computed beside it (``crop_masked``, ``masked=True``: twice the work, so only where it is reported).
"""

from __future__ import annotations

import cv2
import numpy as np
import torch
import torch.nn.functional as F

from airobject_pyg.features.cnn import IMAGENET_MEAN, EfficientNetLite, bgr_to_input

# The ImageNet mean colour in BGR uint8: the masked-out background, which the input normalisation turns into zeros.
_MEAN_BGR = np.round(np.array(IMAGENET_MEAN[::-1]) * 255).astype(np.uint8)

CROP_KEYS = ("crop", "crop_masked")
"""The names of the embeddings, as arrays of the feature cache and attributes of the object graphs."""


def box_crops(
    image: np.ndarray, box: tuple[float, float, float, float], mask: np.ndarray, size: int
) -> tuple[np.ndarray, np.ndarray]:
    """An object's box crop and its masked crop (background set to the ImageNet mean colour), each resized to
    ``size x size`` (area interpolation when shrinking, linear when enlarging).

    Args:
        image: The frame.
        box: ``(x0, y0, x1, y1)``, inclusive pixel extents (`airobject_pyg.graphs.mask_box`).
        mask: The object's boolean mask.
        size: Output side.

    Shapes:
        image ``[H, W, 3]``, mask ``[H, W]`` -> ``[size, size, 3]`` each.
    """
    x0, y0, x1, y1 = (int(round(v)) for v in box)
    crop = image[y0 : y1 + 1, x0 : x1 + 1]
    masked = np.where(mask[y0 : y1 + 1, x0 : x1 + 1, None], crop, _MEAN_BGR).astype(np.uint8)
    shrink = crop.shape[0] >= size and crop.shape[1] >= size
    interpolation = cv2.INTER_AREA if shrink else cv2.INTER_LINEAR
    return tuple(cv2.resize(c, (size, size), interpolation=interpolation) for c in (crop, masked))


class CropEmbedder:
    """Box-crop embeddings of every object of a frame (see the module docstring).

    Args:
        cnn: The frozen network.
        size: Crop side fed to the network; None for the variant's own resolution (260 for EfficientNet-Lite2).
        masked: Also embed the masked crop (``crop_masked``).
        batch_size: Crops per forward pass.

    Attributes:
        dim: Embedding width (the network's `embed_dim`).
        keys: The embeddings it gives (`CROP_KEYS`, or its first alone).
    """

    def __init__(
        self, cnn: EfficientNetLite, size: int | None = None, masked: bool = False, batch_size: int = 16
    ) -> None:
        if size is not None and (isinstance(size, bool) or not isinstance(size, int) or size < 32):
            raise ValueError(f"size must be an int >= 32 or None, got {size!r}")
        if isinstance(batch_size, bool) or not isinstance(batch_size, int) or batch_size < 1:
            raise ValueError(f"batch_size must be a positive int, got {batch_size!r}")
        self.cnn = cnn
        self.size = size or cnn.input_size
        self.masked = bool(masked)
        self.keys = CROP_KEYS if self.masked else CROP_KEYS[:1]
        self.batch_size = batch_size
        self.dim = cnn.embed_dim

    def settings(self) -> dict:
        return {"cnn": self.cnn.settings(), "size": self.size} | ({"masked": True} if self.masked else {})

    @torch.no_grad()
    def __call__(
        self, image: np.ndarray, boxes: list[tuple[float, float, float, float]], masks: list[np.ndarray]
    ) -> dict[str, np.ndarray]:
        """The unit embeddings of the box crop and of the masked crop of each object.

        Args:
            image: The frame, BGR uint8.
            boxes: Each object's mask box.
            masks: Each object's boolean mask (the frame's size).

        Returns:
            ``{"crop": [K, dim]}`` and with ``masked`` ``"crop_masked": [K, dim]``: float32 unit rows, objects in
            the given order.

        Shapes:
            image ``[H, W, 3]``, masks ``[H, W]`` each.
        """
        if len(boxes) != len(masks):
            raise ValueError(f"boxes and masks must have one entry per object, got {len(boxes)} and {len(masks)}")
        per_object = len(self.keys)
        crops = [c for box, mask in zip(boxes, masks) for c in box_crops(image, box, mask, self.size)[:per_object]]
        if not crops:
            return {key: np.zeros((0, self.dim), np.float32) for key in self.keys}
        rows = []
        for start in range(0, len(crops), self.batch_size):
            x = bgr_to_input(crops[start : start + self.batch_size], self.cnn.device)
            rows.append(F.normalize(self.cnn.embed(x).float(), dim=1))
        embeddings = torch.cat(rows).cpu().numpy()
        return {key: embeddings[k::per_object] for k, key in enumerate(self.keys)}

    def __repr__(self) -> str:
        return f"{type(self).__name__}(size={self.size}, cnn={self.cnn.variant})"

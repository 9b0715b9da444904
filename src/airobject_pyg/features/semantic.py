"""Semantic keypoints: keypoints as any backend finds them, described by a pretrained ImageNet CNN.

Keypoint descriptors (SIFT, XFeat) describe local texture; telling a dog from a car from another dog across videos
needs what an ImageNet network has learned. `SemanticKeypoints` keeps the keypoints of a backend (or a regular grid,
`GridKeypoints`) and describes each one by the CNN's feature maps sampled at it, from several strides:

    d_i = [ normalize(F_8(p_i)) || normalize(F_16(p_i)) || normalize(F_32(p_i)) (|| normalize(local_i)) ] / sqrt(k)

with ``F_s`` the network's last map at stride ``s`` (`EfficientNetLite.feature_maps`) sampled bilinearly at the
keypoint (`sample_feature_map`), and ``local_i`` the keypoint backend's own descriptor when ``local`` is set. Each of
the ``k`` parts has unit norm, so each weighs the same in a cosine, and the whole descriptor is a unit vector.

Sampling convention: a map at stride ``s`` of an image has its cell ``j`` centred on pixel ``(j + 0.5) * s - 0.5``
(`torch.nn.functional.grid_sample` with ``align_corners=False`` over the ``s * w`` pixels the map covers), so a
keypoint at pixel ``x`` is read at map position ``(x + 0.5) / s - 0.5``; positions beyond the last cell centre read
the border cell.
"""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor

from airobject_pyg.features.base import KeypointBackend
from airobject_pyg.features.cnn import EfficientNetLite, bgr_to_input


def sample_feature_map(fmap: Tensor, points: Tensor, stride: int) -> Tensor:
    """Bilinear samples of a feature map at pixel positions (see the module docstring for the convention).

    Args:
        fmap: One image's feature map.
        points: Pixel positions ``(x, y)`` in the image the map was computed from.
        stride: The map's stride in pixels of that image.

    Returns:
        ``[N, C]``, one row per point (not normalised).

    Shapes:
        fmap ``[C, h, w]``, points ``[N, 2]`` -> ``[N, C]``.
    """
    if fmap.dim() != 3:
        raise ValueError(f"fmap must have shape [C, h, w], got {list(fmap.shape)}")
    if points.dim() != 2 or points.shape[1] != 2:
        raise ValueError(f"points must have shape [N, 2] (x, y), got {list(points.shape)}")
    if len(points) == 0:
        return fmap.new_zeros(0, fmap.shape[0])
    h, w = fmap.shape[1:]
    grid = torch.stack(
        [2 * (points[:, 0] + 0.5) / (stride * w) - 1, 2 * (points[:, 1] + 0.5) / (stride * h) - 1], dim=-1
    ).to(fmap.dtype)
    sampled = F.grid_sample(fmap[None], grid[None, None], mode="bilinear", padding_mode="border", align_corners=False)
    return sampled[0, :, 0].T


class GridKeypoints(KeypointBackend):
    """A regular grid of points over the whole frame, every ``step`` pixels, with no descriptor of their own.

    Point ``(i, j)`` is at pixel ``((j + 0.5) * step - 0.5, (i + 0.5) * step - 0.5)``; the points inside an object's
    mask are its nodes, so an object of area ``A`` gets about ``A / step**2`` of them whatever its texture.

    Args:
        step: Grid spacing in pixels.
    """

    name = "grid"
    dim = 0

    def __init__(self, step: int = 16) -> None:
        super().__init__(None)
        if isinstance(step, bool) or not isinstance(step, int) or step < 1:
            raise ValueError(f"step must be a positive int (pixels), got {step!r}")
        self.step = step

    def settings(self) -> dict:
        return {"step": self.step}

    def _detect(self, grey: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        h, w = grey.shape[:2]
        ys, xs = np.meshgrid(
            (np.arange(h // self.step) + 0.5) * self.step - 0.5,
            (np.arange(w // self.step) + 0.5) * self.step - 0.5,
            indexing="ij",
        )
        points = np.stack([xs.ravel(), ys.ravel()], axis=1).astype(np.float32)
        return points, np.zeros((len(points), 0), np.float32)


class SemanticKeypoints(KeypointBackend):
    """Keypoints of a backend described by an ImageNet CNN's multi-stride feature maps (see the module docstring).

    Args:
        cnn: The frozen network (`EfficientNetLite`).
        keypoints: Where the nodes are: any keypoint backend (SIFT, XFeat, ...) or `GridKeypoints`. It is given the
            grey version of each colour frame.
        strides: The network's maps to sample (any of 2, 4, 8, 16, 32).
        local: Append the keypoint backend's own descriptor (L2-normalised) to the sampled ones.
        max_side: Run the network on the frame downscaled so that its longer side is at most this (None: full
            size); keypoints are found and reported at full size.
        batch_size: Frames per forward pass in `detect_batch` (frames of one size are stacked).

    Raises:
        ValueError: A bad option, or ``local`` with keypoints that have no descriptor.
    """

    name = "semantic"
    color = True

    def __init__(
        self,
        cnn: EfficientNetLite,
        keypoints: KeypointBackend,
        strides: Sequence[int] = (8, 16, 32),
        local: bool = False,
        max_side: int | None = None,
        batch_size: int = 4,
    ) -> None:
        super().__init__(None)
        strides = [int(s) for s in strides]
        if not strides or len(set(strides)) != len(strides) or not set(strides) <= set(cnn.channels):
            raise ValueError(f"strides must be distinct values of {sorted(cnn.channels)}, got {strides}")
        if keypoints.color:
            raise ValueError(f"keypoints must be a grey-image backend, got {type(keypoints).__name__}")
        if local and keypoints.dim == 0:
            raise ValueError(f"local=true needs keypoints with descriptors; {type(keypoints).__name__} has none")
        if max_side is not None and (isinstance(max_side, bool) or not isinstance(max_side, int) or max_side < 32):
            raise ValueError(f"max_side must be an int >= 32 or None, got {max_side!r}")
        if isinstance(batch_size, bool) or not isinstance(batch_size, int) or batch_size < 1:
            raise ValueError(f"batch_size must be a positive int, got {batch_size!r}")
        self.cnn, self.keypoints = cnn, keypoints
        self.strides, self.local, self.max_side, self.batch_size = strides, bool(local), max_side, batch_size
        self.dim = sum(cnn.channels[s] for s in strides) + (keypoints.dim if self.local else 0)

    def settings(self) -> dict:
        return {
            "cnn": self.cnn.settings(),
            "keypoints": {"name": self.keypoints.name, **self.keypoints.settings()},
            "strides": self.strides,
            "local": self.local,
            "max_side": self.max_side,
        }

    def _scale(self, shape: tuple[int, ...]) -> float:
        """Factor from frame pixels to network-input pixels."""
        longer = max(shape[:2])
        return 1.0 if self.max_side is None or longer <= self.max_side else self.max_side / longer

    def _detect(self, image: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return self._detect_batch([image])[0]

    @torch.no_grad()
    def _detect_batch(self, images: list[np.ndarray]) -> list[tuple[np.ndarray, np.ndarray]]:
        by_size: dict[tuple[int, ...], list[int]] = {}
        for i, image in enumerate(images):
            by_size.setdefault(image.shape, []).append(i)
        results: list[tuple[np.ndarray, np.ndarray]] = [None] * len(images)  # type: ignore[list-item]
        for shape, indices in by_size.items():
            scale = self._scale(shape)
            size = (round(shape[1] * scale), round(shape[0] * scale))
            inputs = [
                images[i] if scale == 1.0 else cv2.resize(images[i], size, interpolation=cv2.INTER_AREA)
                for i in indices
            ]
            maps = self.cnn.feature_maps(bgr_to_input(inputs, self.cnn.device), self.strides)
            greys = [cv2.cvtColor(images[i], cv2.COLOR_BGR2GRAY) for i in indices]
            for k, (i, (points, local)) in enumerate(zip(indices, self.keypoints.detect_batch(greys))):
                # keypoint pixel -> network-input pixel (pixel centres scale about the image's corner)
                at = (torch.from_numpy(points).to(self.cnn.device) + 0.5) * scale - 0.5
                parts = [F.normalize(sample_feature_map(maps[s][k], at, s).float(), dim=1) for s in self.strides]
                if self.local:
                    parts.append(F.normalize(torch.from_numpy(local).to(self.cnn.device), dim=1))
                descriptors = torch.cat(parts, dim=1) / len(parts) ** 0.5
                results[i] = (points, descriptors.cpu().numpy())
        return results

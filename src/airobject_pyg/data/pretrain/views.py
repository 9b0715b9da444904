"""Random views of one real image: a homography, photometric changes and a partial occlusion (docs/METHOD.md 5).

A view warps the image and every region mask with the same matrix (masks by nearest neighbour), so the masks of a
view are exactly where the regions went; keypoints are extracted afresh on each view, so an object's graph changes
the way it does under a real change of viewpoint. The sampling follows SuperPoint's homographic adaptation:
each corner moved by up to ``perspective`` of the side, a rotation, a scale and a translation about the centre.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np


@dataclass(frozen=True)
class ViewParams:
    """How strong the random views are.

    Attributes:
        perspective: Largest corner displacement, fraction of the image side.
        rotation: Largest rotation, degrees (either way).
        scale: Range of the scale factor.
        translation: Largest shift of the centre, fraction of the image side.
        brightness: Largest brightness change, fraction of 255 (either way).
        contrast: Range of the contrast factor.
        blur_prob: Probability of a Gaussian blur (kernel 3 or 5).
        noise: Largest Gaussian noise standard deviation, grey levels.
        occlusion_prob: Probability that a view occludes part of one region.
        occlusion_size: Range of the occluder's side, fraction of the region's box side.
    """

    perspective: float = 0.2
    rotation: float = 25.0
    scale: tuple[float, float] = (0.8, 1.25)
    translation: float = 0.1
    brightness: float = 0.2
    contrast: tuple[float, float] = (0.7, 1.3)
    blur_prob: float = 0.3
    noise: float = 6.0
    occlusion_prob: float = 0.5
    occlusion_size: tuple[float, float] = (0.2, 0.5)

    def __post_init__(self) -> None:
        if not 0 <= self.perspective < 0.5:
            raise ValueError(f"perspective must be in [0, 0.5), got {self.perspective}")
        for name in ("scale", "contrast", "occlusion_size"):
            low, high = getattr(self, name)
            if not 0 < low <= high:
                raise ValueError(f"{name} must be a range 0 < low <= high, got {getattr(self, name)}")
        for name in ("blur_prob", "occlusion_prob"):
            if not 0 <= getattr(self, name) <= 1:
                raise ValueError(f"{name} must be a probability, got {getattr(self, name)}")


def random_homography(rng: np.random.Generator, width: int, height: int, params: ViewParams) -> np.ndarray:
    """A random homography of a ``width x height`` image onto itself.

    Returns:
        ``[3, 3]`` float64 matrix mapping pixel ``(x, y, 1)`` of the image to the view.
    """
    corners = np.array([[0, 0], [width, 0], [width, height], [0, height]], np.float64)
    moved = corners + rng.uniform(-1, 1, (4, 2)) * params.perspective * np.array([width, height]) / 2
    centre = np.array([width / 2, height / 2])
    angle = np.deg2rad(rng.uniform(-params.rotation, params.rotation))
    scale = rng.uniform(*params.scale)
    rotation = scale * np.array([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]])
    shift = rng.uniform(-1, 1, 2) * params.translation * np.array([width, height])
    moved = (moved - centre) @ rotation.T + centre + shift
    return cv2.getPerspectiveTransform(corners.astype(np.float32), moved.astype(np.float32)).astype(np.float64)


def warp_points(points: np.ndarray, homography: np.ndarray) -> np.ndarray:
    """Pixel points ``[N, 2]`` mapped by a homography ``[3, 3]``."""
    if len(points) == 0:
        return np.zeros((0, 2), np.float64)
    return cv2.perspectiveTransform(np.asarray(points, np.float64).reshape(-1, 1, 2), homography).reshape(-1, 2)


def warp_view(
    image: np.ndarray, masks: dict[int, np.ndarray], homography: np.ndarray
) -> tuple[np.ndarray, dict[int, np.ndarray]]:
    """The image (bilinear, black outside) and each mask (nearest neighbour) under one homography.

    Shapes:
        image ``[H, W, 3]`` or ``[H, W]``, masks ``[H, W]`` bool -> the same shapes.
    """
    height, width = image.shape[:2]
    warped = cv2.warpPerspective(image, homography, (width, height), flags=cv2.INTER_LINEAR)
    out = {}
    for obj, mask in masks.items():
        m = cv2.warpPerspective(mask.astype(np.uint8), homography, (width, height), flags=cv2.INTER_NEAREST)
        out[obj] = m.astype(bool)
    return warped, out


def photometric(rng: np.random.Generator, image: np.ndarray, params: ViewParams) -> np.ndarray:
    """Brightness, contrast, optional blur and Gaussian noise; the geometry (and the shape) is unchanged."""
    out = image.astype(np.float32)
    mean = out.mean()
    out = (out - mean) * rng.uniform(*params.contrast) + mean + rng.uniform(-1, 1) * params.brightness * 255
    if rng.random() < params.blur_prob:
        k = int(rng.choice([3, 5]))
        out = cv2.GaussianBlur(out, (k, k), 0)
    if params.noise > 0:
        out = out + rng.normal(0, rng.uniform(0, params.noise), out.shape)
    return np.clip(out + 0.5, 0, 255).astype(np.uint8)


def occlude(
    rng: np.random.Generator, image: np.ndarray, masks: dict[int, np.ndarray], params: ViewParams
) -> tuple[np.ndarray, dict[int, np.ndarray]]:
    """With probability ``occlusion_prob``, paste a patch of the image's own texture over part of one region.

    The occluder is in front of everything: its rectangle is removed from every mask, as a real occluder would hide
    it. Returns new arrays; the inputs are not modified.
    """
    present = [obj for obj, m in masks.items() if m.any()]
    if not present or rng.random() >= params.occlusion_prob:
        return image, masks
    target = masks[present[int(rng.integers(len(present)))]]
    rows, cols = np.nonzero(target)
    box_h, box_w = rows.max() - rows.min() + 1, cols.max() - cols.min() + 1
    height, width = target.shape
    oh = max(1, min(height, int(box_h * rng.uniform(*params.occlusion_size))))
    ow = max(1, min(width, int(box_w * rng.uniform(*params.occlusion_size))))
    y0 = int(np.clip(rng.integers(rows.min(), rows.max() + 1) - oh // 2, 0, height - oh))
    x0 = int(np.clip(rng.integers(cols.min(), cols.max() + 1) - ow // 2, 0, width - ow))
    sy, sx = int(rng.integers(0, height - oh + 1)), int(rng.integers(0, width - ow + 1))
    image = image.copy()
    image[y0 : y0 + oh, x0 : x0 + ow] = image[sy : sy + oh, sx : sx + ow].copy()
    out = {}
    for obj, mask in masks.items():
        mask = mask.copy()
        mask[y0 : y0 + oh, x0 : x0 + ow] = False
        out[obj] = mask
    return image, out


def random_view(
    rng: np.random.Generator, image: np.ndarray, masks: dict[int, np.ndarray], params: ViewParams
) -> tuple[np.ndarray, dict[int, np.ndarray], np.ndarray]:
    """One random view: homography, then photometry, then occlusion.

    Returns:
        The view's image, its masks and the homography from the source image to the view.
    """
    height, width = image.shape[:2]
    homography = random_homography(rng, width, height, params)
    warped, warped_masks = warp_view(image, masks, homography)
    warped = photometric(rng, warped, params)
    warped, warped_masks = occlude(rng, warped, warped_masks, params)
    return warped, warped_masks, homography

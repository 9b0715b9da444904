"""The keypoint backend interface: an image in, pixel keypoints and their descriptors out."""

from __future__ import annotations

from abc import ABC, abstractmethod

import cv2
import numpy as np


def _check_array(image: np.ndarray, name: str) -> np.ndarray:
    """A uint8 ``[H, W, 3]`` or ``[H, W]`` array (``[H, W, 1]`` squeezed), or an error naming the argument."""
    if not isinstance(image, np.ndarray):
        raise TypeError(
            f"{name} must be a numpy array (BGR [H, W, 3] or grey [H, W], uint8), got {type(image).__name__}"
        )
    if image.dtype != np.uint8:
        raise TypeError(f"{name} must be uint8 (BGR [H, W, 3] or grey [H, W]), got dtype {image.dtype}")
    if image.ndim == 3 and image.shape[2] == 1:
        image = image[:, :, 0]
    if not (image.ndim == 2 or (image.ndim == 3 and image.shape[2] == 3)):
        raise ValueError(f"{name} must have shape [H, W, 3] (BGR) or [H, W] (grey), got {list(image.shape)}")
    if image.shape[0] == 0 or image.shape[1] == 0:
        raise ValueError(f"{name} must not be empty, got shape {list(image.shape)}")
    return image


def check_image(image: np.ndarray, name: str = "image") -> np.ndarray:
    """Check that an image is uint8 BGR ``[H, W, 3]`` or grey ``[H, W]`` and return it as grey ``[H, W]``.

    Args:
        image: The image.
        name: The argument's name, for the error message.

    Returns:
        The grey image (the input itself when it is already grey), C-contiguous uint8.

    Raises:
        TypeError: Not a numpy array, or not uint8.
        ValueError: Wrong number of dimensions or channels, or an empty image.

    Shapes:
        ``[H, W, 3]`` or ``[H, W]`` -> ``[H, W]``.
    """
    image = _check_array(image, name)
    if image.ndim == 3:
        return cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    return np.ascontiguousarray(image)


def check_color_image(image: np.ndarray, name: str = "image") -> np.ndarray:
    """Check that an image is uint8 BGR ``[H, W, 3]`` and return it C-contiguous.

    A grey image is refused, not converted: a colour frame decoded as grey would silently give other descriptors
    than the ones a model was trained on. (A video that is grey should be decoded in colour, as three equal
    channels.)

    Raises:
        TypeError, ValueError: As `check_image`, and for a grey ``[H, W]`` image.

    Shapes:
        ``[H, W, 3]`` -> ``[H, W, 3]``.
    """
    image = _check_array(image, name)
    if image.ndim == 2:
        raise ValueError(f"{name} must be a colour BGR image [H, W, 3] for this backend, got grey {list(image.shape)}")
    return np.ascontiguousarray(image)


def keep_strongest(
    keypoints: np.ndarray, descriptors: np.ndarray, responses: np.ndarray, max_keypoints: int | None
) -> tuple[np.ndarray, np.ndarray]:
    """Keep the ``max_keypoints`` keypoints with the highest response (all of them for None).

    Ties are broken by the original order (a stable sort), and the kept keypoints stay in their original order.

    Args:
        keypoints: Pixel positions ``(x, y)``.
        descriptors: Their descriptors.
        responses: Their detector responses (higher is stronger).
        max_keypoints: How many to keep, or None for no limit.

    Returns:
        The kept keypoints and descriptors.

    Shapes:
        keypoints ``[N, 2]``, descriptors ``[N, D]``, responses ``[N]`` -> ``[K, 2]``, ``[K, D]``,
        ``K = min(N, max_keypoints)``.
    """
    if max_keypoints is None or len(keypoints) <= max_keypoints:
        return keypoints, descriptors
    keep = np.sort(np.argsort(-responses, kind="stable")[:max_keypoints])
    return keypoints[keep], descriptors[keep]


def check_max_keypoints(max_keypoints: int | None) -> int | None:
    """Validate a ``max_keypoints`` option: a positive int, or None for no limit."""
    if max_keypoints is None:
        return None
    if isinstance(max_keypoints, bool) or not isinstance(max_keypoints, (int, np.integer)) or max_keypoints < 1:
        raise ValueError(f"max_keypoints must be a positive int or None (no limit), got {max_keypoints!r}")
    return int(max_keypoints)


class KeypointBackend(ABC):
    """A keypoint detector + descriptor: ``backend(image) -> (keypoints [N, 2], descriptors [N, D])``.

    Subclasses set `name` and `dim`, implement `settings` and `_detect`; `__call__` checks the input image and the
    outputs, so every backend gives the same types and shapes. A backend that runs faster on several frames at once
    (a network) also overrides `_detect_batch` and sets `batch_size`; `detect_batch` is what the feature cache calls.

    A backend that describes keypoints from colour (an ImageNet CNN) sets `color`: it is then given BGR images,
    and the feature cache decodes frames in colour for it.

    Attributes:
        name: Short name, the first part of the cache directory.
        dim: Descriptor dimension D (the model's D_p), known before any image is seen.
        batch_size: Frames the feature cache hands to `detect_batch` at once (1: frame by frame).
        color: `_detect` takes BGR ``[H, W, 3]`` images instead of grey ones.
        max_keypoints: At most this many keypoints per image (the strongest by response), or None.
    """

    name: str
    dim: int
    batch_size: int = 1
    color: bool = False

    def __init__(self, max_keypoints: int | None = None) -> None:
        self.max_keypoints = check_max_keypoints(max_keypoints)

    @abstractmethod
    def settings(self) -> dict:
        """Every option that changes the output, JSON-able (it keys the extraction cache)."""

    @abstractmethod
    def _detect(self, grey: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Keypoints float32 ``[N, 2]`` and descriptors float32 ``[N, dim]`` of a grey uint8 image ``[H, W]``
        (a BGR one ``[H, W, 3]`` when `color` is set)."""

    def _detect_batch(self, greys: list[np.ndarray]) -> list[tuple[np.ndarray, np.ndarray]]:
        """`_detect` of each grey image; backends that batch override it (the images may differ in size)."""
        return [self._detect(grey) for grey in greys]

    def _prepare(self, image: np.ndarray, name: str) -> np.ndarray:
        return check_color_image(image, name) if self.color else check_image(image, name)

    def _checked(self, keypoints: np.ndarray, descriptors: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        if keypoints.shape != (len(keypoints), 2) or descriptors.shape != (len(keypoints), self.dim):
            raise RuntimeError(
                f"{type(self).__name__} produced keypoints {list(keypoints.shape)} and descriptors "
                f"{list(descriptors.shape)}, expected [N, 2] and [N, {self.dim}]"
            )
        return keypoints.astype(np.float32, copy=False), descriptors.astype(np.float32, copy=False)

    def detect_batch(self, images: list[np.ndarray]) -> list[tuple[np.ndarray, np.ndarray]]:
        """`__call__` over several images at once (one forward pass for the backends that batch).

        Args:
            images: BGR uint8 ``[H, W, 3]`` or grey uint8 ``[H, W]`` each.

        Returns:
            One ``(keypoints, descriptors)`` pair per image, as `__call__` gives.
        """
        prepared = [self._prepare(image, f"images[{i}]") for i, image in enumerate(images)]
        return [self._checked(*out) for out in self._detect_batch(prepared)] if prepared else []

    def __call__(self, image: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Detect and describe the keypoints of an image.

        Args:
            image: BGR uint8 ``[H, W, 3]`` or grey uint8 ``[H, W]`` (BGR only, for a `color` backend).

        Returns:
            ``(keypoints, descriptors)``: pixel positions ``(x, y)`` (x = column, y = row; pixel centres at integer
            coordinates) and one descriptor per keypoint, both float32.

        Shapes:
            -> keypoints ``[N, 2]``, descriptors ``[N, dim]``; N may be 0.
        """
        return self._checked(*self._detect(self._prepare(image, "image")))

    def __repr__(self) -> str:
        options = ", ".join(f"{k}={v!r}" for k, v in self.settings().items())
        return f"{type(self).__name__}({options})"

"""Frames in, object points out: read and check the images, run the keypoint backend once, group by mask.

The per-frame work of extraction, without any cache: `airobject_pyg.features.cache.FeatureCache` runs it over
whole datasets, the notebook and the tests on single frames.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np

from airobject_pyg.data.images import UnreadableImageError, read_image
from airobject_pyg.data.video import DatasetError, Frame
from airobject_pyg.features.base import KeypointBackend
from airobject_pyg.features.crops import CropEmbedder
from airobject_pyg.features.objects import ObjectPoints, embed_objects, object_points


def read_frame(frame: Frame, image_size: tuple[int, int], color: bool = False) -> np.ndarray:
    """A frame's grey (or BGR) image, checked against the video's size and the sizes of its masks.

    Raises:
        UnreadableImageError: The image is missing, truncated or undecodable.
        DatasetError: The image or a mask has another size than the video (the message names the file).
    """
    image = read_image(frame.image_path, color=color)
    if image.shape[:2] != tuple(image_size):
        raise DatasetError(
            f"frame image {frame.image_path} is {image.shape[0]}x{image.shape[1]} (HxW) but its video is "
            f"{image_size[0]}x{image_size[1]}"
        )
    for obj, mask in frame.masks.items():
        if mask.shape != image.shape[:2]:
            raise DatasetError(
                f"mask of object {obj} for frame {frame.image_path} has shape {list(mask.shape)}, "
                f"but the image is {list(image.shape[:2])}"
            )
    return image


def extract_frames(
    backend: KeypointBackend,
    frames: list[Frame],
    image_size: tuple[int, int],
    skipped: list[Path] | None = None,
    crops: CropEmbedder | None = None,
) -> list[dict[int, ObjectPoints]]:
    """Read frames' images, run the backend once on them (`KeypointBackend.detect_batch`: one forward pass for the
    backends that batch) and group each frame's keypoints by object mask.

    Images are decoded in grey for a grey backend and in colour for a `KeypointBackend.color` one (and in colour
    too, for the crops, when ``crops`` is given).

    Args:
        backend: The keypoint backend.
        frames: The frames (image paths and masks).
        image_size: The video's ``(H, W)``; every image and mask must have it.
        skipped: If given, an unreadable image (missing, truncated, undecodable) is not an error: its frame gets no
            objects, a warning names it and its path is appended here.
        crops: Also embed each object's box crop (`embed_objects`).

    Returns:
        Per frame, object id -> points, as `object_points` gives (with their embeddings when ``crops`` is given).

    Raises:
        DatasetError: An image cannot be read (unless ``skipped``), or it or a mask has another size (the message
            names the file).
    """
    images: list[np.ndarray | None] = []
    colours: list[np.ndarray | None] = []
    for frame in frames:
        try:
            images.append(read_frame(frame, image_size, color=backend.color))
            colours.append(images[-1] if backend.color or crops is None else read_frame(frame, image_size, True))
        except UnreadableImageError as error:
            if skipped is None:
                raise
            warnings.warn(f"{error}; the frame is skipped (bad_frames=skip)", stacklevel=2)
            skipped.append(Path(frame.image_path))
            images.append(None)
            colours.append(None)
    detections = iter(backend.detect_batch([image for image in images if image is not None]))
    result = []
    for frame, image, colour in zip(frames, images, colours):
        points = object_points(*next(detections), frame.masks) if image is not None else {}
        result.append(embed_objects(crops, colour, points, frame.masks) if crops is not None and points else points)
    return result


def extract_frame(backend: KeypointBackend, frame: Frame, image_size: tuple[int, int]) -> dict[int, ObjectPoints]:
    """`extract_frames` of one frame."""
    return extract_frames(backend, [frame], image_size)[0]

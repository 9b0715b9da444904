"""MOTSChallenge / KITTI-MOTS reader: ``images/<seq>/<frame>.jpg`` with ``instances/<seq>/<frame>.png``.

The instance PNGs are 16-bit: a pixel's value is ``class_id * 1000 + instance_id`` (MOTSChallenge: class 2 is a
pedestrian; KITTI-MOTS: 1 car, 2 pedestrian), 0 is background and 10000 an ignore region (a crowd, a reflection:
no object and no background, as DAVIS's void). Objects keep the full value as their id, so an id is unique
across classes. (The same masks as COCO RLE in ``instances_txt/<seq>.txt`` read with `airobject_pyg.tracking`.)
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
from PIL import Image

from airobject_pyg.data.davis import DavisDataset
from airobject_pyg.data.video import DatasetError

IGNORE = 10000
"""The MOTS value of ignore regions."""


def read_mots_png(path: str | os.PathLike) -> np.ndarray:
    """Read a MOTS instance PNG as a label map (`class * 1000 + instance`; the ignore value 10000 becomes 0).

    Shapes:
        Returns ``[H, W]`` int32.

    Raises:
        DatasetError: The file is missing, unreadable, or not a 16-bit (or 8-bit grey) PNG.
    """
    path = Path(path)
    if not path.is_file():
        raise DatasetError(f"MOTS instance PNG {path}: no such file")
    try:
        with Image.open(path) as image:
            if image.mode not in ("I;16", "I", "L"):
                raise DatasetError(f"MOTS instance PNG {path}: mode {image.mode!r}, expected a 16-bit grey PNG")
            labels = np.array(image).astype(np.int32)
    except OSError as err:
        raise DatasetError(f"MOTS instance PNG {path}: cannot be read as an image ({err})") from err
    labels[labels == IGNORE] = 0
    return labels


class MotsDataset(DavisDataset):
    """Videos (sequences) and instance masks in the MOTSChallenge / KITTI-MOTS PNG layout.

    The DAVIS reader's rules hold (frames in natural order, a frame without a PNG has no objects, sizes checked);
    only the folders and the PNG encoding differ (see the module docstring).

    Args:
        root: The dataset folder (holding ``images/`` and ``instances/``).
        videos: ``None`` for every sequence, a split file or a list of names (``["0005"]``).
        image_dir: The image folder, relative to ``root``.
        annotation_dir: The instance PNG folder, relative to ``root``.
        every: Keep every ``every``-th frame (1: all).
    """

    kind = "MOTS"

    @staticmethod
    def read_labels(path: str | os.PathLike) -> np.ndarray:
        return read_mots_png(path)

    def __init__(
        self,
        root: str | os.PathLike,
        videos=None,
        image_dir: str = "images",
        annotation_dir: str = "instances",
        every: int = 1,
    ) -> None:
        super().__init__(root, videos, image_dir, annotation_dir, every)

"""Reading frame images whole: a truncated file is an error naming it, never a half-decoded frame.

OpenCV's JPEG decoder returns the rows it could decode (the rest flat grey) when a file ends early, with only
libjpeg's unattributed "Premature end of JPEG file" on stderr; keypoints of such a frame would be cached and
trusted. So before decoding, the file's end is checked for its format's end marker: JPEG's EOI (``FF D9``, which
cannot occur in entropy-coded data, where ``FF`` bytes are stuffed) and PNG's ``IEND`` chunk. Other formats are left
to the decoder.
"""

from __future__ import annotations

import os
import re
from pathlib import Path

import cv2
import numpy as np

from airobject_pyg.data.video import DatasetError

_JPEG_EOI = b"\xff\xd9"
_PNG_IEND = b"IEND\xaeB`\x82"
# Writers may pad a JPEG after its EOI marker; look for the marker this far back from the end.
_JPEG_TAIL = 4096


class UnreadableImageError(DatasetError):
    """An image file that is missing, truncated or undecodable (the message names it)."""


def is_hidden(path: str | os.PathLike) -> bool:
    """Whether a file or folder is hidden (``.ipynb_checkpoints``, macOS's ``._frame.jpg`` resource forks):
    the readers skip those instead of reading them as frames or videos."""
    return Path(path).name.startswith(".")


def natural_key(name: str) -> tuple:
    """Sort key of frame names in natural order: runs of digits compare as numbers (``img2`` before ``img10``,
    ``9`` before ``10``), the rest as text; names equal as numbers (``img01``, ``img1``) keep their text order.

    Every reader that lists a video's frames sorts by it (`airobject_pyg.data.davis`, the tracker's frame folders,
    the pre-training sources), so a folder plays in one order whatever reads it.
    """
    parts = re.split(r"(\d+)", name)  # text, digits, text, ...: even positions text, odd positions numbers
    return tuple(int(p) if i % 2 else p for i, p in enumerate(parts)), name


def truncation(path: Path) -> str | None:
    """Why an image file is incomplete (it lacks its end marker), or None when it looks whole."""
    with path.open("rb") as handle:
        head = handle.read(8)
        handle.seek(0, os.SEEK_END)
        size = handle.tell()
        handle.seek(max(0, size - _JPEG_TAIL))
        tail = handle.read()
    if head.startswith(b"\xff\xd8"):
        return None if _JPEG_EOI in tail else f"it is a truncated JPEG ({size} bytes, no end-of-image marker)"
    if head.startswith(b"\x89PNG"):
        return None if tail.endswith(_PNG_IEND) else f"it is a truncated PNG ({size} bytes, no IEND chunk)"
    return None


def read_image(path: str | os.PathLike, color: bool = False) -> np.ndarray:
    """An image file decoded whole: grey uint8 ``[H, W]``, or BGR uint8 ``[H, W, 3]`` with ``color``.

    Raises:
        UnreadableImageError: The file is missing, truncated (`truncation`) or not decodable; the message names it.
    """
    path = Path(path)
    if not path.is_file():
        raise UnreadableImageError(f"cannot read image {path}: it does not exist")
    reason = truncation(path)
    if reason is None:
        image = cv2.imread(str(path), cv2.IMREAD_COLOR if color else cv2.IMREAD_GRAYSCALE)
        if image is not None:
            return image
        reason = "OpenCV cannot decode it"
    raise UnreadableImageError(f"cannot read image {path}: {reason}")

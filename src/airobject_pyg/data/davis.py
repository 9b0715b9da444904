"""DAVIS-layout reader: ``JPEGImages/<video>/<frame>.jpg`` with ``Annotations/<video>/<frame>.png``.

Two mask conventions are read, told apart by the PNG's colour type:

- 8-bit palette PNG (colour type 3, DAVIS-2017, TAO-VOS): the pixel's palette index is the object id; 0 is
  background and 255 is "void" (ignored: not an object, not background for anyone's mask).
- grey PNG (colour type 0, 8-bit or 1-bit, DAVIS-2016): binary; any non-zero value is object 1.

Palette indices are read with Pillow (OpenCV 5.1's ``imread(..., IMREAD_UNCHANGED)`` expands palette PNGs to BGR
colours, losing the ids).
"""

from __future__ import annotations

import logging
import os
from pathlib import Path

import numpy as np
from PIL import Image

from airobject_pyg.data.images import is_hidden, natural_key
from airobject_pyg.data.splits import Selection, select, split_name
from airobject_pyg.data.video import DatasetError, Frame, Video, file_stamp

log = logging.getLogger(__name__)

IMAGE_SUFFIXES = (".jpg", ".jpeg")
VOID = 255


def read_annotation(path: str | os.PathLike) -> np.ndarray:
    """Read a DAVIS annotation PNG as a label map.

    Args:
        path: The PNG: palette (index = object id, 255 = void) or grey (non-zero = object 1).

    Returns:
        The labels, ``uint8``: 0 for background and void, else the object id.

    Shapes:
        Returns ``[H, W]``.

    Raises:
        DatasetError: The file is missing, not readable as an image, or neither a palette nor a grey image.
    """
    path = Path(path)
    if not path.is_file():
        raise DatasetError(f"annotation {path}: no such file")
    try:
        with Image.open(path) as image:
            mode = image.mode
            if mode == "P":
                labels = np.array(image, dtype=np.uint8)
                labels[labels == VOID] = 0
            elif mode in ("L", "1"):
                labels = (np.array(image) != 0).astype(np.uint8)
            else:
                raise DatasetError(
                    f"annotation {path}: image mode {mode!r} is neither a palette PNG (ids) nor a grey PNG (binary)"
                )
    except OSError as err:
        raise DatasetError(f"annotation {path}: cannot be read as an image ({err})") from err
    return labels


def masks_from_labels(labels: np.ndarray) -> dict[int, np.ndarray]:
    """Split a label map into one boolean mask per object.

    Args:
        labels: Integer labels, 0 = background.

    Returns:
        Object id -> boolean mask, for every id present.

    Shapes:
        ``labels``: ``[H, W]``; each mask ``[H, W]``.
    """
    if labels.ndim != 2:
        raise ValueError(f"labels must be [H, W], got shape {tuple(labels.shape)}")
    return {int(i): labels == i for i in np.unique(labels) if i != 0}


def _frame_order(stems: list[str]) -> list[str]:
    return sorted(stems, key=natural_key)


def _image_size(path: Path) -> tuple[int, int]:
    try:
        with Image.open(path) as image:
            width, height = image.size
    except OSError as err:
        raise DatasetError(f"frame image {path}: cannot be read as an image ({err})") from err
    return height, width


def _files(folder: Path, suffixes: tuple[str, ...]) -> dict[str, Path]:
    """Stem -> file of a folder's files with one of the suffixes; hidden files (``._00000.jpg``) are skipped."""
    return {p.stem: p for p in folder.iterdir() if p.is_file() and p.suffix.lower() in suffixes and not is_hidden(p)}


def _positive_every(kind: str, root: str | os.PathLike, every: object) -> int:
    """``every`` (keep every ``every``-th frame) checked: a positive int, else `DatasetError`."""
    if isinstance(every, bool) or not isinstance(every, int) or every < 1:
        raise DatasetError(f"{kind} dataset {root}: every must be a positive int, got {every!r}")
    return every


def _warn_gaps(name: str, stems: list[str], annotations: dict[str, Path]) -> None:
    """Log frames without an annotation PNG between annotated ones, in a video annotated on most frames.

    Such a frame is read as one with no objects; in a densely annotated layout (DAVIS-2017 annotates every frame)
    a missing PNG is more likely a lost file than an empty frame. Sparse annotation (TAO-VOS) is not reported.
    """
    annotated = [i for i, s in enumerate(stems) if s in annotations]
    if not annotated or 2 * len(annotated) < len(stems):
        return
    gaps = [s for s in stems[annotated[0] : annotated[-1] + 1] if s not in annotations]
    if gaps:
        log.warning(
            "DAVIS video %r: %d of %d frames between annotated ones have no annotation PNG (first: %s.png); they "
            "are read as frames with no objects",
            name,
            len(gaps),
            len(stems),
            gaps[0],
        )


class DavisDataset:
    """Videos and instance masks in the DAVIS folder layout.

    Frames are the images of ``<image_dir>/<video>/`` in natural order of their file stem (`natural_key`: ``img2``
    before ``img10``); a frame's annotation is the PNG of the same stem in ``<annotation_dir>/<video>/``. A frame
    without an annotation PNG has no masks (DAVIS-2016 and TAO-VOS annotate a subset of frames); an annotation
    without its image is an error. Masks are decoded when a video is loaded.

    Args:
        root: The dataset folder.
        videos: Which videos to serve: ``None`` for every folder of ``<root>/<image_dir>`` (sorted), a split file
            path (e.g. DAVIS ``ImageSets/2017/val.txt``), or a list of names.
        image_dir: The image folder, relative to ``root`` (``JPEGImages/480p`` for the official DAVIS release).
        annotation_dir: The annotation folder, relative to ``root`` (``Annotations/480p`` for the official release).
        every: Keep every ``every``-th frame (1: all), e.g. to evaluate a long video at a lower frame rate.

    Raises:
        DatasetError: A folder is missing or holds no video, or the selection names an unknown video (the message
            lists what exists).
    """

    kind = "DAVIS"
    """The layout's name, for messages."""

    @staticmethod
    def read_labels(path: str | os.PathLike) -> np.ndarray:
        """One annotation PNG as a label map (`read_annotation`; other layouts override this)."""
        return read_annotation(path)

    def __init__(
        self,
        root: str | os.PathLike,
        videos: Selection = None,
        image_dir: str = "JPEGImages",
        annotation_dir: str = "Annotations",
        every: int = 1,
    ) -> None:
        self.every = _positive_every(self.kind, root, every)
        self.root = Path(root)
        self.image_dir = self.root / image_dir
        self.annotation_dir = self.root / annotation_dir
        for folder in (self.image_dir, self.annotation_dir):
            if not folder.is_dir():
                raise DatasetError(f"{self.kind} dataset {self.root}: folder {folder} does not exist")
        available = sorted(d.name for d in self.image_dir.iterdir() if d.is_dir() and not is_hidden(d))
        if not available:
            raise DatasetError(f"{self.kind} dataset {self.root}: {self.image_dir} holds no video folder")
        self._selected = select(available, videos, self.image_dir)
        self.split_name = split_name(videos)
        self._selected_set = set(self._selected)

    def names(self) -> list[str]:
        """The selected video names (sorted, or in the split file's order)."""
        return list(self._selected)

    def __len__(self) -> int:
        return len(self._selected)

    def _check_selected(self, name: str) -> None:
        if name not in self._selected_set:
            listed = ", ".join(self._selected)
            raise DatasetError(
                f"{self.kind} dataset {self.root}: no selected video named {name!r} (selected: {listed})"
            )

    def fingerprint(self, name: str) -> str:
        """`airobject_pyg.data.video.file_stamp` of the video's image and annotation files (the kept frames')."""
        self._check_selected(name)
        images = _files(self.image_dir / name, IMAGE_SUFFIXES)
        kept = set(_frame_order(list(images))[:: self.every])
        files = [path for stem, path in images.items() if stem in kept]
        if (self.annotation_dir / name).is_dir():
            files += [p for stem, p in _files(self.annotation_dir / name, (".png",)).items() if stem in kept]
        return file_stamp(sorted(files), extra=f"every={self.every}" if self.every > 1 else "")

    def load(self, name: str) -> Video:
        """Read one video and decode its masks.

        Args:
            name: A name from `names`.

        Returns:
            The video, its frames in stem order; void (255) pixels belong to no mask.

        Raises:
            DatasetError: ``name`` is not selected (the message lists the selected videos), the video has no image or
                no annotation folder, an annotation has no image of the same stem, the frames differ in size, or a
                mask's size differs from its frame's (the message names both files and sizes).
        """
        self._check_selected(name)
        image_folder = self.image_dir / name
        annotation_folder = self.annotation_dir / name
        images = _files(image_folder, IMAGE_SUFFIXES)
        if not images:
            raise DatasetError(f"{self.kind} video {name!r}: {image_folder} holds no .jpg image")
        if not annotation_folder.is_dir():
            raise DatasetError(f"{self.kind} video {name!r}: annotation folder {annotation_folder} does not exist")
        annotations = _files(annotation_folder, (".png",))
        for stem in _frame_order(list(annotations)):
            if stem not in images:
                raise DatasetError(
                    f"{self.kind} video {name!r}: annotation {annotations[stem]} has no image "
                    f"({image_folder / (stem + '.jpg')} does not exist)"
                )
        stems = _frame_order(list(images))
        _warn_gaps(name, stems, annotations)
        stems = stems[:: self.every]
        first = images[stems[0]]
        height, width = _image_size(first)
        frames = []
        for stem in stems:
            image_path = images[stem]
            size = _image_size(image_path)
            if size != (height, width):
                raise DatasetError(
                    f"{self.kind} video {name!r}: frame image {image_path} is {size[0]}x{size[1]} (HxW) but {first} is "
                    f"{height}x{width}; all frames of a video must have one size"
                )
            masks: dict[int, np.ndarray] = {}
            if stem in annotations:
                labels = self.read_labels(annotations[stem])
                if labels.shape != (height, width):
                    raise DatasetError(
                        f"{self.kind} video {name!r}: mask {annotations[stem]} is {labels.shape[0]}x{labels.shape[1]} "
                        f"(HxW) but its frame {image_path} is {height}x{width}"
                    )
                masks = masks_from_labels(labels)
            frames.append(Frame(image_path=image_path, masks=masks))
        return Video(name=name, frames=frames, height=height, width=width)

"""MOTChallenge (MOT16 / MOT17 / MOT20) boxes as instance masks: ``<seq>/img1/000001.jpg``, ``<seq>/gt/gt.txt``.

The files are CSV rows ``frame, id, left, top, width, height, conf, class, visibility`` (``det/det.txt``: id -1,
conf the detector's score; MOT15 rows carry -1 in the last columns), boxes in pixels with a 1-based corner. A box
is a rectangle mask; where boxes overlap, a pixel belongs to the nearer box, taken as the one whose bottom edge is
lower in the image (a camera above the ground plane sees the nearer person lower), so the masks of a frame are
disjoint as instance masks are. Ground-truth rows with conf 0 (marked not to be scored) and rows of the classes
TrackEval neither scores nor counts against a tracker (`DISTRACTORS`) are the frame's ignore region; rows of other
classes (vehicles, ...) are left out.
"""

from __future__ import annotations

import csv
import os
from collections import defaultdict
from pathlib import Path

import numpy as np

from airobject_pyg.data.davis import IMAGE_SUFFIXES, _files, _frame_order, _image_size
from airobject_pyg.data.mots import LazyMasks
from airobject_pyg.data.splits import Selection, select, split_name
from airobject_pyg.data.video import DatasetError, Frame, Video, file_stamp

PEDESTRIAN = 1
DISTRACTORS = (2, 7, 8, 12)
"""Person on vehicle, static person, distractor, reflection: TrackEval's MOT17 distractor classes."""

Row = tuple[int, tuple[float, float, float, float], float, int]


def mot_rows(path: str | os.PathLike) -> dict[int, list[Row]]:
    """A MOTChallenge ``gt.txt`` / ``det.txt``: per frame number, ``(id, (left, top, width, height), conf, class)``
    per row (conf 1 and class -1 where the file has no such column).

    Raises:
        DatasetError: The file is missing, or a row is not at least six numbers (the message names the line).
    """
    path = Path(path)
    if not path.is_file():
        raise DatasetError(f"MOTChallenge file {path}: no such file")
    frames: dict[int, list[Row]] = defaultdict(list)
    with path.open(newline="") as handle:
        for number, row in enumerate(csv.reader(handle), start=1):
            if not "".join(row).strip():
                continue
            try:
                values = [float(v) for v in row]
            except ValueError:
                raise DatasetError(f"MOTChallenge file {path}, line {number}: not a row of numbers: {row}") from None
            if len(values) < 6:
                raise DatasetError(
                    f"MOTChallenge file {path}, line {number}: expected frame, id, left, top, width, height, ... "
                    f"(at least 6 values), got {len(values)}"
                )
            conf = values[6] if len(values) > 6 else 1.0
            cls = int(values[7]) if len(values) > 7 else -1
            frames[int(values[0])].append((int(values[1]), tuple(values[2:6]), conf, cls))
    return dict(frames)


def box_masks(boxes: list[tuple[float, float, float, float]], size: tuple[int, int]) -> list[np.ndarray]:
    """Rectangle masks of boxes ``(left, top, width, height)`` (pixels, 1-based corner as MOTChallenge writes
    them), clipped to the image; where boxes overlap, the pixel goes to the box whose bottom edge is lowest (the
    nearer one; ties to the later box). A box hidden by nearer ones, or outside the image, gets an empty mask.

    Shapes:
        Returns one boolean ``[H, W]`` mask per box, in the order given.
    """
    height, width = size
    labels = np.full(size, -1, np.int64)
    for k in sorted(range(len(boxes)), key=lambda k: (boxes[k][1] + boxes[k][3], k)):  # far (high bottom) first
        left, top, w, h = boxes[k]
        x0, y0 = max(int(round(left)) - 1, 0), max(int(round(top)) - 1, 0)
        x1, y1 = min(int(round(left + w)) - 1, width), min(int(round(top + h)) - 1, height)
        if x1 > x0 and y1 > y0:
            labels[y0:y1, x0:x1] = k
    return [labels == k for k in range(len(boxes))]


class MotBoxDataset:
    """MOTChallenge sequences whose masks are their ground-truth boxes (see the module docstring), decoded when
    read; ids are the files' track ids.

    Args:
        root: The folder of sequence folders (``MOT17/train``).
        videos: ``None`` for every folder that holds ``img1/``, a split file or a list of names.
        annotations: The ground-truth file inside a sequence folder.
        classes: The classes that are objects (files without a class column: every row with conf other than 0).

    Raises:
        DatasetError: The root does not exist or holds no sequence, or the selection names an unknown one.
    """

    def __init__(
        self,
        root: str | os.PathLike,
        videos: Selection = None,
        annotations: str = "gt/gt.txt",
        classes: tuple[int, ...] = (PEDESTRIAN,),
    ) -> None:
        self.root = Path(root)
        if not self.root.is_dir():
            raise DatasetError(f"MOTChallenge dataset {self.root} does not exist")
        available = sorted(d.name for d in self.root.iterdir() if (d / "img1").is_dir())
        if not available:
            raise DatasetError(f"MOTChallenge dataset {self.root}: no sequence folder with an img1/ folder")
        self._selected = select(available, videos, self.root)
        self.split_name = split_name(videos)
        self.annotations, self.classes = annotations, tuple(classes)
        self._tables: dict[str, tuple[list[Path], tuple[int, int], list[list[Row]], list[list[Row]]]] = {}

    def names(self) -> list[str]:
        return list(self._selected)

    def __len__(self) -> int:
        return len(self._selected)

    def fingerprint(self, name: str) -> str:
        """`airobject_pyg.data.video.file_stamp` of the sequence's images and ground-truth file."""
        return file_stamp([*self._table(name)[0], self.root / name / self.annotations])

    def _table(self, name: str) -> tuple[list[Path], tuple[int, int], list[list[Row]], list[list[Row]]]:
        """Per frame: its image, its objects' rows and its ignored rows (read once per sequence)."""
        if name not in self._selected:
            raise DatasetError(f"MOTChallenge dataset {self.root}: no selected sequence {name!r}")
        if name not in self._tables:
            files = _files(self.root / name / "img1", IMAGE_SUFFIXES)
            if not files:
                raise DatasetError(f"MOTChallenge sequence {name!r}: {self.root / name / 'img1'} holds no .jpg")
            stems = _frame_order(list(files))
            if not all(stem.isdigit() for stem in stems):
                raise DatasetError(f"MOTChallenge sequence {name!r}: frame names must be numbers (000001.jpg)")
            table = mot_rows(self.root / name / self.annotations)
            kept, ignored = [], []
            for stem in stems:
                rows = table.get(int(stem), [])
                kept.append([r for r in rows if r[2] != 0 and (r[3] == -1 or r[3] in self.classes)])
                ignored.append([r for r in rows if r[2] == 0 or r[3] in DISTRACTORS])
            images = [files[stem] for stem in stems]
            self._tables[name] = (images, _image_size(images[0]), kept, ignored)
        return self._tables[name]

    def _masks(self, name: str, index: int) -> list[np.ndarray]:
        """The masks of a frame's object boxes, then of its ignored boxes (all of them hide what lies behind)."""
        _, size, kept, ignored = self._table(name)
        return box_masks([r[1] for r in kept[index] + ignored[index]], size)

    def load(self, name: str) -> Video:
        """A sequence whose masks are decoded when read (a frame's boxes at once)."""
        images, size, kept, _ = self._table(name)
        frames = []
        for index, (image, rows) in enumerate(zip(images, kept)):
            decoders = {r[0]: lambda k=k, index=index: self._masks(name, index)[k] for k, r in enumerate(rows)}
            frames.append(Frame(image, LazyMasks(decoders)))
        return Video(name, frames, *size)

    def ignore_region(self, name: str, index: int) -> np.ndarray | None:
        """The union of frame ``index``'s ignored boxes where no nearer object covers them, or None."""
        masks = self._masks(name, index)[len(self._table(name)[2][index]) :]
        region = np.logical_or.reduce(masks) if masks else None
        return region if region is not None and region.any() else None

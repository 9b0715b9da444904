"""MOTSChallenge / KITTI-MOTS readers: ``images/<seq>/<frame>.jpg`` with ``instances/<seq>/<frame>.png`` or
``instances_txt/<seq>.txt``.

The instance PNGs are 16-bit: a pixel's value is ``class_id * 1000 + instance_id`` (MOTSChallenge: class 2 is a
pedestrian; KITTI-MOTS: 1 car, 2 pedestrian), 0 is background and 10000 an ignore region (a crowd, a reflection:
no object and no background, as DAVIS's void). Objects keep the full value as their id, so an id is unique
across classes. The txt form holds the same masks (tested on the shared ``mots_0005``), one line per object and
frame: ``frame id class height width rle``, where ``frame`` is the number in the frame image's name (MOTSChallenge
counts from 1, KITTI-MOTS from 0), ``rle`` a COCO compressed RLE string (column-major, `pycocotools.mask`) and the
ignore region the line of id 10000 (class 10).

Both readers also give each frame's ignore region (`MotsDataset.ignore_region`): the tracking evaluation leaves a
tracker's mask that falls mostly inside one out of the scores, as TrackEval's MOTS evaluation does. The txt reader
decodes a frame's masks when they are read (`LazyMasks`): ``mots_0005``'s 6,570 masks of 640x480 would take 2 GB.
"""

from __future__ import annotations

import os
from collections import defaultdict
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pycocotools.mask as mask_util
from PIL import Image

from airobject_pyg.data.davis import (
    IMAGE_SUFFIXES,
    DavisDataset,
    _files,
    _frame_order,
    _image_size,
    _positive_every,
)
from airobject_pyg.data.splits import Selection, select, split_name
from airobject_pyg.data.video import DatasetError, Frame, Video, file_stamp
from airobject_pyg.data.ytvis import compressed_runs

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


def _raw_labels(path: Path) -> np.ndarray:
    with Image.open(path) as image:
        return np.array(image).astype(np.int32)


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

    def ignore_region(self, name: str, index: int) -> np.ndarray | None:
        """The ignore region (value 10000) of the sequence's frame ``index`` (its position among the kept frames),
        boolean ``[H, W]``, or None when it has none (or no PNG)."""
        self._check_selected(name)
        stems = _frame_order(list(_files(self.image_dir / name, IMAGE_SUFFIXES)))[:: self.every]
        png = self.annotation_dir / name / f"{stems[index]}.png"
        if not png.is_file():
            return None
        region = _raw_labels(png) == IGNORE
        return region if region.any() else None


def decode_rle(counts: str, height: int, width: int, where: str) -> np.ndarray:
    """A COCO compressed RLE string as a boolean mask ``[height, width]``; a malformed string is a `DatasetError`
    naming ``where`` (pycocotools decodes some malformed strings into garbage without a word)."""
    try:
        runs = compressed_runs(counts)
    except ValueError as error:
        raise DatasetError(f"{where}: malformed RLE: {error}") from None
    if any(r < 0 for r in runs) or sum(runs) != height * width:
        raise DatasetError(f"{where}: RLE run lengths sum to {sum(runs)}, expected {height} x {width}")
    return mask_util.decode({"size": [height, width], "counts": counts.encode("ascii")}).astype(bool)


def encode_rle(mask: np.ndarray) -> str:
    """A boolean mask ``[H, W]`` as a COCO compressed RLE string (the inverse of `decode_rle`)."""
    return mask_util.encode(np.asfortranarray(np.asarray(mask, dtype=np.uint8)))["counts"].decode("ascii")


@dataclass(frozen=True)
class TextObject:
    """One line of a MOTS txt file, its mask not decoded."""

    id: int
    cls: int
    height: int
    width: int
    rle: str
    line: int

    def decode(self, path: Path) -> np.ndarray:
        return decode_rle(self.rle, self.height, self.width, f"MOTS txt {path}, line {self.line}")


def read_mots_text(path: str | os.PathLike) -> dict[int, list[TextObject]]:
    """A MOTS txt file's objects per frame number, masks not decoded; every line is checked.

    Raises:
        DatasetError: The file is missing, a line does not have six fields of the right types, an id is given
            twice in a frame, or the lines give two sizes (the message names the file and the line).
    """
    path = Path(path)
    if not path.is_file():
        raise DatasetError(f"MOTS txt {path}: no such file")
    frames: dict[int, list[TextObject]] = defaultdict(list)
    size = None
    with path.open(encoding="ascii", errors="replace") as handle:
        for number, line in enumerate(handle, start=1):
            fields = line.split()
            if not fields:
                continue
            where = f"MOTS txt {path}, line {number}"
            if len(fields) != 6:
                raise DatasetError(f"{where}: expected 'frame id class height width rle', got {len(fields)} fields")
            try:
                frame, obj, cls, height, width = (int(f) for f in fields[:5])
            except ValueError:
                raise DatasetError(f"{where}: frame, id, class, height and width must be integers") from None
            if any(obj == o.id for o in frames[frame]):
                raise DatasetError(f"{where}: object {obj} is given twice in frame {frame}")
            if size is not None and (height, width) != size:
                raise DatasetError(f"{where}: a {height}x{width} mask after {size[0]}x{size[1]} ones (HxW)")
            size = (height, width)
            frames[frame].append(TextObject(obj, cls, height, width, fields[5], number))
    return dict(frames)


class LazyMasks(Mapping):
    """A frame's masks, object id -> boolean ``[H, W]``, decoded each time one is read.

    Args:
        decoders: Object id -> ``decode() -> mask``, in the frame's order.
    """

    def __init__(self, decoders: dict[int, Callable[[], np.ndarray]]) -> None:
        self._decoders = dict(decoders)

    def __getitem__(self, key: int) -> np.ndarray:
        return self._decoders[key]()

    def __iter__(self) -> Iterator[int]:
        return iter(self._decoders)

    def __len__(self) -> int:
        return len(self._decoders)


class MotsTextDataset:
    """MOTSChallenge / KITTI-MOTS sequences read from their txt form (see the module docstring): the masks and ids
    of `MotsDataset`, decoded when read (`LazyMasks`).

    Args:
        root: The dataset folder (holding ``images/`` and ``instances_txt/``).
        videos: ``None`` for every sequence of ``image_dir``, a split file or a list of names.
        image_dir: The image folder, relative to ``root``.
        annotation_dir: The folder of ``<seq>.txt`` files, relative to ``root``.
        every: Keep every ``every``-th frame (1: all), as `MotsDataset`.

    Raises:
        DatasetError: A folder is missing, ``every`` is not a positive int, or the selection names an unknown
            sequence.
    """

    kind = "MOTS txt"

    def __init__(
        self,
        root: str | os.PathLike,
        videos: Selection = None,
        image_dir: str = "images",
        annotation_dir: str = "instances_txt",
        every: int = 1,
    ) -> None:
        self.every = _positive_every(self.kind, root, every)
        self.root = Path(root)
        self.image_dir, self.annotation_dir = self.root / image_dir, self.root / annotation_dir
        for folder in (self.image_dir, self.annotation_dir):
            if not folder.is_dir():
                raise DatasetError(f"MOTS dataset {self.root}: folder {folder} does not exist")
        available = sorted(p.stem for p in self.annotation_dir.glob("*.txt") if (self.image_dir / p.stem).is_dir())
        if not available:
            raise DatasetError(
                f"MOTS dataset {self.root}: no <seq>.txt in {self.annotation_dir} with a frame folder in {image_dir}"
            )
        self._selected = select(available, videos, self.annotation_dir)
        self.split_name = split_name(videos)
        self._tables: dict[str, tuple[list[Path], dict[int, list[TextObject]]]] = {}

    def names(self) -> list[str]:
        return list(self._selected)

    def __len__(self) -> int:
        return len(self._selected)

    def fingerprint(self, name: str) -> str:
        """`airobject_pyg.data.video.file_stamp` of the sequence's (kept) images and txt file."""
        images, _ = self._table(name)
        extra = f"every={self.every}" if self.every > 1 else ""
        return file_stamp([*images, self.annotation_dir / f"{name}.txt"], extra=extra)

    def _table(self, name: str) -> tuple[list[Path], dict[int, list[TextObject]]]:
        if name not in self._selected:
            raise DatasetError(f"MOTS dataset {self.root}: no selected sequence {name!r} (selected: {self._selected})")
        if name not in self._tables:
            files = _files(self.image_dir / name, IMAGE_SUFFIXES)
            if not files:
                raise DatasetError(f"MOTS sequence {name!r}: {self.image_dir / name} holds no .jpg image")
            stems = _frame_order(list(files))
            if not all(stem.isdigit() for stem in stems):
                odd = next(stem for stem in stems if not stem.isdigit())
                raise DatasetError(f"MOTS sequence {name!r}: frame names must be numbers (000001.jpg), got {odd!r}")
            text = self.annotation_dir / f"{name}.txt"
            table = read_mots_text(text)
            unknown = sorted(set(table) - {int(stem) for stem in stems})
            if unknown:
                raise DatasetError(
                    f"MOTS txt {text}: frame {unknown[0]} has no image in {self.image_dir / name} (frames "
                    f"{stems[0]} ... {stems[-1]}); the txt's frame numbers are the images' names"
                )
            self._tables[name] = ([files[stem] for stem in stems[:: self.every]], table)
        return self._tables[name]

    def load(self, name: str) -> Video:
        """A sequence with lazily decoded masks.

        Raises:
            DatasetError: The sequence is not selected, its frames are not numbered, a line is malformed or of
                another size than the frames, or the txt names a frame that has no image.
        """
        images, table = self._table(name)
        height, width = _image_size(images[0])
        text = self.annotation_dir / f"{name}.txt"
        frames = []
        for image in images:
            rows = table.get(int(image.stem), [])
            for row in rows:
                if (row.height, row.width) != (height, width):
                    raise DatasetError(
                        f"MOTS txt {text}, line {row.line}: a {row.height}x{row.width} mask, but the frames are "
                        f"{height}x{width} (HxW)"
                    )
            decoders = {r.id: lambda r=r: r.decode(text) for r in rows if r.id != IGNORE}
            frames.append(Frame(image, LazyMasks(decoders)))
        return Video(name, frames, height, width)

    def ignore_region(self, name: str, index: int) -> np.ndarray | None:
        """The ignore region of frame ``index`` (its position), boolean ``[H, W]``, or None."""
        images, table = self._table(name)
        rows = [r for r in table.get(int(images[index].stem), []) if r.id == IGNORE]
        return rows[0].decode(self.annotation_dir / f"{name}.txt") if rows else None

"""YouTube-VIS JSON reader (YT-VIS 2019/2021, OVIS, UVO dense, and any set converted to that format).

The file holds ``videos[{id, file_names, height, width, length}]``, ``annotations[{id, video_id, category_id,
segmentations, areas, bboxes, iscrowd}]`` and ``categories``. ``segmentations`` has one entry per frame of the video:
an RLE (``{"size": [h, w], "counts": ...}`` with counts as a list of run lengths, i.e. uncompressed, or as a COCO
compressed string), a polygon list (``[[x0, y0, x1, y1, ...], ...]``), or ``null`` where the object is absent.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path, PurePosixPath
from typing import Any

import numpy as np
from PIL import Image
from pycocotools import mask as mask_util

from airobject_pyg.data.splits import Selection, select, split_name
from airobject_pyg.data.video import DatasetError, Frame, Video, file_stamp

Segmentation = dict[str, Any] | list[list[float]] | None


@dataclass(frozen=True)
class _VideoEntry:
    id: int
    file_names: list[str]
    height: int
    width: int


@dataclass(frozen=True)
class _Track:
    id: int
    segmentations: list[Segmentation]


def compressed_runs(counts: str) -> list[int]:
    """Decode a COCO compressed RLE string into its run lengths (the inverse of pycocotools' ``rleToString``).

    Args:
        counts: The compressed string (characters ``'0'`` to ``'o'``).

    Returns:
        The run lengths, alternately background and foreground, starting with background, column-major order.

    Raises:
        ValueError: A character is outside the alphabet or the string ends inside a run length.
    """
    runs: list[int] = []
    position = 0
    while position < len(counts):
        value = 0
        shift = 0
        more = True
        while more:
            if position >= len(counts):
                raise ValueError("the string ends inside a run length")
            code = ord(counts[position]) - 48
            if not 0 <= code < 64:
                raise ValueError(f"character {counts[position]!r} at position {position} is not a COCO RLE character")
            value |= (code & 0x1F) << shift
            more = bool(code & 0x20)
            position += 1
            shift += 5
            if not more and code & 0x10:
                value |= -1 << shift
        if len(runs) > 2:
            value += runs[-2]
        runs.append(value)
    return runs


def _check_runs(runs: Sequence[int], height: int, width: int, where: str) -> None:
    if any(r < 0 for r in runs):
        raise DatasetError(f"{where}: RLE has a negative run length")
    total = sum(runs)
    if total != height * width:
        raise DatasetError(
            f"{where}: RLE run lengths sum to {total}, expected height x width = {height} x {width} = {height * width}"
        )


def _rle(segmentation: dict[str, Any], height: int, width: int, where: str) -> dict[str, Any]:
    for key in ("size", "counts"):
        if key not in segmentation:
            raise DatasetError(f"{where}: RLE has no {key!r} key (keys: {sorted(segmentation)})")
    size = segmentation["size"]
    if not (isinstance(size, list | tuple) and len(size) == 2 and all(isinstance(s, int) for s in size)):
        raise DatasetError(f"{where}: RLE size must be [height, width], got {size!r}")
    if list(size) != [height, width]:
        raise DatasetError(
            f"{where}: RLE size {list(size)} differs from the video's [height, width] = [{height}, {width}]"
        )
    counts = segmentation["counts"]
    if isinstance(counts, str):
        try:
            runs = compressed_runs(counts)
        except ValueError as err:
            raise DatasetError(f"{where}: malformed compressed RLE counts: {err}") from None
        _check_runs(runs, height, width, where)
        return {"size": [height, width], "counts": counts.encode("ascii")}
    if isinstance(counts, list):
        if not all(isinstance(c, int) and not isinstance(c, bool) for c in counts):
            raise DatasetError(f"{where}: uncompressed RLE counts must be a list of integers")
        _check_runs(counts, height, width, where)
        return mask_util.frPyObjects({"size": [height, width], "counts": counts}, height, width)
    raise DatasetError(f"{where}: RLE counts must be a string or a list of integers, got {type(counts).__name__}")


def _polygons(segmentation: list[Any], height: int, width: int, where: str) -> dict[str, Any]:
    polygons = []
    for index, polygon in enumerate(segmentation):
        if not isinstance(polygon, list | tuple) or not all(
            isinstance(v, int | float) and not isinstance(v, bool) for v in polygon
        ):
            raise DatasetError(f"{where}: polygon {index} must be a flat list of numbers [x0, y0, x1, y1, ...]")
        if len(polygon) < 6 or len(polygon) % 2:
            raise DatasetError(
                f"{where}: polygon {index} has {len(polygon)} coordinates, expected an even number of at least 6"
            )
        if not all(math.isfinite(v) for v in polygon):
            raise DatasetError(f"{where}: polygon {index} has a non-finite coordinate")
        xs, ys = polygon[0::2], polygon[1::2]
        if min(xs) < -width or max(xs) > 2 * width or min(ys) < -height or max(ys) > 2 * height:
            raise DatasetError(
                f"{where}: polygon {index} reaches x in [{min(xs)}, {max(xs)}], y in [{min(ys)}, {max(ys)}], far "
                f"outside the {width}x{height} (WxH) frame"
            )
        polygons.append([float(v) for v in polygon])
    return mask_util.merge(mask_util.frPyObjects(polygons, height, width))


def decode_segmentation(
    segmentation: Segmentation, height: int, width: int, where: str = "segmentation"
) -> np.ndarray | None:
    """Decode one frame's YouTube-VIS segmentation.

    Args:
        segmentation: An RLE dict (list or string counts), a polygon list, or ``None``.
        height: The video's frame height.
        width: The video's frame width.
        where: What to call the segmentation in error messages (file, annotation id, frame).

    Returns:
        The boolean mask, or ``None`` where the object is absent: a ``None`` segmentation, an empty polygon list, or
        a mask with no pixel set.

    Shapes:
        Returns ``[height, width]``.

    Raises:
        DatasetError: The segmentation is malformed, its RLE size differs from ``[height, width]``, or its run
            lengths do not cover the frame exactly.
    """
    if segmentation is None:
        return None
    if isinstance(segmentation, dict):
        rle = _rle(segmentation, height, width, where)
    elif isinstance(segmentation, list):
        if not segmentation:
            return None
        rle = _polygons(segmentation, height, width, where)
    else:
        raise DatasetError(f"{where}: expected an RLE dict, a polygon list or null, got {type(segmentation).__name__}")
    mask = np.ascontiguousarray(mask_util.decode(rle), dtype=bool)
    return mask if mask.any() else None


def _require(record: Any, keys: Sequence[str], what: str, path: Path) -> None:
    if not isinstance(record, dict):
        raise DatasetError(f"{path}: {what} must be an object, got {type(record).__name__}")
    for key in keys:
        if key not in record:
            raise DatasetError(f"{path}: {what} has no {key!r} key")


def _positive_int(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool) and value > 0


class YTVISDataset:
    """Videos and instance masks from a YouTube-VIS style JSON file.

    The JSON is parsed and its structure checked at construction; masks are decoded when a video is loaded.
    Object ids are the annotation ids (unique over the file). A video's name is the directory part of its first
    file name (``"0043f083b5/00000.jpg"`` -> ``"0043f083b5"``, the name the authors' split files use); where that
    is empty for some video or two videos share it, every video is named by its numeric id instead (``"17"``).
    ``root`` is ``image_root``.

    Args:
        annotation_file: The JSON file.
        image_root: The folder the ``file_names`` are relative to (e.g. ``train/JPEGImages``).
        videos: Which videos to serve: ``None`` for all (sorted by name), a split file path, or a list of names.
        check_images: Whether `load` checks that every frame's image exists and has the video's height and width
            (reads only the image header).

    Raises:
        DatasetError: The file is missing or not valid JSON (the message gives line and column), a video or
            annotation lacks a key or has a bad value, ids repeat, an annotation names an unknown video, a
            ``segmentations`` list's length differs from its video's frame count, or the selection names an
            unknown video.
    """

    def __init__(
        self,
        annotation_file: str | os.PathLike,
        image_root: str | os.PathLike,
        videos: Selection = None,
        check_images: bool = True,
    ) -> None:
        self.annotation_file = Path(annotation_file)
        self.image_root = Path(image_root)
        self.root = self.image_root
        self.check_images = check_images
        data = self._read_json()
        entries = self._parse_videos(data)
        self._tracks = self._parse_annotations(data, entries)
        self._videos = self._name_videos(entries)
        self._selected = select(self._videos, videos, self.annotation_file)
        self.split_name = split_name(videos)
        self._selected_set = set(self._selected)

    def _read_json(self) -> dict[str, Any]:
        path = self.annotation_file
        try:
            with path.open("rb") as handle:
                data = json.load(handle)
        except FileNotFoundError:
            raise DatasetError(f"annotation file {path}: no such file") from None
        except json.JSONDecodeError as err:
            raise DatasetError(
                f"annotation file {path}: malformed JSON at line {err.lineno}, column {err.colno}: {err.msg}"
            ) from None
        except (OSError, UnicodeDecodeError) as err:
            raise DatasetError(f"annotation file {path}: cannot be read ({err})") from err
        if not isinstance(data, dict):
            raise DatasetError(f"annotation file {path}: top level must be an object, got {type(data).__name__}")
        for key in ("videos", "annotations"):
            if key not in data:
                raise DatasetError(f"annotation file {path}: has no {key!r} key (a test set without ground truth?)")
            if not isinstance(data[key], list):
                raise DatasetError(f"annotation file {path}: {key!r} must be a list, got {type(data[key]).__name__}")
        return data

    def _parse_videos(self, data: dict[str, Any]) -> dict[int, _VideoEntry]:
        path = self.annotation_file
        entries: dict[int, _VideoEntry] = {}
        for index, video in enumerate(data["videos"]):
            _require(video, ("id",), f"video #{index}", path)
            vid = video["id"]
            what = f"video id {vid!r}"
            _require(video, ("file_names", "height", "width"), what, path)
            if not isinstance(vid, int) or isinstance(vid, bool):
                raise DatasetError(f"{path}: video #{index} has a non-integer id {vid!r}")
            if vid in entries:
                raise DatasetError(f"{path}: video id {vid} appears twice")
            names = video["file_names"]
            if not (isinstance(names, list) and names and all(isinstance(n, str) and n for n in names)):
                raise DatasetError(f"{path}: {what}: 'file_names' must be a non-empty list of file names")
            height, width = video["height"], video["width"]
            if not (_positive_int(height) and _positive_int(width)):
                raise DatasetError(f"{path}: {what}: height and width must be positive integers, got {height}, {width}")
            if "length" in video and video["length"] != len(names):
                raise DatasetError(
                    f"{path}: {what}: 'length' is {video['length']} but 'file_names' lists {len(names)} frames"
                )
            entries[vid] = _VideoEntry(vid, names, height, width)
        return entries

    def _parse_annotations(self, data: dict[str, Any], entries: dict[int, _VideoEntry]) -> dict[int, list[_Track]]:
        path = self.annotation_file
        tracks: dict[int, list[_Track]] = {vid: [] for vid in entries}
        seen: set[int] = set()
        for index, annotation in enumerate(data["annotations"]):
            _require(annotation, ("id",), f"annotation #{index}", path)
            aid = annotation["id"]
            what = f"annotation id {aid!r}"
            _require(annotation, ("video_id", "segmentations"), what, path)
            if not isinstance(aid, int) or isinstance(aid, bool):
                raise DatasetError(f"{path}: annotation #{index} has a non-integer id {aid!r}")
            if aid in seen:
                raise DatasetError(f"{path}: annotation id {aid} appears twice")
            seen.add(aid)
            vid = annotation["video_id"]
            if vid not in entries:
                raise DatasetError(f"{path}: {what} refers to video id {vid!r}, which is not in 'videos'")
            segmentations = annotation["segmentations"]
            frames = len(entries[vid].file_names)
            if not isinstance(segmentations, list):
                raise DatasetError(
                    f"{path}: {what}: 'segmentations' must be a list, got {type(segmentations).__name__}"
                )
            if len(segmentations) != frames:
                raise DatasetError(
                    f"{path}: {what}: 'segmentations' has {len(segmentations)} entries but video id {vid} has "
                    f"{frames} frames"
                )
            tracks[vid].append(_Track(aid, segmentations))
        return tracks

    @staticmethod
    def _name_videos(entries: dict[int, _VideoEntry]) -> dict[str, _VideoEntry]:
        folders = {vid: PurePosixPath(e.file_names[0]).parent.as_posix() for vid, e in entries.items()}
        usable = all(f not in ("", ".") for f in folders.values()) and len(set(folders.values())) == len(folders)
        return {(folders[vid] if usable else str(vid)): entry for vid, entry in entries.items()}

    def names(self) -> list[str]:
        """The selected video names (sorted, or in the split file's order)."""
        return list(self._selected)

    def __len__(self) -> int:
        return len(self._selected)

    def video_id(self, name: str) -> int:
        """The JSON id of a video, given its name."""
        return self._entry(name).id

    def _entry(self, name: str) -> _VideoEntry:
        if name not in self._videos:
            raise DatasetError(f"annotation file {self.annotation_file}: has no video named {name!r}")
        if name not in self._selected_set:
            raise DatasetError(
                f"annotation file {self.annotation_file}: video {name!r} exists but is not among the selected videos"
            )
        return self._videos[name]

    def _check_image(self, path: Path, entry: _VideoEntry, name: str) -> None:
        if not path.is_file():
            raise DatasetError(f"video {name!r} of {self.annotation_file}: frame image {path} does not exist")
        try:
            with Image.open(path) as image:
                width, height = image.size
        except OSError as err:
            raise DatasetError(f"video {name!r}: frame image {path} cannot be read as an image ({err})") from err
        if (height, width) != (entry.height, entry.width):
            raise DatasetError(
                f"video {name!r}: frame image {path} is {height}x{width} (HxW) but {self.annotation_file} gives the "
                f"video's masks as {entry.height}x{entry.width}"
            )

    def fingerprint(self, name: str) -> str:
        """A digest of the video's entries in the JSON (frames, size, every track's segmentations: a content hash,
        so that editing one video's masks changes only its fingerprint) and of its image files' stamps."""
        entry = self._entry(name)
        tracks = [(track.id, track.segmentations) for track in self._tracks[entry.id]]
        record = json.dumps([entry.file_names, entry.height, entry.width, tracks], sort_keys=True)
        paths = [self.image_root / file_name for file_name in entry.file_names]
        return file_stamp(paths, extra=hashlib.sha1(record.encode()).hexdigest())

    def load(self, name: str) -> Video:
        """Read one video and decode its masks.

        Args:
            name: A name from `names`.

        Returns:
            The video; frame ``t`` holds the mask of every annotation whose ``segmentations[t]`` is not empty.

        Raises:
            DatasetError: ``name`` is not selected, a segmentation is malformed or of the wrong size, or (with
                ``check_images``) a frame image is missing or of another size than the JSON says.
        """
        entry = self._entry(name)
        paths = [self.image_root / file_name for file_name in entry.file_names]
        if self.check_images:
            for path in paths:
                self._check_image(path, entry, name)
        masks: list[dict[int, np.ndarray]] = [{} for _ in paths]
        for track in self._tracks[entry.id]:
            for t, segmentation in enumerate(track.segmentations):
                where = f"{self.annotation_file}: annotation id {track.id}, frame {t} of video {name!r}"
                mask = decode_segmentation(segmentation, entry.height, entry.width, where)
                if mask is not None:
                    masks[t][track.id] = mask
        frames = [Frame(image_path=p, masks=m) for p, m in zip(paths, masks)]
        return Video(name=name, frames=frames, height=entry.height, width=entry.width)

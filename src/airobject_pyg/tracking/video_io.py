"""The tracker's inputs and outputs: frames, per-frame instance masks, id PNGs, ``tracks.json``, an annotated video.

Input masks, one list of boolean instance masks per frame, ids ignored (they need not agree from frame to frame):
- a folder of DAVIS-layout PNGs, ``<stem>.png`` per frame (palette: each non-zero index is one instance; grey:
  the foreground is one instance), or instance-per-file PNGs ``<stem>_<k>.png`` / ``<stem>/<k>.png``;
- a YouTube-VIS JSON (``masks=<file.json>`` with ``video=<name>`` inside its image root);
- an ``.npz`` with ``masks`` ``[T, K, H, W]`` bool (an all-False slice is an absent instance).
A frame without a mask file has no instances (logged once with the count).
"""

from __future__ import annotations

import json
import logging
import os
from collections.abc import Iterator
from pathlib import Path

import cv2
import numpy as np
from PIL import Image

from airobject_pyg.data.davis import IMAGE_SUFFIXES, read_annotation
from airobject_pyg.data.images import is_hidden
from airobject_pyg.data.video import DatasetError
from airobject_pyg.data.ytvis import YTVISDataset
from airobject_pyg.io import atomic_write

log = logging.getLogger(__name__)

MAX_IDS = 255
# The DAVIS palette: the bit-interleaved colour map of the VOC/DAVIS tools.
PALETTE = np.zeros((256, 3), np.uint8)
for _i in range(256):
    _c, _r, _g, _b = _i, 0, 0, 0
    for _j in range(8):
        _r |= ((_c >> 0) & 1) << (7 - _j)
        _g |= ((_c >> 1) & 1) << (7 - _j)
        _b |= ((_c >> 2) & 1) << (7 - _j)
        _c >>= 3
    PALETTE[_i] = (_r, _g, _b)


def frame_files(folder: str | os.PathLike) -> list[Path]:
    """A video's frame images (``.jpg``/``.jpeg``, hidden files skipped), in stem order (numeric where possible)."""
    folder = Path(folder)
    if not folder.is_dir():
        raise DatasetError(f"video folder {folder} does not exist")
    files = [p for p in folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES and not is_hidden(p)]
    if not files:
        raise DatasetError(f"video folder {folder} holds no .jpg frame")
    return sorted(files, key=lambda p: (0, int(p.stem), "") if p.stem.isdigit() else (1, 0, p.stem))


def _instances(labels: np.ndarray) -> list[np.ndarray]:
    return [labels == i for i in np.unique(labels) if i != 0]


def _png_masks(folder: Path, frames: list[Path]) -> Iterator[list[np.ndarray]]:
    missing = 0
    for frame in frames:
        single = folder / f"{frame.stem}.png"
        if single.is_file():
            yield _instances(read_annotation(single))
            continue
        parts = sorted(folder.glob(f"{frame.stem}_*.png")) or sorted((folder / frame.stem).glob("*.png"))
        if not parts:
            missing += 1
            yield []
            continue
        yield [read_annotation(p) > 0 for p in parts if not is_hidden(p)]
    if missing:
        log.warning("masks %s: %d of %d frames have no mask file; they have no instances", folder, missing, len(frames))


def read_masks(masks: str | os.PathLike, frames: list[Path], video: str | None = None) -> Iterator[list[np.ndarray]]:
    """Per frame (in the order of ``frames``), its instance masks (see the module docstring).

    Raises:
        DatasetError: The masks cannot be read, or their number of frames or size disagrees with the frames'.
    """
    path = Path(masks)
    if path.is_dir():
        yield from _png_masks(path, frames)
    elif path.suffix == ".npz":
        with np.load(path) as npz:
            if "masks" not in npz.files:
                raise DatasetError(f"mask file {path}: no 'masks' array [T, K, H, W] (arrays: {npz.files})")
            stack = npz["masks"].astype(bool)
        if stack.ndim != 4 or len(stack) != len(frames):
            raise DatasetError(f"mask file {path}: masks is {list(stack.shape)}, expected [{len(frames)}, K, H, W]")
        for per_frame in stack:
            yield [m for m in per_frame if m.any()]
    elif path.suffix == ".json":
        if video is None:
            raise DatasetError(f"mask file {path}: a YouTube-VIS JSON needs the video's name (video=<frames dir>)")
        dataset = YTVISDataset(path, Path(frames[0]).parent.parent, videos=[video], check_images=False)
        loaded = dataset.load(video)
        if len(loaded.frames) != len(frames):
            raise DatasetError(f"{path}: video {video!r} has {len(loaded.frames)} frames, the folder {len(frames)}")
        for frame in loaded.frames:
            yield list(frame.masks.values())
    else:
        raise DatasetError(f"masks {path}: neither a folder of PNGs, an .npz nor a YouTube-VIS .json")


def write_ids(path: Path, masks: list[np.ndarray], ids: list[int], shape: tuple[int, int]) -> None:
    """One frame's identities as a DAVIS palette PNG (index = identity, 0 = background or untracked)."""
    labels = np.zeros(shape, np.uint8)
    for mask, i in zip(masks, ids):
        if i > MAX_IDS:
            raise ValueError(f"identity {i} does not fit a palette PNG (at most {MAX_IDS} identities)")
        labels[mask] = i
    image = Image.fromarray(labels, mode="P")
    image.putpalette(PALETTE.flatten().tolist())
    atomic_write(path, lambda f: image.save(f, format="PNG"))


def write_json(path: Path, record: dict) -> None:
    text = json.dumps(record, indent=1) + "\n"
    atomic_write(path, lambda f: f.write(text.encode()))


class AnnotatedVideo:
    """An mp4 of the frames with each identity's mask tinted in its palette colour and its id written on it."""

    def __init__(self, path: Path, size: tuple[int, int], fps: float = 10.0) -> None:
        self.path = Path(path)
        self.tmp = self.path.with_name(f".{self.path.name}.tmp.mp4")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        height, width = size
        self.writer = cv2.VideoWriter(str(self.tmp), cv2.VideoWriter_fourcc(*"mp4v"), fps, (width, height))
        if not self.writer.isOpened():
            raise OSError(f"OpenCV cannot write an mp4 video to {self.tmp}")

    def add(self, image_bgr: np.ndarray, masks: list[np.ndarray], ids: list[int]) -> None:
        frame = image_bgr.copy()
        for mask, i in zip(masks, ids):
            if not i:
                continue
            colour = PALETTE[i % 256][::-1].astype(np.float32)
            frame[mask] = (0.5 * frame[mask] + 0.5 * colour).astype(np.uint8)
            ys, xs = np.nonzero(mask)
            cv2.putText(
                frame, str(i), (int(xs.mean()), int(ys.mean())), cv2.FONT_HERSHEY_SIMPLEX, 0.8, (255, 255, 255), 2
            )
        self.writer.write(frame)

    def close(self) -> None:
        self.writer.release()
        os.replace(self.tmp, self.path)

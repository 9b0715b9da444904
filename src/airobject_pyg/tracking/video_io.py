"""The tracker's inputs and outputs: frames, per-frame instance masks, id PNGs, ``tracks.json``, an annotated video.

A video is a folder of ``.jpg`` frames, played in natural order of their names (`natural_key`: ``img2`` before
``img10``). Video files (``.mp4`` ...) are refused with a hint: extract their frames first.

Input masks, one list of boolean instance masks per frame, ids ignored (they need not agree from frame to frame):
- a folder of DAVIS-layout PNGs, ``<stem>.png`` per frame (palette: each non-zero index is one instance; grey:
  the foreground is one instance; 16-bit, MOTSChallenge / KITTI-MOTS: each value but 0 and the ignore value 10000
  is one instance), or instance-per-file PNGs ``<stem>_<k>.png`` / ``<stem>/<k>.png``;
- a YouTube-VIS JSON (``masks=<file.json>`` with ``video=<name>`` inside its image root);
- an ``.npz`` with ``masks`` ``[T, K, H, W]`` bool (an all-False slice is an absent instance);
- a MOTS txt (``frame id class height width rle``, `airobject_pyg.data.mots`; the ignore region left out) or a
  MOTChallenge ``det.txt`` / ``gt.txt`` (CSV boxes, each a rectangle mask, the nearer box in front:
  `airobject_pyg.data.mot`); a line's frame is the number in the frame image's name (``000001.jpg`` is 1).

Output, beside the id PNGs: the run's MOTS txt (`mots_lines`), what TrackEval's MOTSChallenge scripts read.

`open_video` checks a video and its masks against each other before any work: every frame reads (no truncated
file) and has one size, no two frames share a name, every mask has its frame's size, no mask PNG names a frame the
folder lacks, and every frame has masks, unless ``missing_masks="empty"`` (then the frames without a mask file are
counted and logged up front, and tracked as frames with no objects).
"""

from __future__ import annotations

import contextlib
import glob
import json
import logging
import os
import re
import zipfile
from collections import Counter
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
from PIL import Image

from airobject_pyg.data.davis import IMAGE_SUFFIXES, read_annotation
from airobject_pyg.data.images import is_hidden, natural_key, truncation
from airobject_pyg.data.mot import box_masks, mot_rows
from airobject_pyg.data.mots import IGNORE, encode_rle, read_mots_png, read_mots_text
from airobject_pyg.data.video import DatasetError
from airobject_pyg.data.ytvis import YTVISDataset
from airobject_pyg.io import atomic_path, atomic_write

log = logging.getLogger(__name__)

MISSING_MASKS = ("error", "empty")
VIDEO_FILE_SUFFIXES = (".mp4", ".avi", ".mov", ".mkv", ".webm", ".m4v", ".mpg", ".mpeg")
MAX_PALETTE_ID = 254
"""The largest identity an id map holds as a DAVIS palette PNG (255 is DAVIS's "void"); a frame with a larger one
is written as a 16-bit grey PNG (value = identity), up to `MAX_ID`."""
MAX_ID = 65535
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
    """A video's frame images (``.jpg``/``.jpeg``, hidden files skipped), in natural order of their names.

    Raises:
        DatasetError: The folder does not exist, is a file (a video file gets a hint to extract its frames), holds
            no frame, or holds two frames of one name (``img1.jpg`` and ``img1.jpeg``).
    """
    folder = Path(folder)
    if folder.is_file():
        if folder.suffix.lower() in VIDEO_FILE_SUFFIXES:
            raise DatasetError(
                f"video {folder} is a video file; the tracker reads a folder of .jpg frames: extract them first, "
                f"e.g. ffmpeg -i {folder} -q:v 2 <frames dir>/%05d.jpg"
            )
        raise DatasetError(f"video {folder} is a file, not a folder of .jpg frames")
    if not folder.is_dir():
        raise DatasetError(f"video folder {folder} does not exist")
    files = [p for p in folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES and not is_hidden(p)]
    if not files:
        raise DatasetError(f"video folder {folder} holds no .jpg frame")
    repeated = sorted(stem for stem, n in Counter(p.stem for p in files).items() if n > 1)
    if repeated:
        raise DatasetError(
            f"video folder {folder}: {len(repeated)} frame names repeat with another suffix (first: {repeated[0]!r}); "
            "each frame's masks and id PNG are named by it"
        )
    return sorted(files, key=lambda p: natural_key(p.stem))


def _instances(labels: np.ndarray) -> list[np.ndarray]:
    return [labels == i for i in np.unique(labels) if i != 0]


def read_labels(path: Path) -> np.ndarray:
    """A label-map PNG: DAVIS palette or grey (`read_annotation`), or 16-bit MOTS (`read_mots_png`: the ignore
    region is background)."""
    with Image.open(path) as image:
        sixteen = image.mode in ("I;16", "I")
    return read_mots_png(path) if sixteen else read_annotation(path)


def _is_mot_csv(path: Path) -> bool:
    """Whether a txt of masks is MOTChallenge's CSV of boxes (else the MOTS txt of RLE masks)."""
    with path.open(encoding="ascii", errors="replace") as handle:
        first = next((line for line in handle if line.strip()), "")
    return "," in first


def frame_number(path: Path, index: int) -> int:
    """A frame's number in the MOT and MOTS txt files: the number of its name (``000001.jpg`` is 1), else its
    position in the video."""
    return int(path.stem) if path.stem.isdigit() else index


def _text_masks(path: Path, frames: list[Path], size: tuple[int, int]) -> Iterator[list[np.ndarray]]:
    if _is_mot_csv(path):
        rows = mot_rows(path)
        for t, frame in enumerate(frames):
            boxes = [r[1] for r in rows.get(frame_number(frame, t), [])]
            yield [m for m in box_masks(boxes, size) if m.any()]
    else:
        table = read_mots_text(path)
        for t, frame in enumerate(frames):
            yield [o.decode(path) for o in table.get(frame_number(frame, t), []) if o.id != IGNORE]


def _png_layout(folder: Path, frames: list[Path]) -> tuple[dict[str, list[Path]], list[Path]]:
    """Per frame stem, its mask PNGs (``[<stem>.png]``, a label map, or its instance-per-file PNGs), and the PNGs
    that belong to no frame. The one rule by which masks are read and checked."""
    claimed: dict[str, list[Path]] = {}
    for frame in frames:
        single = folder / f"{frame.stem}.png"
        if single.is_file():
            claimed[frame.stem] = [single]
            continue
        numbered = re.compile(rf"{re.escape(frame.stem)}_\d+")
        parts = [p for p in folder.glob(f"{glob.escape(frame.stem)}_*.png") if numbered.fullmatch(p.stem)]
        parts = parts or list((folder / frame.stem).glob("*.png"))
        claimed[frame.stem] = sorted((p for p in parts if not is_hidden(p)), key=lambda p: natural_key(p.stem))
    every = [*folder.glob("*.png"), *folder.glob("*/*.png")]
    every = [p for p in every if not any(is_hidden(part) for part in p.relative_to(folder).parts)]
    used = {p for files in claimed.values() for p in files}
    return claimed, sorted((p for p in every if p not in used), key=lambda p: natural_key(str(p)))


def _png_masks(folder: Path, frames: list[Path]) -> Iterator[list[np.ndarray]]:
    claimed, _ = _png_layout(folder, frames)
    for frame in frames:
        files = claimed[frame.stem]
        if files == [folder / f"{frame.stem}.png"]:
            yield _instances(read_labels(files[0]))
        else:
            yield [read_annotation(p) > 0 for p in files]


def _ytvis_video(path: Path, frames: list[Path], video: str | None):
    if video is None:
        raise DatasetError(f"mask file {path}: a YouTube-VIS JSON needs the video's name (video=<frames dir>)")
    dataset = YTVISDataset(path, Path(frames[0]).parent.parent, videos=[video], check_images=False)
    return dataset.load(video)


def read_masks(
    masks: str | os.PathLike, frames: list[Path], video: str | None = None, size: tuple[int, int] | None = None
) -> Iterator[list[np.ndarray]]:
    """Per frame (in the order of ``frames``), its instance masks (see the module docstring); a frame without a mask
    file has none (`open_video` counts those before any work).

    Args:
        masks: The masks' folder or file.
        frames: The frame images.
        video: The video's name in a YouTube-VIS JSON.
        size: ``(H, W)`` of the frames (MOTChallenge boxes; read from the first frame when not given).

    Raises:
        DatasetError: The masks cannot be read, or their number of frames disagrees with the frames'.
    """
    path = Path(masks)
    if path.is_dir():
        yield from _png_masks(path, frames)
    elif path.suffix == ".txt":
        yield from _text_masks(path, frames, size or _image_size(frames[0], "frame"))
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
        loaded = _ytvis_video(path, frames, video)
        if len(loaded.frames) != len(frames):
            raise DatasetError(f"{path}: video {video!r} has {len(loaded.frames)} frames, the folder {len(frames)}")
        for frame in loaded.frames:
            yield list(frame.masks.values())
    else:
        raise DatasetError(f"masks {path}: neither a folder of PNGs, an .npz, a YouTube-VIS .json nor a .txt")


@dataclass(frozen=True)
class VideoInput:
    """A video's frames and instance masks, checked against each other by `open_video`.

    Attributes:
        video: The frames folder.
        masks: The masks (a folder of PNGs, an ``.npz`` or a YouTube-VIS ``.json``).
        frames: The frame images in natural order of their names.
        size: ``(H, W)`` of every frame and mask.
        unmasked: How many frames have no mask file (tracked as frames with no objects).
    """

    video: Path
    masks: Path
    frames: list[Path]
    size: tuple[int, int]
    unmasked: int = 0

    def __len__(self) -> int:
        return len(self.frames)

    def __iter__(self) -> Iterator[tuple[Path, list[np.ndarray]]]:
        """``(frame image, its instance masks)`` per frame, in order."""
        return zip(self.frames, read_masks(self.masks, self.frames, self.video.name, self.size), strict=True)


def _image_size(path: Path, what: str) -> tuple[int, int]:
    """``(H, W)`` of an image from its header; a missing, truncated or unreadable file is an error naming it."""
    reason = truncation(path)
    if reason is None:
        try:
            with Image.open(path) as image:
                width, height = image.size
            return height, width
        except OSError as error:
            reason = f"it cannot be read as an image ({error})"
    raise DatasetError(f"{what} {path}: {reason}")


def _npz_shape(path: Path) -> tuple[int, ...]:
    """The shape of an ``.npz``'s ``masks`` array, read from its header (the array is not loaded)."""
    try:
        with zipfile.ZipFile(path) as archive:
            names = archive.namelist()
            if "masks.npy" in names:
                with archive.open("masks.npy") as handle:
                    version = np.lib.format.read_magic(handle)
                    read_header = (
                        np.lib.format.read_array_header_1_0
                        if version == (1, 0)
                        else np.lib.format.read_array_header_2_0
                    )
                    shape, _, _ = read_header(handle)
    except (OSError, ValueError, zipfile.BadZipFile) as error:
        raise DatasetError(f"mask file {path}: not a readable .npz ({type(error).__name__}: {error})") from None
    if "masks.npy" not in names:
        raise DatasetError(f"mask file {path}: no 'masks' array [T, K, H, W] (files: {names})")
    return tuple(shape)


def _check_png_masks(folder: Path, frames: list[Path], size: tuple[int, int], missing_masks: str) -> int:
    claimed, unclaimed = _png_layout(folder, frames)
    if not unclaimed and not any(claimed.values()):
        video = frames[0].parent
        raise DatasetError(f"masks folder {folder} holds no mask PNG for the {len(frames)} frames of {video}")
    if unclaimed:
        raise DatasetError(
            f"masks folder {folder}: {len(unclaimed)} PNGs belong to no frame of {frames[0].parent} (first: "
            f"{unclaimed[0].relative_to(folder)}; its {len(frames)} frames are {frames[0].name} ... "
            f"{frames[-1].name}): masks and frames must be of one video"
        )
    missing = [f for f in frames if not claimed[f.stem]]
    if missing and missing_masks == "error":
        first = missing[0].stem
        raise DatasetError(
            f"masks folder {folder}: {len(missing)} of {len(frames)} frames have no mask PNG (first: "
            f"{missing[0].name}, looked for {first}.png, {first}_<k>.png and {first}/<k>.png); give masks for every "
            "frame, or "
            "missing_masks=empty to track those frames as frames with no objects"
        )
    for frame in frames:
        for png in claimed[frame.stem]:
            found = _image_size(png, "mask")
            if found != size:
                raise DatasetError(
                    f"mask {png} is {found[0]}x{found[1]} (HxW) but its frame {frame} is {size[0]}x{size[1]}"
                )
    return len(missing)


def open_video(video: str | os.PathLike, masks: str | os.PathLike, missing_masks: str = "error") -> VideoInput:
    """A video folder and its masks, checked against each other before any work (see the module docstring).

    Reads the frames' and mask PNGs' headers and ends (not their pixels), an ``.npz``'s array header, a JSON's
    annotations.

    Args:
        video: The folder of frames.
        masks: A folder of mask PNGs, an ``.npz`` or a YouTube-VIS ``.json``.
        missing_masks: ``"error"`` (a frame without a mask file is refused) or ``"empty"`` (it has no objects; the
            count is logged). A masks folder without any PNG for the video is refused either way.

    Returns:
        The checked input; iterate it for ``(frame, masks)`` pairs.

    Raises:
        ValueError: ``missing_masks`` is unknown.
        DatasetError: A frame or mask is missing, unreadable, of another size or count (the message names the
            file, the sizes or the counts).
    """
    if missing_masks not in MISSING_MASKS:
        raise ValueError(f"missing_masks must be one of {MISSING_MASKS}, got {missing_masks!r}")
    video, masks = Path(video), Path(masks)
    frames = frame_files(video)
    size = _image_size(frames[0], "frame")
    for frame in frames[1:]:
        found = _image_size(frame, "frame")
        if found != size:
            raise DatasetError(
                f"frame {frame} is {found[0]}x{found[1]} (HxW) but {frames[0]} is {size[0]}x{size[1]}; all frames "
                "of a video must have one size"
            )
    unmasked = 0
    if masks.is_dir():
        unmasked = _check_png_masks(masks, frames, size, missing_masks)
        if unmasked:
            log.warning(
                "masks %s: %d of %d frames have no mask file; they are tracked as frames with no objects "
                "(missing_masks=empty)",
                masks,
                unmasked,
                len(frames),
            )
    elif not masks.exists():
        raise DatasetError(f"masks {masks} does not exist")
    elif masks.suffix == ".npz":
        shape = _npz_shape(masks)
        if len(shape) != 4 or shape[0] != len(frames) or tuple(shape[2:]) != size:
            raise DatasetError(
                f"mask file {masks}: masks is {list(shape)}, expected [{len(frames)}, K, {size[0]}, {size[1]}] for the "
                f"{len(frames)} frames of {video} ({size[0]}x{size[1]})"
            )
    elif masks.suffix == ".json":
        loaded = _ytvis_video(masks, frames, video.name)
        names = [f.image_path.name for f in loaded.frames]
        if names != [f.name for f in frames]:
            raise DatasetError(
                f"mask file {masks}: video {video.name!r} lists {len(names)} frames ({names[0]} ... {names[-1]}), the "
                f"folder {video} holds {len(frames)} ({frames[0].name} ... {frames[-1].name}) in natural order"
            )
        if (loaded.height, loaded.width) != size:
            raise DatasetError(
                f"mask file {masks}: video {video.name!r} is {loaded.height}x{loaded.width} (HxW), its frames "
                f"{size[0]}x{size[1]}"
            )
    elif masks.suffix == ".txt":
        _check_text_masks(masks, frames, size)
    else:
        raise DatasetError(f"masks {masks}: neither a folder of PNGs, an .npz, a YouTube-VIS .json nor a .txt")
    return VideoInput(video, masks, frames, size, unmasked)


def _check_text_masks(path: Path, frames: list[Path], size: tuple[int, int]) -> None:
    """A MOTS txt or MOTChallenge CSV: every line reads, names a frame of the video, and (MOTS) is of its size."""
    numbers = {frame_number(f, t) for t, f in enumerate(frames)}
    if _is_mot_csv(path):
        table = mot_rows(path)
    else:
        table = read_mots_text(path)
        for rows in table.values():
            for row in rows:
                if (row.height, row.width) != size:
                    raise DatasetError(
                        f"mask file {path}, line {row.line}: a {row.height}x{row.width} mask, but the frames of "
                        f"{frames[0].parent} are {size[0]}x{size[1]} (HxW)"
                    )
    unknown = sorted(set(table) - numbers)
    if unknown:
        raise DatasetError(
            f"mask file {path}: frame {unknown[0]} is not a frame of {frames[0].parent} ({len(frames)} frames, "
            f"{frames[0].name} ... {frames[-1].name}); a line's frame is the number in the frame's name"
        )


def id_labels(masks: list[np.ndarray], ids: list[int], shape: tuple[int, int]) -> np.ndarray:
    """One frame's identity map: pixel value = identity (0 = background or untracked; where masks overlap, the
    later mask's), ``uint8`` while every identity is at most `MAX_PALETTE_ID`, else ``uint16``.

    Raises:
        ValueError: An identity above `MAX_ID`.
    """
    largest = max(ids, default=0)
    if largest > MAX_ID:
        raise ValueError(f"identity {largest} does not fit a 16-bit PNG (at most {MAX_ID} identities)")
    labels = np.zeros(shape, np.uint8 if largest <= MAX_PALETTE_ID else np.uint16)
    for mask, i in zip(masks, ids):
        labels[mask] = i
    return labels


def mots_lines(number: int, labels: np.ndarray, class_id: int) -> list[str]:
    """One frame's identities (`id_labels`) as MOTS txt lines ``frame id class height width rle``, one per
    identity: disjoint masks, as TrackEval's MOTS reader requires."""
    height, width = labels.shape
    return [
        f"{number} {int(i)} {class_id} {height} {width} {encode_rle(labels == i)}" for i in np.unique(labels) if i != 0
    ]


def write_ids(path: Path, masks: list[np.ndarray], ids: list[int], shape: tuple[int, int]) -> np.ndarray:
    """One frame's identities as a PNG whose pixel value is the identity (0 = background or untracked): a DAVIS
    palette PNG while every identity is at most `MAX_PALETTE_ID`, else a 16-bit grey PNG. `read_ids` reads both.

    Returns:
        The identity map written (`id_labels`).
    """
    labels = id_labels(masks, ids, shape)
    if labels.dtype == np.uint8:
        image = Image.fromarray(labels, mode="P")
        image.putpalette(PALETTE.flatten().tolist())
    else:
        image = Image.fromarray(labels)
    atomic_write(path, lambda f: image.save(f, format="PNG"))
    return labels


def write_text(path: Path, lines: list[str]) -> None:
    """A text file of lines, written atomically."""
    text = "".join(f"{line}\n" for line in lines)
    atomic_write(path, lambda f: f.write(text.encode()))


def read_ids(path: str | os.PathLike) -> np.ndarray:
    """An id map written by `write_ids` (palette or 16-bit): the identities ``uint16`` ``[H, W]``, 0 = none."""
    with Image.open(path) as image:
        if image.mode not in ("P", "I;16", "I"):
            raise DatasetError(f"id map {path}: mode {image.mode!r} is neither a palette nor a 16-bit PNG")
        return np.array(image).astype(np.uint16)


def write_json(path: Path, record: dict) -> None:
    text = json.dumps(record, indent=1) + "\n"
    atomic_write(path, lambda f: f.write(text.encode()))


class AnnotatedVideo:
    """An mp4 of the frames with each identity's mask tinted in its palette colour and its id written on it.

    A context manager: the video is written to a temporary file beside ``path`` (`atomic_path`) and moved into
    place when the block ends; when the block raises (Ctrl-C included) the temporary file is removed.

    Args:
        path: The mp4 to write.
        size: ``(H, W)`` of every frame.
        fps: Frames per second, > 0.
    """

    def __init__(self, path: Path, size: tuple[int, int], fps: float = 10.0) -> None:
        if isinstance(fps, bool) or not isinstance(fps, int | float) or not fps > 0:
            raise ValueError(f"fps must be a number > 0, got {fps!r}")
        self.path, self.size, self.fps = Path(path), tuple(size), float(fps)
        self._writer: cv2.VideoWriter | None = None
        self._stack: contextlib.ExitStack | None = None

    def __enter__(self) -> AnnotatedVideo:
        with contextlib.ExitStack() as stack:
            tmp = stack.enter_context(atomic_path(self.path, ".mp4"))
            height, width = self.size
            self._writer = cv2.VideoWriter(str(tmp), cv2.VideoWriter_fourcc(*"mp4v"), self.fps, (width, height))
            stack.callback(self._writer.release)  # released before the file is moved (or removed)
            if not self._writer.isOpened():
                raise OSError(f"OpenCV cannot write an mp4 video to {tmp}")
            self._stack = stack.pop_all()
        return self

    def __exit__(self, *exc) -> bool | None:
        return self._stack.__exit__(*exc)

    def add(self, image_bgr: np.ndarray, masks: list[np.ndarray], ids: list[int]) -> None:
        """Append one frame (BGR ``[H, W, 3]``, of the video's size) with its masks and their identities."""
        if self._writer is None:
            raise RuntimeError("AnnotatedVideo.add: use the video as a context manager (with AnnotatedVideo(...) as v)")
        if tuple(image_bgr.shape[:2]) != self.size:
            raise ValueError(f"a frame is {tuple(image_bgr.shape[:2])}, the video {self.size} (HxW)")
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
        self._writer.write(frame)

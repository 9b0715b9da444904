"""The feature cache's files: what one video's ``.npz`` holds, how it is packed, read back and checked, and the keys
of the directories they live in.

A video file holds, for every frame and every object whose mask is non-empty there, the keypoints inside the mask
(pixels), their descriptors and the mask's box, as flat arrays plus offsets (`KEYS`); with a crop embedder also each
object's crop embeddings (the embedder's ``keys``: ``crop``, and ``crop_masked`` with ``masked=True``;
`airobject_pyg.features.crops.CROP_KEYS`).
It records the format version (`FORMAT_VERSION`: a file of another version is extracted again) and the reader's
``fingerprint`` of what the video was read from (``source``; `airobject_pyg.data.video`), so that edited masks or
replaced frames are never served from an old file, and, for a stamp of files, the digest of their bytes
(``source_content``): a file whose stamp differs but whose files hold the same bytes (the dataset copied anew, with
new modification times) is still current.

Directories: ``<backend name>-<hash of its settings>`` (`settings_key`) and, below it, ``<data name>-<hash of the
dataset's root>`` (`dataset_key`). How files are written (atomically), resumed, locked and shared between processes
is `airobject_pyg.features.cache`.
"""

from __future__ import annotations

import hashlib
import json
import os
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from airobject_pyg.data.video import FileStamp, VideoDataset
from airobject_pyg.features.base import KeypointBackend
from airobject_pyg.features.crops import CropEmbedder
from airobject_pyg.features.objects import ObjectPoints

FORMAT_VERSION = 2
KEYS = (
    "version",
    "name",
    "source",
    "image_size",
    "image_paths",
    "frame",
    "object",
    "box",
    "offset",
    "keypoints",
    "descriptors",
)
"""The arrays of every video file (the crop embeddings, the crop embedder's ``keys``, come on top when the cache has
one)."""

_READ_ERRORS = (OSError, ValueError, EOFError, zipfile.BadZipFile)


class CacheError(ValueError):
    """A cache file that cannot be used: the message names the file and the problem."""


@dataclass(frozen=True)
class VideoFeatures:
    """The cached features of one video.

    Attributes:
        name: The video's name.
        frames: Per frame (in time order), object id -> its points, for every object with a non-empty mask there.
        image_size: ``(H, W)`` of the frames.
        image_paths: Each frame's image file, as the dataset reader gave it.
        source: The reader's fingerprint of the video when it was extracted ("" when the reader has none).
    """

    name: str
    frames: list[dict[int, ObjectPoints]]
    image_size: tuple[int, int]
    image_paths: tuple[str, ...] = ()
    source: str = ""


def settings_key(backend: KeypointBackend, crops: CropEmbedder | None = None) -> str:
    """``<backend name>-<first 12 hex digits of the SHA-1 of its settings as sorted JSON>`` (with a crop embedder,
    of ``{"backend": <its settings>, "crops": <the embedder's>}``)."""
    settings = backend.settings() if crops is None else {"backend": backend.settings(), "crops": crops.settings()}
    text = json.dumps(settings, sort_keys=True)
    return f"{backend.name}-{hashlib.sha1(text.encode()).hexdigest()[:12]}"


def dataset_key(name: str, dataset: VideoDataset) -> str:
    """``<name>-<first 8 hex digits of the SHA-1 of the dataset's resolved root>`` (of its parts' roots, one per
    line, for a `VideoUnion`).

    The root's hash keeps two datasets of one config name (another ``data.root``, or splits with their own roots)
    apart; splits read from one root share a directory, so a video in two splits is extracted once.
    """
    parts = getattr(dataset, "parts", None) or [dataset]
    where = "\n".join(str(Path(p.root).resolve()) for p in parts)
    return f"{name}-{hashlib.sha1(where.encode()).hexdigest()[:8]}"


def check_video_name(video_name: str) -> str:
    """The name, if it is a plain file name (the file of a video is ``<name>.npz``); a `ValueError` otherwise."""
    if not video_name or video_name in (".", "..") or "/" in video_name or os.sep in video_name:
        raise ValueError(f"video name must be a plain file name (no path separators), got {video_name!r}")
    return video_name


def pack(
    name: str,
    frames: list[dict[int, ObjectPoints]],
    image_size,
    image_paths,
    dim: int,
    source: str,
    crop_keys: tuple[str, ...] = (),
    crop_dim: int = 0,
    source_content: str = "",
) -> dict[str, np.ndarray]:
    """The arrays of a video file (`KEYS`, and ``crop_keys``) for the frames done so far.

    Args:
        name: The video's name.
        frames: Per frame, object id -> its points.
        image_size: ``(H, W)``.
        image_paths: The image file of each of ``frames``.
        dim: The descriptor width ``D`` (the shape of an empty descriptor array).
        source: The reader's fingerprint of the video.
        crop_keys: The crop embeddings to store (the crop embedder's ``keys``; none without one).
        crop_dim: Their width.
        source_content: The digest of the bytes of the files ``source`` stamps (`FileStamp.content`; "" unknown).
    """
    entries = [(t, obj, points) for t, objects in enumerate(frames) for obj, points in objects.items()]
    counts = np.array([len(p) for _, _, p in entries], dtype=np.int64)
    embeddings = {
        key: np.array([p.embeddings[key] for _, _, p in entries], dtype=np.float32).reshape(-1, crop_dim)
        for key in crop_keys
    }
    return embeddings | {
        "version": np.array(FORMAT_VERSION),
        "name": np.array(name),
        "source": np.array(source),
        "source_content": np.array(source_content),
        "image_size": np.array(image_size, dtype=np.int64),
        "image_paths": np.array(list(image_paths), dtype=str).reshape(len(frames)),
        "frame": np.array([t for t, _, _ in entries], dtype=np.int64),
        "object": np.array([obj for _, obj, _ in entries], dtype=np.int64),
        "box": np.array([p.box for _, _, p in entries], dtype=np.float64).reshape(-1, 4),
        "offset": np.concatenate([[0], np.cumsum(counts)]).astype(np.int64),
        "keypoints": np.concatenate([p.keypoints for _, _, p in entries] or [np.zeros((0, 2))]).astype(np.float32),
        "descriptors": np.concatenate([p.descriptors for _, _, p in entries] or [np.zeros((0, dim))]).astype(
            np.float32
        ),
    }


def unpack(
    path: Path, arrays: dict[str, np.ndarray], dim: int, embedding_keys: tuple[str, ...] = (), crop_dim: int = 0
) -> VideoFeatures:
    """Rebuild `VideoFeatures` from the arrays of a file, checking that they are consistent (a `CacheError` naming
    ``path`` if not)."""
    missing = [k for k in (*KEYS, *embedding_keys) if k not in arrays]
    if missing:
        raise CacheError(f"cache file {path} lacks the arrays {missing}")
    if int(arrays["version"]) != FORMAT_VERSION:
        raise CacheError(f"cache file {path} has format version {int(arrays['version'])}, expected {FORMAT_VERSION}")
    frame, obj, box, offset = arrays["frame"], arrays["object"], arrays["box"], arrays["offset"]
    keypoints, descriptors, names = arrays["keypoints"], arrays["descriptors"], arrays["image_paths"]
    num_entries, num_frames = len(frame), len(names)
    consistent = (
        obj.shape == (num_entries,)
        and box.shape == (num_entries, 4)
        and offset.shape == (num_entries + 1,)
        and offset[0] == 0
        and bool(np.all(np.diff(offset) >= 0))
        and keypoints.shape == (int(offset[-1]), 2)
        and descriptors.shape == (int(offset[-1]), dim)
        and bool(np.all((frame >= 0) & (frame < num_frames)))
        and all(arrays[k].shape == (num_entries, crop_dim) for k in embedding_keys)
    )
    if not consistent:
        raise CacheError(
            f"cache file {path} is inconsistent (entries {num_entries}, offsets {list(offset.shape)}, keypoints "
            f"{list(keypoints.shape)}, descriptors {list(descriptors.shape)}, expected dim {dim}"
            + "".join(f", {k} {list(arrays[k].shape)}" for k in embedding_keys)
            + (f", expected crop dim {crop_dim})" if crop_dim else ")")
        )
    frames: list[dict[int, ObjectPoints]] = [{} for _ in range(num_frames)]
    for e in range(num_entries):
        lo, hi = offset[e], offset[e + 1]
        frames[int(frame[e])][int(obj[e])] = ObjectPoints(
            keypoints[lo:hi],
            descriptors[lo:hi],
            tuple(float(v) for v in box[e]),
            {k: arrays[k][e] for k in embedding_keys},
        )
    height, width = (int(v) for v in arrays["image_size"])
    return VideoFeatures(
        str(arrays["name"]), frames, (height, width), tuple(str(n) for n in names), str(arrays["source"])
    )


def read_video_file(path: Path, dim: int, crop_keys: tuple[str, ...] = (), crop_dim: int = 0) -> VideoFeatures:
    """Read and check a video file; a `CacheError` naming the file if it is unreadable or inconsistent."""
    try:
        with np.load(path, allow_pickle=False) as npz:
            arrays = {k: npz[k] for k in npz.files}
    except _READ_ERRORS as error:
        raise CacheError(f"cache file {path} is unreadable ({type(error).__name__}: {error})") from error
    return unpack(path, arrays, dim, crop_keys, crop_dim)


def file_version(path: Path) -> int | None:
    """The format version of a video file, or None when it does not read."""
    try:
        with np.load(path, allow_pickle=False) as npz:
            return int(npz["version"])
    except (*_READ_ERRORS, KeyError):
        return None


def is_current(path: Path, crop_keys: tuple[str, ...] = (), source: str | None = None) -> bool:
    """Whether a video file is usable: it exists, opens, has this format's arrays (and the crop embeddings
    ``crop_keys``) and, when ``source`` (the reader's fingerprint now) is given, was computed from that: the same
    stamp, or, for a `FileStamp` that differs, the same bytes of the same files (`FileStamp.content`; files
    written before that was recorded are then extracted again).

    This reads the archive's index and two small arrays, not the features (cheap for a large cache);
    `read_video_file` checks everything.
    """
    if not path.is_file():
        return False
    try:
        with np.load(path, allow_pickle=False) as npz:
            keys = {*KEYS, *crop_keys}
            if not keys <= set(npz.files) or int(npz["version"]) != FORMAT_VERSION:
                return False
            if source is None or str(npz["source"]) == source:
                return True
            if not isinstance(source, FileStamp) or "source_content" not in npz.files:
                return False
            stored = str(npz["source_content"])
            return bool(stored) and stored == source.content()
    except _READ_ERRORS:
        return False

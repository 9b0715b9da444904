"""Keypoint extraction over whole datasets, cached per video, resumable, written atomically.

Layout: ``<cache_dir>/<backend name>-<hash of its settings>/<dataset>/<video>.npz`` plus
``<cache_dir>/<backend name>-<hash>/settings.json`` (the backend's name, dim and settings, for people); ``<dataset>``
is the data config's name plus a hash of the dataset's root (`FeatureCache.for_dataset`). Each video
file holds, for every frame and every object whose mask is non-empty there, the keypoints inside the mask (pixels),
their descriptors and the mask's box, as flat arrays plus offsets.

Resuming: videos with a valid file are skipped. Inside a video, the frames done so far are saved to
``<video>.partial.npz`` when the extraction is interrupted (any exception, Ctrl-C included) and every
``checkpoint_seconds``; the next run continues from there. A process killed outright loses at most the frames since
the last checkpoint. Every file is written to a temporary file in the same directory and moved into place with
``os.replace``, so a reader never sees a truncated file; an unreadable file is treated as missing (with a warning)
and computed again.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import logging
import os
import time
import warnings
import zipfile
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
from hydra.utils import instantiate
from omegaconf import DictConfig
from tqdm.auto import tqdm

from airobject_pyg.data.video import DatasetError, Frame, Video, VideoDataset
from airobject_pyg.features.base import KeypointBackend
from airobject_pyg.graphs import mask_box, points_in_mask
from airobject_pyg.io import atomic_write

log = logging.getLogger(__name__)

FORMAT_VERSION = 1
_KEYS = ("version", "name", "image_size", "image_paths", "frame", "object", "box", "offset", "keypoints", "descriptors")

Box = tuple[float, float, float, float]


class CacheError(ValueError):
    """A cache file that cannot be used: the message names the file and the problem."""


@dataclass(frozen=True)
class ObjectPoints:
    """One object in one frame.

    Attributes:
        keypoints: Pixel positions ``(x, y)`` of the frame's keypoints inside the object's mask, float32 ``[M, 2]``.
            M may be 0: a non-empty mask with no keypoint in it.
        descriptors: Their descriptors, float32 ``[M, D]``.
        box: The mask's bounding box ``(x0, y0, x1, y1)``: inclusive pixel extents (`airobject_pyg.graphs.mask_box`).
    """

    keypoints: np.ndarray
    descriptors: np.ndarray
    box: Box

    def __len__(self) -> int:
        return len(self.keypoints)


@dataclass(frozen=True)
class VideoFeatures:
    """The cached features of one video.

    Attributes:
        name: The video's name.
        frames: Per frame (in time order), object id -> its points, for every object with a non-empty mask there.
        image_size: ``(H, W)`` of the frames.
        image_paths: Each frame's image file, as the dataset reader gave it.
    """

    name: str
    frames: list[dict[int, ObjectPoints]]
    image_size: tuple[int, int]
    image_paths: tuple[str, ...] = ()


@dataclass
class ExtractStats:
    """What one extraction run did.

    Attributes:
        videos: Videos in the dataset.
        cached: Of these, videos already cached (skipped).
        frames: Frames computed in this run (frames resumed from a partial file are not counted).
        object_frames: Object-frames computed (objects with a non-empty mask, summed over those frames).
        empty_object_frames: Of these, object-frames with no keypoint inside the mask (the graph code skips them).
        keypoints: Keypoints inside masks, summed over the computed object-frames.
    """

    videos: int = 0
    cached: int = 0
    frames: int = 0
    object_frames: int = 0
    empty_object_frames: int = 0
    keypoints: int = 0

    def add_frame(self, points: dict[int, ObjectPoints]) -> None:
        """Count one computed frame."""
        self.frames += 1
        self.object_frames += len(points)
        self.empty_object_frames += sum(len(p) == 0 for p in points.values())
        self.keypoints += sum(len(p) for p in points.values())


def settings_key(backend: KeypointBackend) -> str:
    """``<backend name>-<first 12 hex digits of the SHA-1 of its settings as sorted JSON>``."""
    text = json.dumps(backend.settings(), sort_keys=True)
    return f"{backend.name}-{hashlib.sha1(text.encode()).hexdigest()[:12]}"


def read_image(path: Path) -> np.ndarray:
    """A frame's image as grey uint8 ``[H, W]``, or a `DatasetError` naming the file."""
    image = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    if image is None:
        reason = "it does not exist" if not Path(path).exists() else "OpenCV cannot decode it"
        raise DatasetError(f"cannot read frame image {path}: {reason}")
    return image


def object_points(
    keypoints: np.ndarray, descriptors: np.ndarray, masks: dict[int, np.ndarray]
) -> dict[int, ObjectPoints]:
    """Group a frame's keypoints by object mask.

    Args:
        keypoints: The frame's keypoints ``(x, y)`` in pixels.
        descriptors: Their descriptors.
        masks: Object id -> boolean mask; empty masks are left out of the result.

    Returns:
        Object id -> the keypoints inside its mask (`airobject_pyg.graphs.points_in_mask`: nearest pixel, inside
        the image), their descriptors and the mask box, in id order.

    Shapes:
        keypoints ``[N, 2]``, descriptors ``[N, D]``, masks ``[H, W]`` each.
    """
    result = {}
    for obj in sorted(masks):
        mask = masks[obj]
        if not mask.any():
            continue
        inside = points_in_mask(keypoints, mask)
        result[obj] = ObjectPoints(keypoints[inside], descriptors[inside], mask_box(mask))
    return result


def _read_frame(frame: Frame, image_size: tuple[int, int]) -> np.ndarray:
    """A frame's grey image, checked against the video's size and the sizes of its masks."""
    image = read_image(frame.image_path)
    if image.shape != tuple(image_size):
        raise DatasetError(
            f"frame image {frame.image_path} is {image.shape[0]}x{image.shape[1]} (HxW) but its video is "
            f"{image_size[0]}x{image_size[1]}"
        )
    for obj, mask in frame.masks.items():
        if mask.shape != image.shape:
            raise DatasetError(
                f"mask of object {obj} for frame {frame.image_path} has shape {list(mask.shape)}, "
                f"but the image is {list(image.shape)}"
            )
    return image


def extract_frames(
    backend: KeypointBackend, frames: list[Frame], image_size: tuple[int, int]
) -> list[dict[int, ObjectPoints]]:
    """Read frames' images, run the backend once on them (`KeypointBackend.detect_batch`: one forward pass for the
    backends that batch) and group each frame's keypoints by object mask.

    Args:
        backend: The keypoint backend.
        frames: The frames (image paths and masks).
        image_size: The video's ``(H, W)``; every image and mask must have it.

    Returns:
        Per frame, object id -> points, as `object_points` gives.

    Raises:
        DatasetError: An image cannot be read, or it or a mask has another size (the message names the file).
    """
    images = [_read_frame(frame, image_size) for frame in frames]
    detections = backend.detect_batch(images)
    return [object_points(kp, desc, frame.masks) for frame, (kp, desc) in zip(frames, detections)]


def extract_frame(backend: KeypointBackend, frame: Frame, image_size: tuple[int, int]) -> dict[int, ObjectPoints]:
    """`extract_frames` of one frame."""
    return extract_frames(backend, [frame], image_size)[0]


def _check_name(video_name: str) -> str:
    if not video_name or video_name in (".", "..") or "/" in video_name or os.sep in video_name:
        raise ValueError(f"video name must be a plain file name (no path separators), got {video_name!r}")
    return video_name


def _pack(name: str, frames: list[dict[int, ObjectPoints]], image_size, image_paths, dim: int) -> dict[str, np.ndarray]:
    entries = [(t, obj, points) for t, objects in enumerate(frames) for obj, points in objects.items()]
    counts = np.array([len(p) for _, _, p in entries], dtype=np.int64)
    return {
        "version": np.array(FORMAT_VERSION),
        "name": np.array(name),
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


def _unpack(path: Path, arrays: dict[str, np.ndarray], dim: int) -> VideoFeatures:
    """Rebuild `VideoFeatures` from the arrays of a file, checking that they are consistent."""
    missing = [k for k in _KEYS if k not in arrays]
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
    )
    if not consistent:
        raise CacheError(
            f"cache file {path} is inconsistent (entries {num_entries}, offsets {list(offset.shape)}, keypoints "
            f"{list(keypoints.shape)}, descriptors {list(descriptors.shape)}, expected dim {dim})"
        )
    frames: list[dict[int, ObjectPoints]] = [{} for _ in range(num_frames)]
    for e in range(num_entries):
        lo, hi = offset[e], offset[e + 1]
        frames[int(frame[e])][int(obj[e])] = ObjectPoints(
            keypoints[lo:hi], descriptors[lo:hi], tuple(float(v) for v in box[e])
        )
    height, width = (int(v) for v in arrays["image_size"])
    return VideoFeatures(str(arrays["name"]), frames, (height, width), tuple(str(n) for n in names))


def _read(path: Path, dim: int) -> VideoFeatures:
    """Read and check a cache file; a `CacheError` naming the file if it is unreadable or inconsistent."""
    try:
        with np.load(path, allow_pickle=False) as npz:
            arrays = {k: npz[k] for k in npz.files}
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as error:
        raise CacheError(f"cache file {path} is unreadable ({type(error).__name__}: {error})") from error
    return _unpack(path, arrays, dim)


class FeatureCache:
    """The extracted features of one dataset with one backend.

    Args:
        cache_dir: The cache root (``paths.cache_dir``).
        backend: The keypoint backend; its name and settings pick the subdirectory.
        dataset_name: The dataset's directory name (`for_dataset` makes it from the config name and the root);
            it may hold ``/`` to nest.
        checkpoint_seconds: Save the frames done so far of the video being extracted at least this often.

    Attributes:
        directory: ``<cache_dir>/<settings_key(backend)>/<dataset_name>``, where the video files go.
    """

    def __init__(
        self,
        cache_dir: str | Path,
        backend: KeypointBackend,
        dataset_name: str,
        checkpoint_seconds: float = 60.0,
    ) -> None:
        parts = Path(dataset_name).parts
        if not parts or any(p in (".", "..") for p in parts) or Path(dataset_name).is_absolute():
            raise ValueError(f"dataset_name must be a relative name like 'davis' or 'davis/val', got {dataset_name!r}")
        self.backend = backend
        self.dataset_name = dataset_name
        self.backend_dir = Path(cache_dir) / settings_key(backend)
        self.directory = self.backend_dir / dataset_name
        self.checkpoint_seconds = float(checkpoint_seconds)

    @classmethod
    def for_dataset(
        cls, cache_dir: str | Path, backend: KeypointBackend, name: str, dataset: VideoDataset, **kwargs
    ) -> FeatureCache:
        """The cache of a dataset: ``<name>-<first 8 hex digits of the SHA-1 of its resolved root>`` (of its parts'
        roots, one per line, for a `VideoUnion`).

        The root's hash keeps two datasets of one config name (another ``data.root``, or splits with their own
        roots) apart; splits read from one root share a directory, so a video in two splits is extracted once.

        Args:
            cache_dir: The cache root.
            backend: The keypoint backend.
            name: The data config's name (``data.name``).
            dataset: The dataset; only its ``root`` is read.
            **kwargs: Passed on to `FeatureCache`.
        """
        parts = getattr(dataset, "parts", None) or [dataset]
        where = "\n".join(str(Path(p.root).resolve()) for p in parts)
        return cls(cache_dir, backend, f"{name}-{hashlib.sha1(where.encode()).hexdigest()[:8]}", **kwargs)

    def path(self, video_name: str) -> Path:
        """The file of a video."""
        return self.directory / f"{_check_name(video_name)}.npz"

    def _partial_path(self, video_name: str) -> Path:
        return self.directory / f"{_check_name(video_name)}.partial.npz"

    def has(self, video_name: str) -> bool:
        """Whether a video has a usable file: it exists, opens, and has this format's arrays.

        This reads the archive's index, not the arrays (cheap for a large cache); `load` checks everything.
        """
        path = self.path(video_name)
        if not path.is_file():
            return False
        try:
            with np.load(path, allow_pickle=False) as npz:
                return set(_KEYS) <= set(npz.files) and int(npz["version"]) == FORMAT_VERSION
        except (OSError, ValueError, EOFError, zipfile.BadZipFile):
            return False

    def load(self, video_name: str) -> VideoFeatures:
        """The cached features of a video.

        Raises:
            FileNotFoundError: The video has not been extracted (the message says how to run the extraction).
            CacheError: The file is unreadable or inconsistent.
        """
        path = self.path(video_name)
        if not path.is_file():
            raise FileNotFoundError(
                f"no cached features for video {video_name!r} at {path}: run the extraction first "
                "(python -m airobject_pyg.extract data=<name> features=<backend>)"
            )
        return _read(path, self.backend.dim)

    def _write(self, path: Path, arrays: dict[str, np.ndarray]) -> None:
        atomic_write(path, lambda f: np.savez(f, **arrays))

    def _write_settings(self) -> None:
        record = {"backend": self.backend.name, "dim": self.backend.dim, "settings": self.backend.settings()}
        path = self.backend_dir / "settings.json"
        if path.is_file():
            with contextlib.suppress(ValueError, OSError):
                if json.loads(path.read_text()) == record:
                    return
        text = json.dumps(record, indent=2, sort_keys=True) + "\n"
        atomic_write(path, lambda f: f.write(text.encode()))

    def _resume(self, video: Video) -> list[dict[int, ObjectPoints]]:
        """The frames already done of a video from its partial file (none when there is no usable one)."""
        path = self._partial_path(video.name)
        if not path.is_file():
            return []
        try:
            partial = _read(path, self.backend.dim)
        except CacheError as error:
            warnings.warn(f"ignoring partial extraction: {error}", stacklevel=3)
            return []
        paths = tuple(str(f.image_path) for f in video.frames[: len(partial.frames)])
        if partial.image_size != (video.height, video.width) or partial.image_paths != paths:
            warnings.warn(f"ignoring partial extraction {path}: its frames are not those of the video", stacklevel=3)
            return []
        return partial.frames

    def _pack_video(self, video: Video, frames: list[dict[int, ObjectPoints]]) -> dict[str, np.ndarray]:
        paths = [str(f.image_path) for f in video.frames[: len(frames)]]
        return _pack(video.name, frames, (video.height, video.width), paths, self.backend.dim)

    def extract_video(self, video: Video, stats: ExtractStats | None = None, progress: bool = False) -> None:
        """Extract one video (continuing from its partial file if any) and write its cache file.

        Args:
            video: The video.
            stats: Counts to add the computed frames to.
            progress: Show a progress bar over the frames.
        """
        _check_name(video.name)
        stats = stats if stats is not None else ExtractStats()
        frames = self._resume(video)
        saved = len(frames)
        last_save = time.monotonic()
        bar = tqdm(
            total=len(video.frames), initial=saved, desc=video.name, unit="frame", leave=False, disable=not progress
        )
        try:
            todo, step = video.frames[saved:], max(1, int(self.backend.batch_size))
            for start in range(0, len(todo), step):
                for points in extract_frames(self.backend, todo[start : start + step], (video.height, video.width)):
                    frames.append(points)
                    stats.add_frame(points)
                    bar.update()
                if time.monotonic() - last_save >= self.checkpoint_seconds and len(frames) < len(video.frames):
                    self._write(self._partial_path(video.name), self._pack_video(video, frames))
                    saved, last_save = len(frames), time.monotonic()
        except BaseException:
            if len(frames) > saved:
                self._write(self._partial_path(video.name), self._pack_video(video, frames))
            raise
        finally:
            bar.close()
        self._write(self.path(video.name), self._pack_video(video, frames))
        with contextlib.suppress(FileNotFoundError):
            self._partial_path(video.name).unlink()

    def extract(self, dataset: VideoDataset, progress: bool = True) -> ExtractStats:
        """Extract every video of a dataset that is not cached yet.

        Args:
            dataset: The videos (any `VideoDataset`).
            progress: Show progress bars (over videos, and over the frames of the current video).

        Returns:
            What was done (`ExtractStats`).
        """
        self._write_settings()
        names = dataset.names()
        stats = ExtractStats(videos=len(names))
        bar = tqdm(names, desc=f"{self.backend.name} {self.dataset_name}", unit="video", disable=not progress)
        for name in bar:
            if self.has(name):
                stats.cached += 1
                continue
            if self.path(name).exists():
                warnings.warn(f"cache file {self.path(name)} is unreadable: extracting the video again", stacklevel=2)
            self.extract_video(dataset.load(name), stats, progress)
            bar.set_postfix(frames=stats.frames, empty=stats.empty_object_frames)
        return stats

    def __repr__(self) -> str:
        return f"{type(self).__name__}({str(self.directory)!r}, backend={self.backend!r})"


def extract_splits(cfg: DictConfig, progress: bool = True) -> dict[str, ExtractStats]:
    """Extract the features of every split a config asks for (what ``python -m airobject_pyg.extract`` runs).

    Args:
        cfg: A config with ``features.backend`` and ``features.dim`` (a ``conf/features`` choice), ``data.name`` and
            ``data.splits.<split>`` (instantiable `VideoDataset` s), ``paths.cache_dir`` and ``splits`` (the splits
            to extract; those that ``data`` lacks are skipped).
        progress: Show progress bars.

    Returns:
        Split -> what its extraction did.

    Raises:
        ValueError: ``features.dim`` differs from the backend's descriptor dimension.
    """
    backend = instantiate(cfg.features.backend)
    if int(cfg.features.dim) != backend.dim:
        raise ValueError(
            f"features.dim is {cfg.features.dim} but {type(backend).__name__} gives {backend.dim}-D descriptors"
        )
    results = {}
    for split in cfg.splits:
        if split not in cfg.data.splits:
            log.info("data %s has no %s split: skipped", cfg.data.name, split)
            continue
        dataset = instantiate(cfg.data.splits[split])
        cache = FeatureCache.for_dataset(cfg.paths.cache_dir, backend, cfg.data.name, dataset)
        results[split] = cache.extract(dataset, progress=progress)
    return results

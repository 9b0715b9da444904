"""Keypoint extraction over whole datasets, cached per video, resumable, written atomically.

Layout: ``<cache_dir>/<backend name>-<hash of its settings>/<dataset>/<video>.npz`` plus
``<cache_dir>/<backend name>-<hash>/settings.json`` (the backend's name, dim and settings, for people); ``<dataset>``
is the data config's name plus a hash of the dataset's root (`FeatureCache.for_dataset`). Each video
file holds, for every frame and every object whose mask is non-empty there, the keypoints inside the mask (pixels),
their descriptors and the mask's box, as flat arrays plus offsets; with a crop embedder (`CropEmbedder`, whose
settings then join the hash) also each object's box-crop and masked-crop embeddings (``crop``, ``crop_masked``).

Staleness: each video file records the reader's ``fingerprint`` of what the video was read from (image and mask
files' sizes and modification times, or the video's entries in a JSON file, `airobject_pyg.data.video`); a file
whose fingerprint differs from the dataset's now is computed again, so edited masks or replaced frames are never
served from an old cache.

Resuming: videos with a valid, current file are skipped. Inside a video, the frames done so far are saved to
``<video>.partial.npz`` when the extraction is interrupted (any exception, Ctrl-C included) and every
``checkpoint_seconds``; the next run continues from there. A process killed outright loses at most the frames since
the last checkpoint. Every file is written to a temporary file in the same directory and moved into place with
``os.replace``, so a reader never sees a truncated file; an unreadable file is treated as missing (with a warning)
and computed again. Two processes extracting one dataset share the work: each video is extracted under a lock file
(``.<video>.lock``), a process skips videos another one holds and waits for them at the end.

Unreadable frames (missing, truncated or undecodable images) stop the extraction with the file's name; with
``bad_frames="skip"`` they are recorded as frames with no objects instead, each with a warning, and counted.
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
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
from filelock import FileLock, Timeout
from tqdm.auto import tqdm

from airobject_pyg.data.images import UnreadableImageError, read_image
from airobject_pyg.data.video import DatasetError, Frame, Video, VideoDataset, fingerprint
from airobject_pyg.features.base import KeypointBackend
from airobject_pyg.features.crops import CROP_KEYS, CropEmbedder
from airobject_pyg.graphs import mask_box, points_in_mask
from airobject_pyg.io import atomic_write

log = logging.getLogger(__name__)

FORMAT_VERSION = 2
_KEYS = (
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
BAD_FRAMES = ("error", "skip")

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
        embeddings: Object-level embeddings by name (`CROP_KEYS`: the unit box-crop and masked-crop embeddings,
            float32 ``[C]`` each), empty without a crop embedder.
    """

    keypoints: np.ndarray
    descriptors: np.ndarray
    box: Box
    embeddings: dict[str, np.ndarray] = field(default_factory=dict)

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
        source: The reader's fingerprint of the video when it was extracted ("" when the reader has none).
    """

    name: str
    frames: list[dict[int, ObjectPoints]]
    image_size: tuple[int, int]
    image_paths: tuple[str, ...] = ()
    source: str = ""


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
        stale: Of the videos not skipped, those whose file was there but computed from other data (re-extracted).
        outdated: Of the videos not skipped, those whose file was of an older cache format (re-extracted).
        bad_frames: Unreadable frames skipped (``bad_frames="skip"``), recorded as frames with no objects.
    """

    videos: int = 0
    cached: int = 0
    frames: int = 0
    object_frames: int = 0
    empty_object_frames: int = 0
    keypoints: int = 0
    stale: int = 0
    outdated: int = 0
    bad_frames: int = 0

    def add_frame(self, points: dict[int, ObjectPoints]) -> None:
        """Count one computed frame."""
        self.frames += 1
        self.object_frames += len(points)
        self.empty_object_frames += sum(len(p) == 0 for p in points.values())
        self.keypoints += sum(len(p) for p in points.values())


def settings_key(backend: KeypointBackend, crops: CropEmbedder | None = None) -> str:
    """``<backend name>-<first 12 hex digits of the SHA-1 of its settings as sorted JSON>`` (with a crop embedder,
    of ``{"backend": <its settings>, "crops": <the embedder's>}``)."""
    settings = backend.settings() if crops is None else {"backend": backend.settings(), "crops": crops.settings()}
    text = json.dumps(settings, sort_keys=True)
    return f"{backend.name}-{hashlib.sha1(text.encode()).hexdigest()[:12]}"


def dataset_key(name: str, dataset: VideoDataset) -> str:
    """A dataset's folder name in a cache: ``<name>-<first 8 hex digits of the SHA-1 of its resolved root>`` (of its
    parts' roots, one per line, for a `VideoUnion`); see `FeatureCache.for_dataset`."""
    parts = getattr(dataset, "parts", None) or [dataset]
    where = "\n".join(str(Path(p.root).resolve()) for p in parts)
    return f"{name}-{hashlib.sha1(where.encode()).hexdigest()[:8]}"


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


def _read_frame(frame: Frame, image_size: tuple[int, int], color: bool = False) -> np.ndarray:
    """A frame's grey (or BGR) image, checked against the video's size and the sizes of its masks."""
    image = read_image(frame.image_path, color=color)
    if image.shape[:2] != tuple(image_size):
        raise DatasetError(
            f"frame image {frame.image_path} is {image.shape[0]}x{image.shape[1]} (HxW) but its video is "
            f"{image_size[0]}x{image_size[1]}"
        )
    for obj, mask in frame.masks.items():
        if mask.shape != image.shape[:2]:
            raise DatasetError(
                f"mask of object {obj} for frame {frame.image_path} has shape {list(mask.shape)}, "
                f"but the image is {list(image.shape[:2])}"
            )
    return image


def embed_objects(
    crops: CropEmbedder, image: np.ndarray, points: dict[int, ObjectPoints], masks: dict[int, np.ndarray]
) -> dict[int, ObjectPoints]:
    """The objects of a frame with their crop embeddings added (`CropEmbedder`; ``image`` is BGR)."""
    objects = list(points)
    embedded = crops(image, [points[o].box for o in objects], [masks[o] for o in objects])
    return {o: replace(points[o], embeddings={k: embedded[k][i] for k in CROP_KEYS}) for i, o in enumerate(objects)}


def extract_frames(
    backend: KeypointBackend,
    frames: list[Frame],
    image_size: tuple[int, int],
    skipped: list[Path] | None = None,
    crops: CropEmbedder | None = None,
) -> list[dict[int, ObjectPoints]]:
    """Read frames' images, run the backend once on them (`KeypointBackend.detect_batch`: one forward pass for the
    backends that batch) and group each frame's keypoints by object mask.

    Images are decoded in grey for a grey backend and in colour for a `KeypointBackend.color` one (and in colour
    too, for the crops, when ``crops`` is given).

    Args:
        backend: The keypoint backend.
        frames: The frames (image paths and masks).
        image_size: The video's ``(H, W)``; every image and mask must have it.
        skipped: If given, an unreadable image (missing, truncated, undecodable) is not an error: its frame gets no
            objects, a warning names it and its path is appended here.
        crops: Also embed each object's box crop (`embed_objects`).

    Returns:
        Per frame, object id -> points, as `object_points` gives (with their embeddings when ``crops`` is given).

    Raises:
        DatasetError: An image cannot be read (unless ``skipped``), or it or a mask has another size (the message
            names the file).
    """
    images: list[np.ndarray | None] = []
    colours: list[np.ndarray | None] = []
    for frame in frames:
        try:
            images.append(_read_frame(frame, image_size, color=backend.color))
            colours.append(images[-1] if backend.color or crops is None else _read_frame(frame, image_size, True))
        except UnreadableImageError as error:
            if skipped is None:
                raise
            warnings.warn(f"{error}; the frame is skipped (bad_frames=skip)", stacklevel=2)
            skipped.append(Path(frame.image_path))
            images.append(None)
            colours.append(None)
    detections = iter(backend.detect_batch([image for image in images if image is not None]))
    result = []
    for frame, image, colour in zip(frames, images, colours):
        points = object_points(*next(detections), frame.masks) if image is not None else {}
        result.append(embed_objects(crops, colour, points, frame.masks) if crops is not None and points else points)
    return result


def extract_frame(backend: KeypointBackend, frame: Frame, image_size: tuple[int, int]) -> dict[int, ObjectPoints]:
    """`extract_frames` of one frame."""
    return extract_frames(backend, [frame], image_size)[0]


def _check_name(video_name: str) -> str:
    if not video_name or video_name in (".", "..") or "/" in video_name or os.sep in video_name:
        raise ValueError(f"video name must be a plain file name (no path separators), got {video_name!r}")
    return video_name


def _pack(
    name: str, frames: list[dict[int, ObjectPoints]], image_size, image_paths, dim: int, source: str, crop_dim: int
) -> dict[str, np.ndarray]:
    entries = [(t, obj, points) for t, objects in enumerate(frames) for obj, points in objects.items()]
    counts = np.array([len(p) for _, _, p in entries], dtype=np.int64)
    embeddings = {
        key: np.array([p.embeddings[key] for _, _, p in entries], dtype=np.float32).reshape(-1, crop_dim)
        for key in (CROP_KEYS if crop_dim else ())
    }
    return embeddings | {
        "version": np.array(FORMAT_VERSION),
        "name": np.array(name),
        "source": np.array(source),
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


def _unpack(path: Path, arrays: dict[str, np.ndarray], dim: int, crop_dim: int = 0) -> VideoFeatures:
    """Rebuild `VideoFeatures` from the arrays of a file, checking that they are consistent."""
    embedding_keys = CROP_KEYS if crop_dim else ()
    missing = [k for k in (*_KEYS, *embedding_keys) if k not in arrays]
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


def _version(path: Path) -> int | None:
    """The format version of a cache file, or None when it does not read."""
    try:
        with np.load(path, allow_pickle=False) as npz:
            return int(npz["version"])
    except (OSError, ValueError, EOFError, KeyError, zipfile.BadZipFile):
        return None


def _read(path: Path, dim: int, crop_dim: int = 0) -> VideoFeatures:
    """Read and check a cache file; a `CacheError` naming the file if it is unreadable or inconsistent."""
    try:
        with np.load(path, allow_pickle=False) as npz:
            arrays = {k: npz[k] for k in npz.files}
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as error:
        raise CacheError(f"cache file {path} is unreadable ({type(error).__name__}: {error})") from error
    return _unpack(path, arrays, dim, crop_dim)


class FeatureCache:
    """The extracted features of one dataset with one backend.

    Args:
        cache_dir: The cache root (``paths.cache_dir``).
        backend: The keypoint backend; its name and settings pick the subdirectory.
        dataset_name: The dataset's directory name (`for_dataset` makes it from the config name and the root);
            it may hold ``/`` to nest.
        checkpoint_seconds: Save the frames done so far of the video being extracted at least this often.
        bad_frames: ``"error"`` (default): an unreadable frame image stops the extraction, naming the file;
            ``"skip"``: it becomes a frame with no objects (a warning each, counted in `ExtractStats`).
        crops: Also store each object's crop embeddings (`CropEmbedder`; its settings join the directory's key).

    Attributes:
        directory: ``<cache_dir>/<settings_key(backend)>/<dataset_name>``, where the video files go.
    """

    def __init__(
        self,
        cache_dir: str | Path,
        backend: KeypointBackend,
        dataset_name: str,
        checkpoint_seconds: float = 60.0,
        bad_frames: str = "error",
        crops: CropEmbedder | None = None,
    ) -> None:
        if bad_frames not in BAD_FRAMES:
            raise ValueError(f"bad_frames must be one of {BAD_FRAMES}, got {bad_frames!r}")
        parts = Path(dataset_name).parts
        if not parts or any(p in (".", "..") for p in parts) or Path(dataset_name).is_absolute():
            raise ValueError(f"dataset_name must be a relative name like 'davis' or 'davis/val', got {dataset_name!r}")
        self.backend = backend
        self.crops = crops
        self.crop_dim = crops.dim if crops is not None else 0
        self.dataset_name = dataset_name
        self.backend_dir = Path(cache_dir) / settings_key(backend, crops)
        self.directory = self.backend_dir / dataset_name
        self.checkpoint_seconds = float(checkpoint_seconds)
        self.bad_frames = bad_frames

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
        return cls(cache_dir, backend, dataset_key(name, dataset), **kwargs)

    def path(self, video_name: str) -> Path:
        """The file of a video."""
        return self.directory / f"{_check_name(video_name)}.npz"

    def _partial_path(self, video_name: str) -> Path:
        return self.directory / f"{_check_name(video_name)}.partial.npz"

    def _lock_path(self, video_name: str) -> Path:
        return self.directory / f".{_check_name(video_name)}.lock"

    def has(self, video_name: str, source: str | None = None) -> bool:
        """Whether a video has a usable file: it exists, opens, has this format's arrays and, when ``source`` (the
        reader's fingerprint now) is given, was computed from that.

        This reads the archive's index and two small arrays, not the features (cheap for a large cache); `load`
        checks everything.
        """
        path = self.path(video_name)
        if not path.is_file():
            return False
        try:
            with np.load(path, allow_pickle=False) as npz:
                keys = set(_KEYS) | (set(CROP_KEYS) if self.crop_dim else set())
                if not keys <= set(npz.files) or int(npz["version"]) != FORMAT_VERSION:
                    return False
                return source is None or str(npz["source"]) == source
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
        return _read(path, self.backend.dim, self.crop_dim)

    def _write(self, path: Path, arrays: dict[str, np.ndarray]) -> None:
        atomic_write(path, lambda f: np.savez(f, **arrays))

    def _write_settings(self) -> None:
        record = {"backend": self.backend.name, "dim": self.backend.dim, "settings": self.backend.settings()}
        if self.crops is not None:
            record |= {"crop_dim": self.crop_dim, "crops": self.crops.settings()}
        path = self.backend_dir / "settings.json"
        if path.is_file():
            with contextlib.suppress(ValueError, OSError):
                if json.loads(path.read_text()) == record:
                    return
        text = json.dumps(record, indent=2, sort_keys=True) + "\n"
        atomic_write(path, lambda f: f.write(text.encode()))

    def _resume(self, video: Video, source: str) -> list[dict[int, ObjectPoints]]:
        """The frames already done of a video from its partial file (none when there is no usable one, or when it
        was computed from other data)."""
        path = self._partial_path(video.name)
        if not path.is_file():
            return []
        try:
            partial = _read(path, self.backend.dim, self.crop_dim)
        except CacheError as error:
            warnings.warn(f"ignoring partial extraction: {error}", stacklevel=3)
            return []
        paths = tuple(str(f.image_path) for f in video.frames[: len(partial.frames)])
        if (
            partial.image_size != (video.height, video.width)
            or partial.image_paths != paths
            or partial.source != source
        ):
            warnings.warn(f"ignoring partial extraction {path}: its frames are not those of the video", stacklevel=3)
            return []
        return partial.frames

    def _pack_video(self, video: Video, frames: list[dict[int, ObjectPoints]], source: str) -> dict[str, np.ndarray]:
        paths = [str(f.image_path) for f in video.frames[: len(frames)]]
        return _pack(video.name, frames, (video.height, video.width), paths, self.backend.dim, source, self.crop_dim)

    def extract_video(
        self, video: Video, stats: ExtractStats | None = None, progress: bool = False, source: str | None = None
    ) -> None:
        """Extract one video (continuing from its partial file if any) and write its cache file.

        Args:
            video: The video.
            stats: Counts to add the computed frames to.
            progress: Show a progress bar over the frames.
            source: The reader's fingerprint of the video, recorded in the file (see `has`).
        """
        _check_name(video.name)
        source = source or ""
        stats = stats if stats is not None else ExtractStats()
        skipped: list[Path] | None = [] if self.bad_frames == "skip" else None
        frames = self._resume(video, source)
        saved = len(frames)
        last_save = time.monotonic()
        bar = tqdm(
            total=len(video.frames), initial=saved, desc=video.name, unit="frame", leave=False, disable=not progress
        )
        try:
            todo, step = video.frames[saved:], max(1, int(self.backend.batch_size))
            for start in range(0, len(todo), step):
                batch = todo[start : start + step]
                for points in extract_frames(self.backend, batch, (video.height, video.width), skipped, self.crops):
                    frames.append(points)
                    stats.add_frame(points)
                    bar.update()
                if time.monotonic() - last_save >= self.checkpoint_seconds and len(frames) < len(video.frames):
                    self._write(self._partial_path(video.name), self._pack_video(video, frames, source))
                    saved, last_save = len(frames), time.monotonic()
        except BaseException:
            if len(frames) > saved:
                self._write(self._partial_path(video.name), self._pack_video(video, frames, source))
            raise
        finally:
            bar.close()
            stats.bad_frames += len(skipped or [])
        self._write(self.path(video.name), self._pack_video(video, frames, source))
        with contextlib.suppress(FileNotFoundError):
            self._partial_path(video.name).unlink()

    def extract(
        self, dataset: VideoDataset, progress: bool = True, shard: int = 0, num_shards: int = 1
    ) -> ExtractStats:
        """Extract every video of a dataset that is not cached (and current) yet.

        Args:
            dataset: The videos (any `VideoDataset`).
            progress: Show progress bars (over videos, and over the frames of the current video).
            shard: With ``num_shards``: extract only every ``num_shards``-th video from the ``shard``-th on, so
                that the jobs of a cluster array (or the processes of one run) fill one cache with disjoint work.
            num_shards: How many shares the videos are split into.

        Returns:
            What was done (`ExtractStats`).
        """
        if not 0 <= shard < num_shards:
            raise ValueError(f"shard must be in [0, num_shards={num_shards}), got {shard}")
        self._write_settings()
        names = dataset.names()[shard::num_shards]
        stats = ExtractStats(videos=len(names))
        bar = tqdm(
            total=len(names), desc=f"{self.backend.name} {self.dataset_name}", unit="video", disable=not progress
        )
        held_elsewhere = []
        for name in names:
            if not self._extract_locked(dataset, name, stats, progress, wait=False):
                held_elsewhere.append(name)
                continue
            bar.update()
            bar.set_postfix(frames=stats.frames, empty=stats.empty_object_frames)
        for name in held_elsewhere:  # another process is extracting these: wait for it, then use its file
            self._extract_locked(dataset, name, stats, progress, wait=True)
            bar.update()
        bar.close()
        if stats.stale:
            log.info("%s: %d videos were extracted again, their data changed since", self.directory, stats.stale)
        if stats.outdated:
            warnings.warn(
                f"{self.directory}: {stats.outdated} cache files were of an older format (not {FORMAT_VERSION}) and "
                "were extracted again",
                stacklevel=2,
            )
        return stats

    def _extract_locked(
        self, dataset: VideoDataset, name: str, stats: ExtractStats, progress: bool, wait: bool
    ) -> bool:
        """Extract one video unless it is cached and current, holding its lock; False when another process holds
        the lock and ``wait`` is false."""
        source = fingerprint(dataset, name)
        if self.has(name, source):
            stats.cached += 1
            return True
        self.directory.mkdir(parents=True, exist_ok=True)
        lock = FileLock(self._lock_path(name))
        try:
            lock.acquire(timeout=-1 if wait else 0)
        except Timeout:
            return False
        try:
            if self.has(name, source):  # the other process finished it meanwhile
                stats.cached += 1
                return True
            if self.has(name):
                stats.stale += 1
            elif self.path(name).exists():
                version = _version(self.path(name))
                if version is not None and version != FORMAT_VERSION:
                    stats.outdated += 1  # an upgrade: reported once, at the end of `extract`
                else:
                    warnings.warn(
                        f"cache file {self.path(name)} is unreadable: extracting the video again", stacklevel=3
                    )
            self.extract_video(dataset.load(name), stats, progress, source)
        finally:
            lock.release()
        return True

    def __repr__(self) -> str:
        return f"{type(self).__name__}({str(self.directory)!r}, backend={self.backend!r})"


def extract_share(shard: int | None = None, num_shards: int | None = None) -> tuple[int, int]:
    """This process's share of the videos: the given ``shard`` / ``num_shards``, else the ``RANK`` /
    ``WORLD_SIZE`` that ``torchrun`` sets, else all of them (0 of 1)."""
    if num_shards is None:
        num_shards = int(os.environ.get("WORLD_SIZE", 1))
    if shard is None:
        shard = int(os.environ.get("RANK", 0)) if num_shards > 1 else 0
    if not 0 <= shard < num_shards:
        raise ValueError(f"extract.shard must be in [0, num_shards={num_shards}), got {shard}")
    return shard, num_shards

"""Keypoint extraction over whole datasets, cached per video, resumable, written atomically, shared by processes.

Layout: ``<cache_dir>/<backend name>-<hash of its settings>/<dataset>/<video>.npz`` plus
``<cache_dir>/<backend name>-<hash>/settings.json`` (the backend's name, dim and settings, for people); ``<dataset>``
is the data config's name plus a hash of the dataset's root (`FeatureCache.for_dataset`). What a video file holds,
how it is checked and when it is stale (another format version, or another fingerprint of the video's files) is
`airobject_pyg.features.cache_format`; the per-frame work (images, backend, grouping by mask, crop embeddings) is
`airobject_pyg.features.extraction`.

Resuming: videos with a valid, current file are skipped. Inside a video, the frames done so far are saved to
``<video>.partial.npz`` when the extraction is interrupted (any exception, Ctrl-C included) and every
``checkpoint_seconds``; the next run continues from there. A process killed outright loses at most the frames since
the last checkpoint. Every file is written to a temporary file in the same directory and moved into place with
``os.replace``, so a reader never sees a truncated file; an unreadable file is treated as missing (with a warning)
and computed again. Two processes extracting one dataset share the work: each video is extracted under a lock file
(``.<video>.lock``), a process skips videos another one holds and waits for them at the end; the jobs of a cluster
array (or the processes of one run) can also take disjoint shares of the videos (`extract_share`).

Unreadable frames (missing, truncated or undecodable images) stop the extraction with the file's name; with
``bad_frames="skip"`` they are recorded as frames with no objects instead, each with a warning, and counted.
"""

from __future__ import annotations

import contextlib
import json
import logging
import os
import time
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from filelock import FileLock, Timeout
from tqdm.auto import tqdm

from airobject_pyg.data.video import FileStamp, Video, VideoDataset, fingerprint
from airobject_pyg.features.base import KeypointBackend
from airobject_pyg.features.cache_format import (
    FORMAT_VERSION,
    CacheError,
    VideoFeatures,
    check_video_name,
    dataset_key,
    file_version,
    is_current,
    pack,
    read_video_file,
    settings_key,
)
from airobject_pyg.features.crops import CropEmbedder
from airobject_pyg.features.extraction import extract_frames
from airobject_pyg.features.objects import ObjectPoints
from airobject_pyg.features.objects import object_points as object_points  # re-exported: the tracker imports it here
from airobject_pyg.io import atomic_write

log = logging.getLogger(__name__)

BAD_FRAMES = ("error", "skip")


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
        self.crop_keys: tuple[str, ...] = crops.keys if crops is not None else ()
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
        """The cache of a dataset, in its directory `dataset_key` (the config name and a hash of the dataset's root).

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
        return self.directory / f"{check_video_name(video_name)}.npz"

    def _partial_path(self, video_name: str) -> Path:
        return self.directory / f"{check_video_name(video_name)}.partial.npz"

    def _lock_path(self, video_name: str) -> Path:
        return self.directory / f".{check_video_name(video_name)}.lock"

    def has(self, video_name: str, source: str | None = None) -> bool:
        """Whether a video has a usable file: it exists, opens, has this format's arrays and, when ``source`` (the
        reader's fingerprint now) is given, was computed from that.

        Cheap for a large cache (`airobject_pyg.features.cache_format.is_current`); `load` checks everything.
        """
        return is_current(self.path(video_name), self.crop_keys, source)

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
        return read_video_file(path, self.backend.dim, self.crop_keys, self.crop_dim)

    def _write(self, path: Path, arrays: dict[str, np.ndarray]) -> None:
        atomic_write(path, lambda f: np.savez(f, **arrays))

    def _stamp_differs(self, video_name: str, source: str | None) -> bool:
        """Whether a current file was found current by its files' bytes, not by its stamp (new times, another path)."""
        if source is None:
            return False
        with np.load(self.path(video_name), allow_pickle=False) as npz:
            return str(npz["source"]) != source

    def _restamp(self, video_name: str, source: str) -> None:
        """Record the stamp of today's files in a file their bytes matched, so the next check reads only stamps."""
        path = self.path(video_name)
        with np.load(path, allow_pickle=False) as npz:
            arrays = {key: npz[key] for key in npz.files}
        self._write(path, arrays | {"source": np.array(str(source))})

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
            partial = read_video_file(path, self.backend.dim, self.crop_keys, self.crop_dim)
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

    def _pack_video(
        self, video: Video, frames: list[dict[int, ObjectPoints]], source: str, content: str = ""
    ) -> dict[str, np.ndarray]:
        paths = [str(f.image_path) for f in video.frames[: len(frames)]]
        size = (video.height, video.width)
        return pack(video.name, frames, size, paths, self.backend.dim, source, self.crop_keys, self.crop_dim, content)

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
        check_video_name(video.name)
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
        content = source.content() if isinstance(source, FileStamp) else ""  # the frames' files are in the page cache
        self._write(self.path(video.name), self._pack_video(video, frames, source, content))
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
        if self.has(name, source) and not self._stamp_differs(name, source):
            stats.cached += 1
            return True
        self.directory.mkdir(parents=True, exist_ok=True)
        lock = FileLock(self._lock_path(name))
        try:
            lock.acquire(timeout=-1 if wait else 0)
        except Timeout:
            return False
        try:
            if self.has(name, source):  # the other process finished it meanwhile, or the files only moved
                if self._stamp_differs(name, source):
                    self._restamp(name, source)
                stats.cached += 1
                return True
            if self.has(name):
                stats.stale += 1
            elif self.path(name).exists():
                version = file_version(self.path(name))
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

"""Generated pre-training data, written once in the DAVIS layout and read back with `DavisDataset`.

- `HomographyViews` (stage-1 pre-training, the paper's COCO step): every real image becomes a pseudo-video of
  ``views`` random views of it (`views.random_view`); its regions (instance masks, or textured grid cells where the
  source has none) are the objects, so two views of a region are a positive pair and every other region of the
  batch a negative.
- `FlowTracks` (stage-2 sequences from unlabelled video): clips of ``clip_len`` frames whose grid-cell regions are
  followed by optical flow (`flow.follow_regions`).

Layout: ``<root>/<kind>-<hash of the settings and sources>/{JPEGImages,Annotations}/<video>/<t>.{jpg,png}`` plus
``done.json`` (the settings, written last). The folder is written under a temporary name and moved into place
when complete, so an interrupted generation is never read; other settings get another folder. Annotations are
palette PNGs (value = region id), so the DAVIS reader and every DAVIS tool read them.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import logging
import os
import shutil
import tempfile
from collections.abc import Callable, Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from PIL import Image
from tqdm.auto import tqdm

from airobject_pyg.data.davis import DavisDataset
from airobject_pyg.data.pretrain.flow import FlowParams, follow_regions
from airobject_pyg.data.pretrain.proposals import grid_regions
from airobject_pyg.data.pretrain.sources import read_bgr
from airobject_pyg.data.pretrain.views import ViewParams, random_view
from airobject_pyg.data.video import DatasetError, Video, VideoDataset

log = logging.getLogger(__name__)

STAMP = "done.json"
GENERATOR_VERSION = 1
MAX_REGIONS = 254
"""Palette ids 1..254 (255 is DAVIS's "void")."""

_PALETTE = np.random.default_rng(0).integers(0, 256, (256, 3), dtype=np.uint8)
_PALETTE[0] = 0


def _settings_key(kind: str, settings: Mapping[str, Any]) -> str:
    text = json.dumps({"version": GENERATOR_VERSION, **settings}, sort_keys=True, separators=(",", ":"))
    return f"{kind}-{hashlib.sha256(text.encode()).hexdigest()[:12]}"


def write_frame(root: Path, video: str, t: int, image: np.ndarray, masks: Mapping[int, np.ndarray]) -> None:
    """One frame's JPEG and palette PNG (id = region id; a later region wins where masks overlap)."""
    labels = np.zeros(image.shape[:2], np.uint8)
    for obj in sorted(masks):
        if not 1 <= obj <= MAX_REGIONS:
            raise ValueError(f"region ids must be in [1, {MAX_REGIONS}], got {obj}")
        labels[masks[obj]] = obj
    for sub in ("JPEGImages", "Annotations"):
        (root / sub / video).mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(root / "JPEGImages" / video / f"{t:05d}.jpg"), image, [cv2.IMWRITE_JPEG_QUALITY, 92]):
        raise OSError(f"cannot write frame {t} of {video} under {root}")
    png = Image.fromarray(labels, mode="P")
    png.putpalette(_PALETTE.flatten().tolist())
    png.save(root / "Annotations" / video / f"{t:05d}.png")


def _generate_once(directory: Path, settings: dict, fill: Callable[[Path], dict]) -> None:
    """Run ``fill(tmp_dir) -> counts`` into a temporary folder and move it to ``directory`` with its stamp."""
    if (directory / STAMP).is_file():
        return
    if directory.exists():
        raise FileExistsError(f"{directory} exists but has no {STAMP}: not a finished generated dataset; delete it")
    directory.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{directory.name}.", suffix=".tmp", dir=directory.parent))
    try:
        counts = fill(tmp)
        written = tmp / "JPEGImages"
        if not written.is_dir() or not any(written.iterdir()):
            raise DatasetError(f"generating {directory.name}: no source image gave a region ({counts})")
        stamp = json.dumps({"settings": settings, "counts": counts}, indent=2, sort_keys=True) + "\n"
        (tmp / STAMP).write_text(stamp)
        try:
            os.replace(tmp, directory)
        except OSError:
            if not (directory / STAMP).is_file():  # another process finished the same settings first: keep it
                raise
    finally:
        if tmp.exists():
            shutil.rmtree(tmp)


class _Generated:
    """A generated DAVIS-layout dataset: `VideoDataset` over ``directory`` once it is written."""

    directory: Path
    _reader: DavisDataset

    def _open(self, kind: str, root: str | os.PathLike, settings: dict, fill: Callable[[Path], dict]) -> None:
        self.settings = settings
        self.directory = Path(root) / _settings_key(kind, settings)
        _generate_once(self.directory, settings, fill)
        self._reader = DavisDataset(self.directory)
        self.root = self.directory

    def names(self) -> list[str]:
        return self._reader.names()

    def __len__(self) -> int:
        return len(self._reader)

    def load(self, name: str) -> Video:
        return self._reader.load(name)

    def fingerprint(self, name: str) -> str:
        return self._reader.fingerprint(name)

    def counts(self) -> dict:
        """What the generation made and skipped (from ``done.json``)."""
        return json.loads((self.directory / STAMP).read_text())["counts"]


def _fit(image: np.ndarray, masks: dict[int, np.ndarray] | None, max_side: int | None):
    """Downscale an image (area) and its masks (nearest) so that its longer side is at most ``max_side``."""
    height, width = image.shape[:2]
    scale = 1.0 if max_side is None else min(1.0, max_side / max(height, width))
    if scale == 1.0:
        return image, masks
    size = (max(1, round(width * scale)), max(1, round(height * scale)))
    image = cv2.resize(image, size, interpolation=cv2.INTER_AREA)
    if masks is not None:
        masks = {
            o: cv2.resize(m.astype(np.uint8), size, interpolation=cv2.INTER_NEAREST).astype(bool)
            for o, m in masks.items()
        }
    return image, masks


class HomographyViews(_Generated):
    """Pseudo-videos of random views of real images (stage-1 pre-training, a `VideoDataset`).

    Args:
        root: Cache folder; the data lives in ``<root>/views-<hash>``.
        sources: Image sources (`CocoImages`, `ImageFolder`, `VideoFrames`), in order; names must be unique over
            them.
        views: Views per image (frames per pseudo-video); 2 is a pair.
        seed: Base seed; image ``i`` draws from its own stream ``(seed, i)``.
        max_regions: At most this many regions per image (the largest masks, or a random subset of the cells).
        min_region_pixels: Regions smaller than this in the source image are dropped.
        max_side: Images are first downscaled to this longer side (None: as they are).
        grid: ``(rows, cols)`` of the region proposals for unlabelled images.
        min_corners: Corners a proposed cell needs.
        view: `ViewParams` fields.
        limit: Use at most this many source images (None: all), for quick runs.
    """

    def __init__(
        self,
        root: str | os.PathLike,
        sources: Sequence[Any],
        views: int = 2,
        seed: int = 0,
        max_regions: int = 8,
        min_region_pixels: int = 1024,
        max_side: int | None = 640,
        grid: Sequence[int] = (3, 4),
        min_corners: int = 12,
        view: Mapping[str, Any] | None = None,
        limit: int | None = None,
    ) -> None:
        if views < 2:
            raise ValueError(f"views must be >= 2 (a view needs another view of it to be a positive), got {views}")
        if not 1 <= max_regions <= MAX_REGIONS:
            raise ValueError(f"max_regions must be in [1, {MAX_REGIONS}], got {max_regions}")
        sources = list(sources)
        if not sources:
            raise ValueError("HomographyViews needs at least one source")
        self.view_params = ViewParams(
            **{k: tuple(v) if isinstance(v, list) else v for k, v in dict(view or {}).items()}
        )
        self.views, self.seed, self.max_regions = int(views), int(seed), int(max_regions)
        self.min_region_pixels, self.max_side, self.limit = int(min_region_pixels), max_side, limit
        self.grid, self.min_corners = (int(grid[0]), int(grid[1])), int(min_corners)
        self.sources = sources
        settings = {
            "sources": [s.identity() for s in sources],
            "views": self.views,
            "seed": self.seed,
            "max_regions": self.max_regions,
            "min_region_pixels": self.min_region_pixels,
            "max_side": self.max_side,
            "grid": list(self.grid),
            "min_corners": self.min_corners,
            "view": {
                k: list(v) if isinstance(v, tuple) else v for k, v in dataclasses.asdict(self.view_params).items()
            },
            "limit": self.limit,
        }
        self._open("views", root, settings, self._fill)

    def regions(self, rng: np.random.Generator, image: np.ndarray, masks) -> dict[int, np.ndarray]:
        """The image's regions: its masks (the largest ``max_regions`` above the size floor) or proposals."""
        if masks:
            kept = sorted(
                ((int(m.sum()), o) for o, m in masks.items() if m.sum() >= self.min_region_pixels), reverse=True
            )
            chosen = sorted(o for _, o in kept[: self.max_regions])
            return {i + 1: masks[o] for i, o in enumerate(chosen)}
        grey = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
        rows, cols = self.grid
        return grid_regions(grey, rng, rows, cols, self.min_corners, self.max_regions)

    def _images(self) -> Iterable:
        seen: set[str] = set()
        count = 0
        for source in self.sources:
            for item in source.images_list():
                if self.limit is not None and count >= self.limit:
                    return
                if item.name in seen:
                    raise DatasetError(f"two source images are named {item.name!r}: names must be unique")
                seen.add(item.name)
                count += 1
                yield item

    def _fill(self, tmp: Path) -> dict:
        counts = {"images": 0, "skipped_without_regions": 0, "regions": 0}
        items = list(self._images())
        for index, item in enumerate(tqdm(items, desc="pre-training views", unit="image", disable=None)):
            rng = np.random.default_rng([self.seed, index])
            image, masks = _fit(*item.load(), self.max_side)
            regions = self.regions(rng, image, masks)
            if not regions:
                counts["skipped_without_regions"] += 1
                continue
            counts["images"] += 1
            counts["regions"] += len(regions)
            for t in range(self.views):
                view, view_masks, _ = random_view(rng, image, regions, self.view_params)
                write_frame(tmp, item.name, t, view, view_masks)
        return counts


class FlowTracks(_Generated):
    """Clips of unlabelled video whose grid-cell regions are followed by optical flow (a `VideoDataset`).

    Args:
        root: Cache folder; the data lives in ``<root>/flow-<hash>``.
        videos: Any `VideoDataset` (only its frames are read; its masks are ignored).
        clip_len: Frames per clip.
        step: Frames skipped between consecutive clip frames, plus one (1: consecutive frames).
        max_clips: Clips per video at most (evenly spread), None for all.
        seed: Base seed of the proposals.
        grid: ``(rows, cols)`` of the proposals in each clip's first frame.
        min_corners: Corners a proposed cell needs.
        max_regions: Regions per clip at most.
        max_side: Frames are downscaled to this longer side first.
        flow: `FlowParams` fields.
    """

    def __init__(
        self,
        root: str | os.PathLike,
        videos: VideoDataset,
        clip_len: int = 8,
        step: int = 1,
        max_clips: int | None = 4,
        seed: int = 0,
        grid: Sequence[int] = (3, 4),
        min_corners: int = 12,
        max_regions: int = 8,
        max_side: int | None = 480,
        flow: Mapping[str, Any] | None = None,
    ) -> None:
        if clip_len < 2 or step < 1:
            raise ValueError(f"clip_len must be >= 2 and step >= 1, got {clip_len} and {step}")
        self.videos = videos
        self.clip_len, self.step, self.max_clips, self.seed = int(clip_len), int(step), max_clips, int(seed)
        self.grid, self.min_corners, self.max_regions, self.max_side = (
            (int(grid[0]), int(grid[1])),
            int(min_corners),
            int(max_regions),
            max_side,
        )
        self.flow_params = FlowParams(**dict(flow or {}))
        settings = {
            "videos": {"root": str(Path(videos.root).resolve()), "names": list(videos.names())},
            "clip_len": self.clip_len,
            "step": self.step,
            "max_clips": self.max_clips,
            "seed": self.seed,
            "grid": list(self.grid),
            "min_corners": self.min_corners,
            "max_regions": self.max_regions,
            "max_side": self.max_side,
            "flow": dataclasses.asdict(self.flow_params),
        }
        self._open("flow", root, settings, self._fill)

    def clip_starts(self, num_frames: int) -> list[int]:
        span = (self.clip_len - 1) * self.step + 1
        starts = list(range(0, num_frames - span + 1, span))
        if self.max_clips is not None and len(starts) > self.max_clips:
            starts = [starts[i] for i in np.linspace(0, len(starts) - 1, self.max_clips).round().astype(int)]
        return starts

    def _fill(self, tmp: Path) -> dict:
        counts = {"clips": 0, "skipped_without_regions": 0, "regions": 0}
        for v, name in enumerate(tqdm(self.videos.names(), desc="flow tracks", unit="video", disable=None)):
            video = self.videos.load(name)
            for c, start in enumerate(self.clip_starts(len(video.frames))):
                rng = np.random.default_rng([self.seed, v, c])
                frames = [
                    _fit(read_bgr(video.frames[start + i * self.step].image_path), None, self.max_side)[0]
                    for i in range(self.clip_len)
                ]
                greys = [cv2.cvtColor(f, cv2.COLOR_BGR2GRAY) for f in frames]
                rows, cols = self.grid
                regions = grid_regions(greys[0], rng, rows, cols, self.min_corners, self.max_regions)
                if not regions:
                    counts["skipped_without_regions"] += 1
                    continue
                tracks = follow_regions(greys, regions, self.flow_params)
                clip = f"{name}_clip{c:02d}"
                for t, (frame, masks) in enumerate(zip(frames, tracks)):
                    write_frame(tmp, clip, t, frame, masks)
                counts["clips"] += 1
                counts["regions"] += len(regions)
        return counts

"""Writing synthetic videos in the YouTube-VIS layout, caching them by settings, and reading them back.

Layout of one generated dataset (``generate_synthetic(root, ...)``)::

    <root>/done.json                               the settings it was made with (written last)
    <root>/<split>/instances.json                  YouTube-VIS annotations, compressed-RLE masks
    <root>/<split>/JPEGImages/<video>/00000.jpg    frames

`SyntheticDataset` keeps each setting's data in its own folder ``<root>/<key>`` (``key`` hashes the settings and the
generator version), generating it on first use.

Besides the YouTube-VIS fields, each annotation has ``texture_family``: the id of the object whose texture it shares
(its own id unless it is the altered copy of a near-duplicate pair). Readers ignore it; it documents the aliasing.
Categories are the outline families (polygon, ellipse, star).
"""

from __future__ import annotations

import json
import logging
import multiprocessing
import os
import shutil
import tempfile
from collections.abc import Mapping
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np
from pycocotools import mask as mask_util
from tqdm import tqdm

from airobject_pyg.data.splits import Selection
from airobject_pyg.data.synthetic.appearance import SHAPE_KINDS
from airobject_pyg.data.synthetic.params import SyntheticParams
from airobject_pyg.data.synthetic.scene import render_frame, sample_scene
from airobject_pyg.data.video import DatasetError, Video
from airobject_pyg.data.ytvis import YTVISDataset

log = logging.getLogger(__name__)

STAMP = "done.json"
"""Completion stamp of a generated dataset: holds its settings, written last."""


def encode_mask(mask: np.ndarray) -> dict[str, Any]:
    """A boolean mask as a YouTube-VIS compressed RLE with string counts.

    Args:
        mask: Boolean mask.

    Returns:
        ``{"size": [H, W], "counts": str}``.

    Shapes:
        - mask: ``[H, W]``
    """
    rle = mask_util.encode(np.asfortranarray(mask.astype(np.uint8)))
    return {"size": [int(s) for s in rle["size"]], "counts": rle["counts"].decode("ascii")}


def _render_video(params: SyntheticParams, split: str, index: int, image_dir: str) -> tuple[dict, list[dict]]:
    """Renders one video, writes its frames and returns its YouTube-VIS video record and annotations."""
    scene = sample_scene(params, split, index)
    folder = Path(image_dir) / scene.name
    folder.mkdir(parents=True)
    width, height = params.size
    tracks: dict[int, list[dict | None]] = {obj.object_id: [] for obj in scene.objects}
    file_names = []
    for frame in range(scene.frames):
        rendered = render_frame(scene, frame, params.min_visible)
        file_name = f"{frame:05d}.jpg"
        (folder / file_name).write_bytes(rendered.jpeg)
        file_names.append(f"{scene.name}/{file_name}")
        for object_id, track in tracks.items():
            mask = rendered.masks.get(object_id)
            track.append(None if mask is None else encode_mask(mask))
    video_id = index + 1
    video = {"id": video_id, "width": width, "height": height, "length": scene.frames, "file_names": file_names}
    annotations = []
    for obj in sorted(scene.objects, key=lambda o: o.object_id):
        segmentations = tracks[obj.object_id]
        if all(s is None for s in segmentations):
            continue
        rles = [None if s is None else {**s, "counts": s["counts"].encode("ascii")} for s in segmentations]
        annotations.append(
            {
                "id": obj.object_id,
                "video_id": video_id,
                "category_id": SHAPE_KINDS.index(obj.kind) + 1,
                "iscrowd": 0,
                "height": height,
                "width": width,
                "segmentations": segmentations,
                "areas": [None if r is None else int(mask_util.area(r)) for r in rles],
                "bboxes": [None if r is None else [float(v) for v in mask_util.toBbox(r)] for r in rles],
                "texture_family": obj.family,
            }
        )
    return video, annotations


def _render_task(task: tuple[SyntheticParams, str, int, str]) -> tuple[dict, list[dict]]:
    return _render_video(*task)


def _read_stamp(directory: Path) -> dict[str, Any] | None:
    path = directory / STAMP
    try:
        return json.loads(path.read_text())
    except FileNotFoundError:
        return None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise DatasetError(f"synthetic dataset stamp {path}: unreadable ({err}); delete {directory}") from err


def _check_existing(directory: Path, params: SyntheticParams) -> bool:
    """True if ``directory`` holds data of exactly these settings; False if it does not exist; raises otherwise."""
    if not directory.exists():
        return False
    stamp = _read_stamp(directory)
    wanted = params.to_dict()
    if stamp is None:
        raise FileExistsError(f"{directory} exists but has no {STAMP}: it is not a finished synthetic dataset")
    found = stamp.get("params")
    if found != wanted:
        found = found if isinstance(found, dict) else {}
        differ = sorted(k for k in set(found) | set(wanted) if found.get(k) != wanted.get(k))
        raise FileExistsError(
            f"{directory} holds synthetic data made with other settings (differing: {differ}); "
            "use another directory or delete it"
        )
    return True


def _generate(directory: Path, params: SyntheticParams, workers: int) -> None:
    if _check_existing(directory, params):
        return
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f"synthetic generator: workers must be an integer >= 1, got {workers!r}")
    directory.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{directory.name}.", suffix=".tmp", dir=directory.parent))
    try:
        tasks = []
        for split, count in sorted(params.num_videos.items()):
            (tmp / split / "JPEGImages").mkdir(parents=True)
            tasks += [(params, split, index, str(tmp / split / "JPEGImages")) for index in range(count)]
        log.info("generating %d synthetic videos into %s", len(tasks), directory)
        progress = tqdm(total=len(tasks), desc="synthetic videos", unit="video", disable=None)
        if workers > 1 and len(tasks) > 1:
            context = multiprocessing.get_context("spawn")
            with ProcessPoolExecutor(max_workers=min(workers, len(tasks)), mp_context=context) as pool:
                results = []
                for result in pool.map(_render_task, tasks):
                    results.append(result)
                    progress.update()
        else:
            results = []
            for task in tasks:
                results.append(_render_task(task))
                progress.update()
        progress.close()
        for split in sorted(params.num_videos):
            records = [r for t, r in zip(tasks, results) if t[1] == split]
            instances = {
                "info": {"description": f"airobject_pyg synthetic videos, split {split}", "settings": params.to_dict()},
                "categories": [
                    {"id": i + 1, "name": kind, "supercategory": "shape"} for i, kind in enumerate(SHAPE_KINDS)
                ],
                "videos": [video for video, _ in records],
                "annotations": [a for _, annotations in records for a in annotations],
            }
            (tmp / split / "instances.json").write_text(json.dumps(instances, separators=(",", ":")))
        (tmp / STAMP).write_text(json.dumps({"params": params.to_dict()}, indent=2, sort_keys=True) + "\n")
        try:
            os.replace(tmp, directory)
        except OSError:
            # Another process finished the same settings first: keep its copy if it is complete and equal.
            if not _check_existing(directory, params):
                raise
    finally:
        if tmp.exists():
            shutil.rmtree(tmp)


def generate_synthetic(
    root: str | os.PathLike,
    num_videos: Mapping[str, int],
    frames: int,
    objects: int,
    size: tuple[int, int],
    seed: int,
    *,
    workers: int = 1,
    **settings: Any,
) -> None:
    """Generates a synthetic dataset into ``root`` (see the module docstring for the layout).

    The data is written to a temporary folder beside ``root`` and moved into place when complete, with a
    ``done.json`` stamp of its settings. If ``root`` already holds data of the same settings nothing is done; data
    of other settings is never overwritten. Output is a function of the settings only: the same settings give
    byte-identical JSON and images, whatever ``workers`` is, and video ``i`` of a split does not depend on how many
    videos are made.

    Args:
        root: The dataset folder to create.
        num_videos: Split name -> number of videos.
        frames: Frames per video.
        objects: Objects per video.
        size: Frame ``(width, height)``.
        seed: Base seed.
        workers: Processes rendering videos in parallel.
        **settings: Further `SyntheticParams` fields.

    Raises:
        ValueError: A setting is unknown or out of range.
        FileExistsError: ``root`` exists and holds something else than data of these settings.
    """
    params = SyntheticParams.from_mapping(
        {"num_videos": num_videos, "frames": frames, "objects": objects, "size": size, "seed": seed}, **settings
    )
    _generate(Path(root), params, workers)


def ensure_synthetic(root: str | os.PathLike, params: SyntheticParams, workers: int = 1) -> Path:
    """The folder of ``params``' data under ``root`` (``<root>/<params.key()>``), generated if not there yet.

    Args:
        root: The cache folder holding one subfolder per setting.
        params: Generator settings.
        workers: Processes rendering videos in parallel when generating.

    Returns:
        The dataset folder.
    """
    directory = Path(root) / params.key()
    _generate(directory, params, workers)
    return directory


class SyntheticDataset:
    """One split of the built-in synthetic videos, generated on first use (a `VideoDataset`).

    Args:
        root: Cache folder; the data of these settings lives in ``<root>/<key>`` (see `ensure_synthetic`).
        split: Split name, one of ``num_videos``' keys.
        params: Generator settings by name (a dict or an OmegaConf ``DictConfig``); missing ones take defaults.
        videos: Which videos to serve (as for `YTVISDataset`): ``None`` for all.
        workers: Processes rendering videos in parallel when generating.
        **settings: Generator settings that override those in ``params``.

    Raises:
        ValueError: A setting is unknown or out of range, or the split is not generated.
    """

    def __init__(
        self,
        root: str | os.PathLike,
        split: str,
        params: Mapping[str, Any] | None = None,
        videos: Selection = None,
        workers: int = 1,
        **settings: Any,
    ) -> None:
        self.params = SyntheticParams.from_mapping(params, **settings)
        if split not in self.params.num_videos:
            raise ValueError(
                f"SyntheticDataset: split {split!r} is not generated; num_videos has {sorted(self.params.num_videos)}"
            )
        self.split = split
        self.directory = ensure_synthetic(root, self.params, workers)
        self._reader = YTVISDataset(
            self.directory / split / "instances.json", self.directory / split / "JPEGImages", videos=videos
        )
        self.root = self._reader.root

    def names(self) -> list[str]:
        """The selected video names, sorted."""
        return self._reader.names()

    def __len__(self) -> int:
        return len(self._reader)

    def load(self, name: str) -> Video:
        """Reads one video and decodes its masks (see `YTVISDataset.load`)."""
        return self._reader.load(name)

    def fingerprint(self, name: str) -> str:
        """See `YTVISDataset.fingerprint`."""
        return self._reader.fingerprint(name)

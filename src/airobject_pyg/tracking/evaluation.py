"""Tracking evaluation on real video with TrackEval (HOTA, AssA, DetA, IDF1): ground-truth masks in, ids removed.

The tracker gets each frame's ground-truth instance masks in a shuffled order with their ids dropped; the true
ids are the ground truth. So detection is perfect by construction and the numbers measure association: whether a
mask gets the identity its object had before. Two protocols:
- *continuous*: each video as it is;
- *revisit*: each video cut into ``2 * segments - 1`` consecutive parts of which every other one is kept (so a
  gap of unseen frames separates two kept parts), played kept part 1 of every video, then part 2 of every video,
  and so on (frames of a part in order): objects leave for the other videos' parts and come back after the gap,
  where their last mask no longer overlaps them, so they must be re-identified from memory.

TrackEval is installed without its dependencies (``pip install --no-deps trackeval``): it asks for the GUI build
of OpenCV, which would replace this package's headless ``cv2``; what it needs besides is ours already.
"""

from __future__ import annotations

import random
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from airobject_pyg.data.davis import DavisDataset
from airobject_pyg.data.images import read_image
from airobject_pyg.data.video import DatasetError
from airobject_pyg.tracking.tracker import Tracker, mask_iou

PROTOCOLS = ("continuous", "revisit")


@dataclass
class GroundTruthFrame:
    """One frame to track: its image file and its objects (true id, mask), the id unique over the whole run."""

    image: Path
    objects: list[tuple[int, np.ndarray]]


def davis_frames(dataset: DavisDataset, names: Sequence[str] | None = None) -> dict[str, list[GroundTruthFrame]]:
    """Per video, its frames with ground-truth objects; ids are made unique across videos (``video * 1000 + id``).

    Raises:
        DatasetError: A video has no object in any frame (nothing to score; its annotations are missing or empty).
    """
    out = {}
    for v, name in enumerate(names or dataset.names()):
        video = dataset.load(name)
        if not video.object_ids:
            raise DatasetError(
                f"DAVIS video {name!r} of {dataset.root}: no object in any of its {len(video.frames)} frames' "
                f"annotations ({dataset.annotation_dir / name}); a video to score needs its ground truth"
            )
        out[name] = [
            GroundTruthFrame(f.image_path, [(v * 1000 + obj, m) for obj, m in sorted(f.masks.items())])
            for f in video.frames
        ]
    return out


def protocol_sequences(videos: dict[str, list[GroundTruthFrame]], protocol: str, segments: int = 3) -> list:
    """The frame sequences a protocol runs: one per video (continuous) or one interleaving them all (revisit)."""
    if protocol == "continuous":
        return list(videos.values())
    if protocol != "revisit":
        raise ValueError(f"protocol must be one of {PROTOCOLS}, got {protocol!r}")
    if segments < 1:
        raise ValueError(f"segments must be >= 1, got {segments}")
    kept = [np.array_split(np.arange(len(frames)), 2 * segments - 1)[::2] for frames in videos.values()]
    sequence = []
    for k in range(segments):
        for frames, parts in zip(videos.values(), kept):
            sequence.extend(frames[i] for i in parts[k])
    return [sequence]


def hidden_ids(sequence: list[GroundTruthFrame], seed: int = 0) -> list[tuple[list[int], list[np.ndarray]]]:
    """Per frame, the true ids and masks in a random order: the tracker sees the masks in that order, without ids."""
    rng = random.Random(seed)
    out = []
    for frame in sequence:
        objects = list(frame.objects)
        rng.shuffle(objects)
        out.append(([i for i, _ in objects], [m for _, m in objects]))
    return out


def trackeval_scores(gt_ids, gt_masks, tracker_ids, tracker_masks) -> dict[str, float]:
    """HOTA, AssA, DetA (means over TrackEval's localisation thresholds) and IDF1 of one sequence, in %.

    Args:
        gt_ids, tracker_ids: Per frame, the ids (any hashable; 0 in ``tracker_ids`` means untracked, left out).
        gt_masks, tracker_masks: Per frame, the masks in the same order.
    """
    try:
        from trackeval.metrics import HOTA, Identity
    except ImportError as error:
        raise ImportError(
            "tracking evaluation needs TrackEval: pip install --no-deps trackeval==1.3.0 (see README, Tracking)"
        ) from error
    gt_index: dict = {}
    tr_index: dict = {}
    data = {"gt_ids": [], "tracker_ids": [], "similarity_scores": [], "num_timesteps": len(gt_ids)}
    for g_ids, g_masks, t_ids, t_masks in zip(gt_ids, gt_masks, tracker_ids, tracker_masks):
        kept = [k for k, i in enumerate(t_ids) if i]
        data["gt_ids"].append(np.array([gt_index.setdefault(i, len(gt_index)) for i in g_ids], dtype=int))
        data["tracker_ids"].append(np.array([tr_index.setdefault(t_ids[k], len(tr_index)) for k in kept], dtype=int))
        data["similarity_scores"].append(mask_iou(list(g_masks), [t_masks[k] for k in kept]))
    data |= {
        "num_gt_ids": len(gt_index),
        "num_tracker_ids": len(tr_index),
        "num_gt_dets": sum(len(x) for x in data["gt_ids"]),
        "num_tracker_dets": sum(len(x) for x in data["tracker_ids"]),
    }
    hota = HOTA({"PRINT_CONFIG": False}).eval_sequence(data)
    identity = Identity({"PRINT_CONFIG": False}).eval_sequence(data)
    return {
        "HOTA": 100 * float(np.mean(hota["HOTA"])),
        "AssA": 100 * float(np.mean(hota["AssA"])),
        "DetA": 100 * float(np.mean(hota["DetA"])),
        "IDF1": 100 * float(identity["IDF1"]),
        "identities": len(tr_index),
        "objects": len(gt_index),
    }


class ObservationCache:
    """Each frame's observations (keypoints, graphs, frame-model outputs), computed once and shared by every
    tracker run over the same frames: they do not depend on the tracker's state or settings."""

    def __init__(self, tracker: Tracker) -> None:
        self.tracker = tracker
        self._cache: dict[tuple[str, int], list] = {}

    def get(self, frame: GroundTruthFrame, order: list[int], masks: list[np.ndarray]) -> list:
        key = (str(frame.image), len(masks))
        if key not in self._cache:
            by_id = dict(zip(order, masks))
            ids = [i for i, _ in frame.objects]
            observed = self.tracker.observe(read_image(frame.image), [by_id[i] for i in ids])
            self._cache[key] = dict(zip(ids, observed))
        return [self._cache[key][i] for i in order]


def evaluate_tracker(
    make: Callable[[], Tracker], sequences: list[list[GroundTruthFrame]], cache: ObservationCache | None, seed: int = 0
) -> dict[str, float]:
    """Run a fresh tracker (``make()``) over each sequence and score it; the sequences' scores are averaged, weighted
    by their ground-truth detections."""
    rows = []
    for sequence in sequences:
        tracker = make()
        frames = hidden_ids(sequence, seed)
        predicted = []
        for frame, (ids, masks) in zip(sequence, frames):
            observations = cache.get(frame, ids, masks) if cache is not None else [None] * len(masks)
            predicted.append(tracker.assign(masks, observations))
        rows.append(trackeval_scores([f[0] for f in frames], [f[1] for f in frames], predicted, [f[1] for f in frames]))
    weights = np.array([sum(len(f.objects) for f in s) for s in sequences], dtype=float)
    summary = {k: float(np.average([r[k] for r in rows], weights=weights)) for k in ("HOTA", "AssA", "DetA", "IDF1")}
    summary["identities"] = int(sum(r["identities"] for r in rows))
    summary["objects"] = int(sum(r["objects"] for r in rows))
    return summary

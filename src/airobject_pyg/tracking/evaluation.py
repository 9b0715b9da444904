"""Tracking evaluation on real video with TrackEval (HOTA, AssA, DetA, IDF1): ground-truth masks in, ids removed.

The tracker gets each frame's ground-truth instance masks in a shuffled order with their ids dropped; the true
ids are the ground truth. So detection is perfect by construction and the numbers measure association: whether a
mask gets the identity its object had before. Two protocols:
- *continuous*: each video as it is;
- *revisit*: each video cut into ``2 * segments - 1`` consecutive parts of which every other one is kept (so a
  gap of unseen frames separates two kept parts), played kept part 1 of every video, then part 2 of every video,
  and so on (frames of a part in order): objects leave for the other videos' parts (or, in a set of one video, for
  the gap) and come back where their last mask no longer overlaps them, so they must be re-identified.

Scores are TrackEval's own: each sequence through ``HOTA().eval_sequence`` and ``Identity().eval_sequence`` on the
data its MOTS preprocessing gives (a tracker mask matched to no ground truth and more than half inside an ignore
region is left out; ids relabelled contiguous), sequences combined by their ``combine_sequences`` (from the summed
counts, as TrackEval reports a benchmark), never by averaging per-sequence scores.

Observations (keypoints, graphs, frame-model outputs, crop embeddings) come from the feature cache
(`airobject_pyg.features.cache.FeatureCache`: extracted once, on disk, with the graphs the training tracks hold) and
are computed once per run for every tracker and setting (`ObservationCache`); the ground truth is kept as box crops
(`BoxMask`) with each frame's IoU matrix computed once, so one more setting costs the association and the scoring.

TrackEval is installed without its dependencies (``pip install --no-deps trackeval``): it asks for the GUI build
of OpenCV, which would replace this package's headless ``cv2``; what it needs besides is ours already.
"""

from __future__ import annotations

import functools
import random
from collections.abc import Callable, Hashable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.optimize import linear_sum_assignment

from airobject_pyg.data.video import DatasetError, VideoDataset
from airobject_pyg.features.cache import FeatureCache
from airobject_pyg.graphs import ObjectGraphBuilder
from airobject_pyg.tracking.regions import BoxMask, intersection, mask_iou
from airobject_pyg.tracking.streaming import FrameObservation, StreamingDescriber
from airobject_pyg.tracking.tracker import observe_points

PROTOCOLS = ("continuous", "revisit")
SUMMARY = ("HOTA", "AssA", "DetA", "IDF1")


def _trackeval():
    try:
        from trackeval.metrics import HOTA, Identity
    except ImportError as error:
        raise ImportError(
            "tracking evaluation needs TrackEval: pip install --no-deps trackeval==1.3.0 (see README, Tracking)"
        ) from error
    return HOTA({"PRINT_CONFIG": False}), Identity({"PRINT_CONFIG": False})


@dataclass(frozen=True)
class GroundTruthFrame:
    """One frame to track: its image, its objects (true id, mask; ids unique over the whole run), its ignore
    region, and its key in the observation caches (set, video, frame index)."""

    image: Path
    objects: list[tuple[Hashable, BoxMask]]
    ignore: BoxMask | None = None
    key: tuple[str, str, int] = ("", "", 0)
    index: dict = field(default_factory=dict, compare=False)  # true id -> position in objects

    def __post_init__(self) -> None:
        self.index.update({obj: k for k, (obj, _) in enumerate(self.objects)})

    @functools.cached_property
    def iou(self) -> np.ndarray:
        """The IoU of every object's mask with every other's ``[K, K]`` (what TrackEval compares)."""
        masks = [m for _, m in self.objects]
        return mask_iou(masks, masks)


def ground_truth(
    dataset: VideoDataset, names: Sequence[str] | None = None, source: str = ""
) -> dict[str, list[GroundTruthFrame]]:
    """Per video, its frames with ground-truth objects: ids ``(source, video, object id)``, masks as `BoxMask`, the
    ignore region where the reader offers one (``ignore_region(name, index)``, the MOTS readers).

    Args:
        dataset: The videos.
        names: Which (default: all).
        source: The set's name, in the ids and keys (sets of one run never share them).

    Raises:
        DatasetError: A video has no object in any frame (nothing to score; its annotations are missing or empty).
    """
    ignore_region = getattr(dataset, "ignore_region", None)
    out = {}
    for name in names or dataset.names():
        video = dataset.load(name)
        frames = []
        for t, frame in enumerate(video.frames):
            objects = [((source, name, obj), BoxMask.from_mask(frame.masks[obj])) for obj in sorted(frame.masks)]
            region = ignore_region(name, t) if ignore_region is not None else None
            ignore = BoxMask.from_mask(region) if region is not None else None
            kept = [(i, m) for i, m in objects if m.area]
            frames.append(GroundTruthFrame(frame.image_path, kept, ignore, (source, name, t)))
        if not any(f.objects for f in frames):
            raise DatasetError(
                f"video {name!r} of {dataset.root}: no object in any of its {len(frames)} frames' annotations; a "
                "video to score needs its ground truth"
            )
        out[name] = frames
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


def hidden_ids(sequence: list[GroundTruthFrame], seed: int = 0) -> list[tuple[list, list[BoxMask]]]:
    """Per frame, the true ids and masks in a random order: the tracker sees the masks in that order, without ids."""
    rng = random.Random(seed)
    out = []
    for frame in sequence:
        objects = list(frame.objects)
        rng.shuffle(objects)
        out.append(([i for i, _ in objects], [m for _, m in objects]))
    return out


def _removed_by_ignore(similarity: np.ndarray, tracker_masks: list[BoxMask], ignore: BoxMask | None) -> np.ndarray:
    """TrackEval's MOTS preprocessing: the tracker masks matched to no ground truth (IoU >= 0.5, Hungarian) that
    lie more than half inside the ignore region."""
    if ignore is None or not tracker_masks:
        return np.zeros(0, int)
    unmatched = np.arange(len(tracker_masks))
    if similarity.shape[0]:
        scores = np.where(similarity < 0.5 - np.finfo(float).eps, -10000.0, similarity)
        rows, cols = linear_sum_assignment(-scores)
        unmatched = np.delete(unmatched, cols[scores[rows, cols] > np.finfo(float).eps])
    inside = [intersection(tracker_masks[k], ignore) / max(tracker_masks[k].area, 1) for k in unmatched]
    return unmatched[np.array(inside, dtype=float) > 0.5 + np.finfo(float).eps]


def sequence_data(
    gt_ids: list[list],
    tracker_ids: list[list[int]],
    tracker_masks: list[list[BoxMask]],
    gt_masks: list[list[BoxMask]] | None = None,
    ignore: list[BoxMask | None] | None = None,
    similarity: list[np.ndarray] | None = None,
) -> dict:
    """TrackEval's input of one sequence (as ``MOTSChallenge.get_preprocessed_seq_data`` makes it).

    Args:
        gt_ids: Per frame, the true ids (any hashable).
        tracker_ids: Per frame, the tracker's ids of its masks (0: untracked, left out).
        tracker_masks: Per frame, the tracker's masks.
        gt_masks: Per frame, the true masks (not needed with ``similarity``).
        ignore: Per frame, the ignore region or None.
        similarity: Per frame, the IoU of every true mask with every tracker mask (computed when not given).

    Returns:
        The dict ``HOTA().eval_sequence`` and ``Identity().eval_sequence`` take.
    """
    steps = len(gt_ids)
    gt_index: dict = {}
    tracker_index: dict = {}
    data = {"gt_ids": [], "tracker_ids": [], "similarity_scores": [], "num_timesteps": steps}
    for t in range(steps):
        kept = [k for k, i in enumerate(tracker_ids[t]) if i]
        masks = [tracker_masks[t][k] for k in kept]
        scores = similarity[t][:, kept] if similarity is not None else mask_iou(gt_masks[t], masks)
        removed = _removed_by_ignore(scores, masks, ignore[t] if ignore is not None else None)
        if removed.size:
            kept = [k for j, k in enumerate(kept) if j not in set(removed.tolist())]
            scores = np.delete(scores, removed, axis=1)
        data["gt_ids"].append(np.array([gt_index.setdefault(i, len(gt_index)) for i in gt_ids[t]], dtype=int))
        ids = [tracker_index.setdefault(tracker_ids[t][k], len(tracker_index)) for k in kept]
        data["tracker_ids"].append(np.array(ids, dtype=int))
        data["similarity_scores"].append(scores)
    data |= {
        "num_gt_ids": len(gt_index),
        "num_tracker_ids": len(tracker_index),
        "num_gt_dets": sum(len(x) for x in data["gt_ids"]),
        "num_tracker_dets": sum(len(x) for x in data["tracker_ids"]),
    }
    return data


def sequence_metrics(data: dict) -> dict:
    """TrackEval's HOTA and Identity results of one sequence (`sequence_data`), plus its identity counts."""
    hota, identity = _trackeval()
    return {
        "HOTA": hota.eval_sequence(data),
        "Identity": identity.eval_sequence(data),
        "identities": data["num_tracker_ids"],
        "objects": data["num_gt_ids"],
    }


def combine(results: list[dict]) -> dict:
    """Sequences' results (`sequence_metrics`) combined as TrackEval combines a benchmark's sequences
    (``combine_sequences``: from the summed counts), as percentages: HOTA, AssA, DetA (means over TrackEval's
    localisation thresholds), IDF1; and the identities made and objects there were, summed."""
    hota, identity = _trackeval()
    named = {str(k): r for k, r in enumerate(results)}
    h = hota.combine_sequences({k: r["HOTA"] for k, r in named.items()})
    i = identity.combine_sequences({k: r["Identity"] for k, r in named.items()})
    return {
        "HOTA": 100 * float(np.mean(h["HOTA"])),
        "AssA": 100 * float(np.mean(h["AssA"])),
        "DetA": 100 * float(np.mean(h["DetA"])),
        "IDF1": 100 * float(i["IDF1"]),
        "identities": int(sum(r["identities"] for r in results)),
        "objects": int(sum(r["objects"] for r in results)),
    }


def trackeval_scores(gt_ids, gt_masks, tracker_ids, tracker_masks, ignore=None) -> dict[str, float]:
    """The `combine` summary of one sequence, in %.

    Args:
        gt_ids, tracker_ids: Per frame, the ids (any hashable; 0 in ``tracker_ids`` means untracked, left out).
        gt_masks, tracker_masks: Per frame, the masks in the same order (boolean ``[H, W]`` or `BoxMask`).
        ignore: Per frame, the ignore region (boolean ``[H, W]``, `BoxMask` or None), or None.
    """
    box = [[m if isinstance(m, BoxMask) else BoxMask.from_mask(m) for m in frame] for frame in tracker_masks]
    truth = [[m if isinstance(m, BoxMask) else BoxMask.from_mask(m) for m in frame] for frame in gt_masks]
    regions = None
    if ignore is not None:
        regions = [r if r is None or isinstance(r, BoxMask) else BoxMask.from_mask(r) for r in ignore]
    return combine([sequence_metrics(sequence_data(gt_ids, tracker_ids, box, truth, regions))])


class ObservationCache:
    """Each frame's observations from the feature cache, computed once and shared by every tracker run over the
    same frames (they do not depend on the tracker's state or settings).

    Args:
        describer: Runs the frame model (or none: the untrained observations alone).
        builder: The graph builder (the training tracks' graphs, `observe_points`).
        min_keypoints: Fewer keypoints give no graph.
    """

    def __init__(self, describer: StreamingDescriber, builder: ObjectGraphBuilder, min_keypoints: int = 3) -> None:
        self.describer, self.builder, self.min_keypoints = describer, builder, min_keypoints
        self._cache: dict[tuple[str, str, int], dict[Hashable, FrameObservation]] = {}

    def add(self, cache: FeatureCache, dataset: VideoDataset, source: str = "", names: Sequence[str] | None = None):
        """Observe every frame of the dataset's videos from the feature cache (extracted first where it lacks
        them); ``source`` as for `ground_truth`."""
        cache.extract(dataset, progress=False)
        for name in names or dataset.names():
            frames = observe_points(self.describer, self.builder, cache.load(name).frames, self.min_keypoints)
            for t, observed in enumerate(frames):
                self._cache[(source, name, t)] = {(source, name, obj): o for obj, o in observed.items()}

    def __len__(self) -> int:
        """Frames observed."""
        return len(self._cache)

    def get(self, frame: GroundTruthFrame, order: list) -> list[FrameObservation | None]:
        """The observations of a frame's objects, in the order given (true ids)."""
        table = self._cache[frame.key]
        return [table.get(i) for i in order]


Observe = Callable[[GroundTruthFrame, list], list]


def evaluate_tracker(make: Callable, sequences: list[list[GroundTruthFrame]], observe: Observe | None, seed: int = 0):
    """Run a fresh tracker (``make()``, anything with ``assign(masks, observations) -> ids``) over each sequence
    and score them together (`combine`).

    Args:
        make: A new tracker per sequence.
        sequences: The protocol's sequences (`protocol_sequences`).
        observe: ``observe(frame, ids) -> observations`` in the order of ``ids`` (`ObservationCache.get`); None
            for trackers that read none.
        seed: The order the masks are shown in (`hidden_ids`).

    Returns:
        The `combine` summary.
    """
    results = []
    for sequence in sequences:
        tracker = make()
        frames = hidden_ids(sequence, seed)
        predicted = []
        for frame, (ids, masks) in zip(sequence, frames):
            observations = observe(frame, ids) if observe is not None else [None] * len(masks)
            predicted.append(tracker.assign(masks, observations))
        similarity = [frame.iou[:, [frame.index[i] for i in ids]] for frame, (ids, _) in zip(sequence, frames)]
        data = sequence_data(
            [[i for i, _ in frame.objects] for frame in sequence],
            predicted,
            [masks for _, masks in frames],
            ignore=[frame.ignore for frame in sequence],
            similarity=similarity,
        )
        results.append(sequence_metrics(data))
    return combine(results)

"""Global object tracking: class-agnostic instance masks per frame in, object identities across the video out.

Per frame: keypoints (the checkpoint's backend), one graph per object, one batched frame-model pass for all of
them, the similarity of each object's one-frame descriptor to every known object's streaming descriptor, and the
Hungarian assignment (`scipy.optimize.linear_sum_assignment`, both its row and column indices). An object whose
best assignment scores below ``threshold`` starts a new identity. Known objects that leave stay in memory and are
re-identified when they come back. Optional gating adds the mask IoU with the object's last mask to the score
(``iou_weight``); ``method="iou"`` is the classic baseline that uses the IoU alone.

Objects with fewer than ``min_keypoints`` keypoints have no graph: they are matched by IoU when IoU takes part
(``iou_weight > 0`` or ``method="iou"``) and are otherwise left untracked (id 0) in that frame, and counted.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, field

import numpy as np
import torch
from scipy.optimize import linear_sum_assignment

from airobject_pyg.features.base import KeypointBackend
from airobject_pyg.features.cache import object_points
from airobject_pyg.graphs import ObjectGraphBuilder, mask_box
from airobject_pyg.tracking.streaming import FrameObservation, ObjectState, StreamingDescriber

TRACK_METHODS = ("temporal", "single_frame", "mean_of_frames", "floor", "iou")


def _box(mask: np.ndarray) -> tuple[int, int, int, int] | None:
    rows, cols = np.flatnonzero(mask.any(1)), np.flatnonzero(mask.any(0))
    return None if rows.size == 0 else (rows[0], rows[-1] + 1, cols[0], cols[-1] + 1)


def mask_iou(a: list[np.ndarray], b: list[np.ndarray]) -> np.ndarray:
    """IoU of every mask of ``a`` with every mask of ``b``: ``[len(a), len(b)]`` (0 between masks of other sizes).

    Only pairs whose boxes overlap are intersected, inside the overlap of the boxes: the cost follows the objects'
    sizes, not the frame's.
    """
    out = np.zeros((len(a), len(b)))
    boxes_a, boxes_b = [_box(m) for m in a], [_box(m) for m in b]
    area_a, area_b = [int(m.sum()) for m in a], [int(m.sum()) for m in b]
    for i, (ma, ba) in enumerate(zip(a, boxes_a)):
        for j, (mb, bb) in enumerate(zip(b, boxes_b)):
            if ba is None or bb is None or ma.shape != mb.shape:  # empty, or another video's size: no overlap
                continue
            y0, y1, x0, x1 = max(ba[0], bb[0]), min(ba[1], bb[1]), max(ba[2], bb[2]), min(ba[3], bb[3])
            if y0 >= y1 or x0 >= x1:
                continue
            inter = int(np.count_nonzero(ma[y0:y1, x0:x1] & mb[y0:y1, x0:x1]))
            out[i, j] = inter / (area_a[i] + area_b[j] - inter)
    return out


@dataclass
class TrackedObject:
    """A known object: its identity, streaming state and history.

    Attributes:
        id: Its identity (1, 2, ...).
        state: The streaming descriptor state (`ObjectState`).
        frames: The frames it was seen in.
        boxes: Its mask box ``(x0, y0, x1, y1)`` in each of those frames.
        scores: The assignment score that matched it in each frame (None when it was created there).
        last_mask: Its mask in the last frame it was seen in.
    """

    id: int
    state: ObjectState = field(default_factory=ObjectState)
    frames: list[int] = field(default_factory=list)
    boxes: list[tuple[float, float, float, float]] = field(default_factory=list)
    scores: list[float | None] = field(default_factory=list)
    last_mask: np.ndarray | None = None
    descriptor: torch.Tensor | None = None  # cached; None after the state changes

    def record(self, t: int, mask: np.ndarray, score: float | None) -> None:
        self.frames.append(t)
        self.boxes.append(mask_box(mask))
        self.scores.append(score)
        self.last_mask = mask


@dataclass
class TrackerStats:
    """What the tracker did: frames, object-frames, identities made, object-frames left untracked (no graph)."""

    frames: int = 0
    object_frames: int = 0
    identities: int = 0
    untracked: int = 0


class Tracker:
    """Assigns identities to the instance masks of each frame (see the module docstring).

    Args:
        describer: Streaming descriptors of the trained model (`StreamingDescriber`); None for ``method="iou"``.
        backend: The keypoint backend the model was trained on.
        builder: The object graph builder it was trained with.
        method: ``"temporal"``, ``"single_frame"``, ``"mean_of_frames"``, ``"floor"`` (the describer's method is
            set to it) or
            ``"iou"`` (mask IoU with each object's last mask only).
        threshold: Smallest assignment score that continues an identity; below it a new identity starts.
        iou_weight: Gating: the score is ``(1 - iou_weight) * cosine + iou_weight * IoU``.
        min_keypoints: Objects with fewer keypoints have no graph (see the module docstring).
    """

    def __init__(
        self,
        describer: StreamingDescriber | None,
        backend: KeypointBackend,
        builder: ObjectGraphBuilder,
        method: str = "temporal",
        threshold: float = 0.7,
        iou_weight: float = 0.0,
        min_keypoints: int = 3,
    ) -> None:
        if method not in TRACK_METHODS:
            raise ValueError(f"method must be one of {TRACK_METHODS}, got {method!r}")
        if method != "iou":
            if describer is None:
                raise ValueError(f"method {method!r} needs a StreamingDescriber")
            describer = copy.copy(describer)  # the networks are shared; the method is this tracker's
            describer.method = method
        if not 0.0 <= iou_weight <= 1.0:
            raise ValueError(f"iou_weight must be in [0, 1], got {iou_weight}")
        self.describer, self.backend, self.builder = describer, backend, builder
        self.method, self.threshold, self.iou_weight = method, float(threshold), float(iou_weight)
        self.min_keypoints = min_keypoints
        self.objects: list[TrackedObject] = []
        self.stats = TrackerStats()
        self._t = 0

    def _descriptors(self, objects: list[TrackedObject]) -> torch.Tensor:
        stale = [o for o in objects if o.descriptor is None]
        if stale:
            for o, d in zip(stale, self.describer.describe([o.state for o in stale])):
                o.descriptor = d
        return torch.stack([o.descriptor for o in objects])

    def _scores(self, observations: list[FrameObservation | None], masks: list[np.ndarray]) -> np.ndarray:
        """Assignment scores ``[objects in the frame, known objects]``; -inf where a pair cannot be made."""
        known = self.objects
        scores = np.full((len(masks), len(known)), -np.inf)
        if not known:
            return scores
        iou = mask_iou(masks, [o.last_mask for o in known])
        if self.method == "iou":
            return iou
        with_graph = [i for i, o in enumerate(observations) if o is not None]
        if with_graph:
            queries = []
            for i in with_graph:
                state = ObjectState()
                state.add(observations[i], self.describer.window)
                queries.append(state)
            cosine = (self.describer.describe(queries) @ self._descriptors(known).T).cpu().numpy()
            scores[with_graph] = (1 - self.iou_weight) * cosine + self.iou_weight * iou[with_graph]
        if self.iou_weight > 0:
            no_graph = [i for i, o in enumerate(observations) if o is None]
            scores[no_graph] = iou[no_graph]
        return scores

    def step(self, image: np.ndarray, masks: list[np.ndarray]) -> list[int]:
        """Identities of one frame's instance masks (ids are meaningless from frame to frame on input).

        Args:
            image: The frame, grey uint8 ``[H, W]``.
            masks: Its instance masks, boolean ``[H, W]`` each.

        Returns:
            One identity per mask, in order: a known object's id, a new id, or 0 for an untracked mask.
        """
        masks = [np.asarray(m, dtype=bool) for m in masks]
        return self.assign(masks, self.observe(image, masks))

    def observe(self, image: np.ndarray, masks: list[np.ndarray]) -> list[FrameObservation | None]:
        """Each mask's `FrameObservation` (None for masks with too few keypoints, and for ``method="iou"``): what
        `step` computes before the assignment; it does not depend on the tracker's state."""
        for m in masks:
            if m.shape != image.shape:
                raise ValueError(f"a mask is {m.shape}, the image {image.shape}")
        observations: list[FrameObservation | None] = [None] * len(masks)
        if self.method == "iou" or not masks:
            return observations
        keypoints, descriptors = self.backend(image)
        points = object_points(keypoints, descriptors, dict(enumerate(masks)))
        graphs = {}
        for i, p in points.items():
            if len(p) >= self.min_keypoints:
                graph = self.builder.from_points(p.keypoints, p.descriptors, p.box)
                if graph is not None:
                    graphs[i] = graph
        for i, obs in zip(graphs, self.describer.observe(list(graphs.values()))):
            observations[i] = obs
        return observations

    def assign(self, masks: list[np.ndarray], observations: list[FrameObservation | None]) -> list[int]:
        """The identities of a frame's masks given their observations (`observe`); updates the known objects."""
        if self.method == "iou":  # the baseline reads no descriptors, whatever it is given
            observations = [None] * len(masks)
        t = self._t
        self._t += 1
        self.stats.frames += 1
        self.stats.object_frames += len(masks)
        scores = self._scores(observations, masks)
        ids = [0] * len(masks)
        if scores.size:
            finite = np.where(np.isfinite(scores), scores, -1e9)
            rows, cols = linear_sum_assignment(finite, maximize=True)
            for r, c in zip(rows, cols):
                if finite[r, c] >= self.threshold:
                    self._continue(self.objects[c], t, masks[r], observations[r], float(finite[r, c]))
                    ids[r] = self.objects[c].id
        for i, mask in enumerate(masks):
            if ids[i]:
                continue
            if observations[i] is None and self.method != "iou":
                self.stats.untracked += 1
                continue
            obj = TrackedObject(id=len(self.objects) + 1)
            self.objects.append(obj)
            self.stats.identities += 1
            self._continue(obj, t, mask, observations[i], None)
            ids[i] = obj.id
        return ids

    def _continue(self, obj: TrackedObject, t: int, mask: np.ndarray, obs: FrameObservation | None, score) -> None:
        obj.record(t, mask, score)
        if obs is not None:
            obj.state.add(obs, self.describer.window)
            obj.descriptor = None

    def summary(self) -> dict:
        """Per identity: frames, boxes, scores (what ``tracks.json`` holds)."""
        return {
            str(o.id): {
                "frames": o.frames,
                "boxes": [list(b) for b in o.boxes],
                "scores": o.scores,
                "first_seen": o.frames[0],
                "last_seen": o.frames[-1],
            }
            for o in self.objects
        }

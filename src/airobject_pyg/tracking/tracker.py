"""Global object tracking: class-agnostic instance masks per frame in, object identities across the video out.

The association of the trackers people use (SORT, DeepSORT, ByteTrack, BoT-SORT), on this package's descriptors.

Track states (`TrackStatus`). A new track is *tentative* until it has been seen in ``min_hits`` consecutive frames,
then *active* with an identity; a tentative track that misses a frame is dropped and leaves no identity (its masks
get id 0 while it is tentative). An active track not seen in a frame is *lost*; lost for more than ``max_age``
frames it goes to the *memory*, where it stays for re-identification (a track is never forgotten). Active and lost
tracks carry SORT's Kalman filter on their box (`BoxKalman`); a track found again in the memory starts a new one.

Each frame, three steps, each a `gated_assignment` over its candidate pairs only (a pair beyond a gate never
competes with one within):

1. the tracks seen in the previous frame (active and tentative) against the frame's masks, by the fused score
   ``iou_weight * overlap + (1 - iou_weight) * cosine``; ``overlap`` is the IoU with the track's predicted mask
   (its last mask moved by the filter's predicted motion, ``overlap="mask"``) or predicted box (``"box"``),
   ``cosine`` that of the mask's one-frame descriptor with the track's streaming descriptor; a pair is a
   candidate where ``overlap >= iou_gate`` and ``cosine >= cosine_gate``; a pair that no cosine can check (the
   mask or the track has no descriptor) is scored by its overlap, a candidate where ``overlap >= blind_iou_gate``
   (the step's overlap gate when None; here and in step 2's overlap part);
2. re-identification of the masks left by the other tracks with an identity: first by descriptor alone (the
   mask's one-frame descriptor against the track's stored one), lost tracks first, then the memory, a candidate
   where ``cosine >= reid_threshold`` (gain: the cosine above it); then by the overlap with their last masks
   (or boxes), scored and gated as in step 1 but with the overlap gate ``reid_iou_gate`` (``iou_gate`` when
   None): what IoU-only association does for an object that was away, and the last chance of a track of the last
   frame whose mask changed more than step 1's gate allows (a jump, a turn) and whose descriptor did not find it;
3. every mask still left starts a track (one without a descriptor only with ``start_without_descriptor``).

Then, with ``reid_frames > 0``, a second chance for re-identification: an identity seen in at most
``reid_frames`` frames (a *young* one; from its second frame: its first was compared in step 2) is compared each
frame, by its descriptor as it grows over its frames, with the identities not seen since it appeared (a track seen
beside it is another object); one that reaches ``reid_threshold`` (a `gated_assignment` over the pairs that pass)
takes it in: the older identity goes on from this frame with both tracks' frames in its descriptor
(`StreamingDescriber.merge`), and the young one's earlier frames keep its id (the tracker is online). A temporal
descriptor of a few frames describes a returning object better than its first frame does.

``method`` picks the descriptor (`StreamingDescriber`): ``temporal``, ``single_frame``, ``mean_of_frames``,
``floor``, ``crop``, ``crop_masked``; ``method="iou"`` uses none, so its steps 1 and 2 are by the overlap alone:
the classic mask-IoU association, which compares each mask with the last mask of every object it has seen. A mask
whose observation lacks what the method describes (fewer than ``min_keypoints`` keypoints for a graph) can continue
a track by its overlap alone (step 1, and step 2's overlap part) and is not re-identified by descriptor; it starts
no track, and stays untracked (id 0, counted), unless ``start_without_descriptor``: then it starts one, which has no
descriptor (it takes part in the overlap steps only) until a mask of it is described.

Cost per frame: step 1 compares the frame's masks with the tracks in view in the last frame, inside the overlap of
their boxes; step 2 is one product of the masks' descriptors with the other tracks' stored descriptors (kept
stacked, rebuilt only when a track joins or leaves them), a box test against their last boxes (vectorised; masks
are intersected only where boxes overlap), and solves over the pairs that pass the gates. Tracks keep their last
mask as a box crop (`BoxMask`), not a frame. `benchmarks/track.py` measures the cost at 1, 100 and 1,000
identities.
"""

from __future__ import annotations

import dataclasses
import enum
import os
from dataclasses import dataclass, field

import numpy as np

from airobject_pyg.data.images import read_image
from airobject_pyg.data.tracks import frame_graph
from airobject_pyg.features.base import KeypointBackend
from airobject_pyg.features.crops import CropEmbedder
from airobject_pyg.features.objects import ObjectPoints, embed_objects, object_points
from airobject_pyg.graphs import ObjectGraphBuilder
from airobject_pyg.inference import METHODS
from airobject_pyg.tracking.association import gated_assignment
from airobject_pyg.tracking.kalman import BoxKalman
from airobject_pyg.tracking.regions import BoxMask, as_box_mask, box_iou, mask_iou
from airobject_pyg.tracking.streaming import FrameObservation, ObjectState, StreamingDescriber

OVERLAPS = ("mask", "box")


class TrackStatus(enum.Enum):
    """Where a track is in its life (see the module docstring)."""

    TENTATIVE = "tentative"
    ACTIVE = "active"
    LOST = "lost"
    MEMORY = "memory"
    MERGED = "merged"  # taken in by an older identity (``reid_frames``); its frames until then keep its id


TENTATIVE, ACTIVE, LOST, MEMORY, MERGED = TrackStatus


def _in_range(name: str, value, low: float, high: float, integer: bool = False) -> None:
    kinds = (int,) if integer else (int, float)
    if isinstance(value, bool) or not isinstance(value, kinds) or not low <= value <= high:
        kind = "an integer" if integer else "a number"
        raise ValueError(f"{name} must be {kind} in [{low}, {high}], got {value!r}")


def _overlap_gate(name: str, value) -> None:
    _in_range(name, value, 0.0, 1.0)
    if value == 0:
        raise ValueError(f"{name} must be > 0 (a pair that does not overlap is no continuation), got 0")


@dataclass(frozen=True)
class Association:
    """The association's settings (see the module docstring), each a config value (``conf/tracker/default.yaml``).

    Attributes:
        overlap: ``"mask"`` (IoU with the predicted mask) or ``"box"`` (with the predicted box).
        iou_gate: Smallest overlap of a step-1 candidate, in (0, 1].
        cosine_gate: Smallest cosine of a step-1 candidate, in [-1, 1] (-1: no appearance gate).
        iou_weight: The overlap's weight in the step-1 score, in [0, 1].
        reid_threshold: Smallest cosine of a step-2 candidate (re-identification), in [-1, 1].
        reid_iou_gate: Smallest overlap of a candidate in step 2's overlap part (the tracks left, against their
            last masks or boxes), in (0, 1]; None: ``iou_gate``.
        blind_iou_gate: Smallest overlap of a pair that no cosine can check (the mask or the track has no
            descriptor), in steps 1 and 2's overlap part alike, in (0, 1]; None: the step's gate. Such a pair is
            scored as IoU-only association scores every pair, and can be gated as it is (``method="iou"`` has
            ``iou_gate`` and ``reid_iou_gate`` for that, and reads no blind gate).
        max_age: Frames a lost track keeps its motion model and its priority before it goes to the memory, >= 0.
        min_hits: Consecutive frames a new track needs to be given an identity, >= 1.
        reid_frames: Frames a new identity keeps being compared with the identities not seen since it appeared,
            by its growing descriptor (the module docstring), >= 0; 0: only its first frame is (step 2).
        start_without_descriptor: Whether a mask that has no descriptor (too few keypoints for a graph) and no
            track starts one (step 3), followed by its overlap until its masks are described; False: it stays
            untracked (id 0), as every such mask did before this setting.
    """

    overlap: str = "mask"
    iou_gate: float = 0.3
    cosine_gate: float = 0.0
    iou_weight: float = 0.5
    reid_threshold: float = 0.8
    reid_iou_gate: float | None = None
    blind_iou_gate: float | None = None
    max_age: int = 30
    min_hits: int = 1
    reid_frames: int = 0
    start_without_descriptor: bool = False

    def __post_init__(self) -> None:
        if self.overlap not in OVERLAPS:
            raise ValueError(f"overlap must be one of {OVERLAPS}, got {self.overlap!r}")
        _overlap_gate("iou_gate", self.iou_gate)
        _in_range("cosine_gate", self.cosine_gate, -1.0, 1.0)
        _in_range("iou_weight", self.iou_weight, 0.0, 1.0)
        _in_range("reid_threshold", self.reid_threshold, -1.0, 1.0)
        for name in ("reid_iou_gate", "blind_iou_gate"):
            if getattr(self, name) is not None:
                _overlap_gate(name, getattr(self, name))
        _in_range("max_age", self.max_age, 0, 10**9, integer=True)
        _in_range("min_hits", self.min_hits, 1, 10**9, integer=True)
        _in_range("reid_frames", self.reid_frames, 0, 10**9, integer=True)
        if not isinstance(self.start_without_descriptor, bool):
            raise ValueError(f"start_without_descriptor must be true or false, got {self.start_without_descriptor!r}")


@dataclass
class Track:
    """One track: its identity, status, descriptor state, motion model and history.

    Attributes:
        id: Its identity (1, 2, ...); 0 while it is tentative.
        status: Its `TrackStatus`.
        state: The streaming descriptor state (`ObjectState`).
        kalman: The Kalman filter on its box (None in the memory).
        mask: Its mask in the last frame it was seen in.
        hits: Frames it was seen in.
        missed: Frames since it was last seen (counted until it goes to the memory).
        frames: The frames it was seen in after it got its identity.
        boxes: Its mask box ``(x0, y0, x1, y1)`` (inclusive extents, `airobject_pyg.graphs.mask_box`) in each.
        scores: The score that matched it in each (None where it was created or confirmed).
        born: The frame it was first seen in (as a new track).
        merged_into: The identity that took it in (status `MERGED`), else 0.
    """

    id: int
    status: TrackStatus
    mask: BoxMask
    kalman: BoxKalman | None
    state: ObjectState = field(default_factory=ObjectState)
    hits: int = 1
    missed: int = 0
    frames: list[int] = field(default_factory=list)
    boxes: list[tuple[float, float, float, float]] = field(default_factory=list)
    scores: list[float | None] = field(default_factory=list)
    born: int = 0
    merged_into: int = 0
    descriptor: np.ndarray | None = None  # cached [D] float32; None after the state changes
    predicted: BoxMask | None = None  # this frame's predicted mask (step 1)
    predicted_box: tuple[float, float, float, float] | None = None

    def record(self, t: int, score: float | None) -> None:
        m = self.mask
        self.frames.append(t)
        self.boxes.append((float(m.x0), float(m.y0), float(m.x1 - 1), float(m.y1 - 1)))
        self.scores.append(score)


@dataclass
class TrackerStats:
    """What the tracker did: frames, object-frames, identities made, object-frames left untracked (no descriptor
    and no overlap), object-frames of tentative tracks (id 0), tracks dropped before they were confirmed,
    re-identifications (step 2), and young identities taken in by older ones (``reid_frames``)."""

    frames: int = 0
    object_frames: int = 0
    identities: int = 0
    untracked: int = 0
    tentative: int = 0
    dropped: int = 0
    reidentified: int = 0
    merged: int = 0


def observe_points(
    describer: StreamingDescriber,
    builder: ObjectGraphBuilder,
    frames: list[dict[int, ObjectPoints]],
    min_keypoints: int,
    chunk: int = 512,
) -> list[dict[int, FrameObservation]]:
    """The observations of objects given their keypoints (and crop embeddings), frames batched together.

    The graphs are those the training tracks hold (`airobject_pyg.data.tracks.frame_graph`), so an object is
    observed while tracking as it was in training; an object without a graph but with crop embeddings is observed
    from those alone. The graphs are kept only where the describer needs them (`StreamingDescriber.keeps_graphs`).

    Args:
        describer: Runs the frame model (one pass per ``chunk`` graphs).
        builder: The graph builder.
        frames: Per frame, object key -> its points (`airobject_pyg.features.cache.object_points`, or a
            `FeatureCache` video's frames).
        min_keypoints: Fewer keypoints give no graph.
        chunk: Graphs per frame-model pass.

    Returns:
        Per frame, object key -> observation, for the objects that have a graph or crop embeddings.
    """
    out: list[dict[int, FrameObservation]] = [{} for _ in frames]
    pending: list[tuple[int, int]] = []
    graphs = []

    def flush() -> None:
        for (t, key), obs in zip(pending, describer.observe(graphs)):
            out[t][key] = obs if describer.keeps_graphs else dataclasses.replace(obs, graph=None)
        pending.clear()
        graphs.clear()

    for t, points in enumerate(frames):
        for key, p in points.items():
            graph = frame_graph(p, builder, min_keypoints)
            if graph is not None:
                pending.append((t, key))
                graphs.append(graph)
                if len(graphs) >= chunk:
                    flush()
            elif p.embeddings:
                out[t][key] = describer.observe_embeddings(p.embeddings)
    flush()
    return out


def _described(tracks: list[Track]) -> list[Track]:
    """The tracks that have a descriptor: they have absorbed a frame (a track started by a mask without one, with
    ``start_without_descriptor``, has none until its masks are described)."""
    return [k for k in tracks if k.state.frames]


class Tracker:
    """Assigns identities to the instance masks of each frame (see the module docstring).

    Args:
        describer: Streaming descriptors (`StreamingDescriber`); None for ``method="iou"``.
        backend: The keypoint backend the descriptors are made of (None for ``method="iou"``).
        builder: The object graph builder.
        method: The descriptor, one of `airobject_pyg.inference.METHODS` (a describer of another method is
            replaced by its `StreamingDescriber.for_method`: the same networks).
        association: The settings (`Association`).
        min_keypoints: Objects with fewer keypoints have no graph.
        crops: The crop embedder the descriptors need (the crop methods, and models trained with crop embeddings;
            the features config's ``crops``), or None.
    """

    def __init__(
        self,
        describer: StreamingDescriber | None,
        backend: KeypointBackend | None,
        builder: ObjectGraphBuilder | None,
        method: str = "temporal",
        association: Association | None = None,
        min_keypoints: int = 3,
        crops: CropEmbedder | None = None,
    ) -> None:
        if method not in METHODS:
            raise ValueError(f"method must be one of {METHODS}, got {method!r}")
        if method != "iou":
            if describer is None:
                raise ValueError(f"method {method!r} needs a StreamingDescriber")
            if describer.method != method:
                describer = describer.for_method(method)
        if isinstance(min_keypoints, bool) or not isinstance(min_keypoints, int) or min_keypoints < 1:
            raise ValueError(f"min_keypoints must be an integer >= 1, got {min_keypoints!r}")
        self.describer, self.backend, self.builder, self.crops = describer, backend, builder, crops
        self.method = method
        self.settings = association if association is not None else Association()
        self.min_keypoints = min_keypoints
        self.tracks: list[Track] = []  # every track with an identity, in the order of their ids
        self.tentative: list[Track] = []
        self.stats = TrackerStats()
        self._t = 0
        # The tracks of the statuses a frame visits, by id (tentative ones are in a list; merged ones end).
        self._by_status: dict[TrackStatus, dict[int, Track]] = {s: {} for s in (ACTIVE, LOST, MEMORY)}
        self._memory: tuple[int, list[Track], np.ndarray | None, np.ndarray] | None = None  # version, stacked
        self._memory_version = 0

    @property
    def objects(self) -> list[Track]:
        """The tracks with an identity (in id order)."""
        return self.tracks

    # --- observations ----------------------------------------------------------------------------------------

    def read(self, path: str | os.PathLike) -> tuple[np.ndarray, np.ndarray | None]:
        """A frame decoded as the feature cache decodes it for training: the image the backend reads (grey, or
        BGR for a colour backend) and the BGR frame for the crop embedder (None without one)."""
        colour_backend = self.backend is not None and self.backend.color
        image = read_image(path, color=colour_backend)
        if self.crops is None or self.method == "iou":
            return image, None
        return image, image if colour_backend else read_image(path, color=True)

    def observe(
        self, image: np.ndarray, masks: list[np.ndarray], colour: np.ndarray | None = None
    ) -> list[FrameObservation | None]:
        """Each mask's `FrameObservation` (None for an empty mask, a mask without a graph or crop embedding, and
        for ``method="iou"``): what `step` computes before the assignment; it does not depend on the tracker's
        state.

        Args:
            image: The frame as the backend reads it: grey uint8 ``[H, W]``, BGR ``[H, W, 3]`` for a colour
                backend (`read` decodes both as training did).
            masks: Its instance masks, boolean ``[H, W]`` each.
            colour: The BGR frame for the crop embedder (needed with one, unless ``image`` is BGR).
        """
        for m in masks:
            if np.shape(m) != image.shape[:2]:
                raise ValueError(f"a mask is {np.shape(m)}, the image {image.shape[:2]}")
        observations: list[FrameObservation | None] = [None] * len(masks)
        if self.method == "iou" or not masks:
            return observations
        keypoints, descriptors = self.backend(image)
        by_index = {i: np.asarray(m, dtype=bool) for i, m in enumerate(masks)}
        points = object_points(keypoints, descriptors, by_index)
        if self.crops is not None and points:
            colour = image if colour is None and image.ndim == 3 else colour
            if colour is None:
                raise ValueError("the crop embedder needs the BGR frame: pass colour=<BGR [H, W, 3]> (Tracker.read)")
            points = embed_objects(self.crops, colour, points, by_index)
        (found,) = observe_points(self.describer, self.builder, [points], self.min_keypoints)
        for i, obs in found.items():
            observations[i] = obs
        return observations

    def step(self, image: np.ndarray, masks: list[np.ndarray], colour: np.ndarray | None = None) -> list[int]:
        """Identities of one frame's instance masks (ids are meaningless from frame to frame on input): `observe`
        then `assign`.

        Returns:
            One identity per mask, in order: a known object's id, a new id, or 0 (untracked, or tentative).
        """
        return self.assign(masks, self.observe(image, masks, colour))

    # --- association -----------------------------------------------------------------------------------------

    def _describe(self, tracks: list[Track]) -> np.ndarray:
        """The tracks' descriptors ``[len(tracks), D]`` (those whose state changed described again, in one call).

        The association's products are small: they run in numpy, off the describer's device and threads."""
        stale = [o for o in tracks if o.descriptor is None]
        if stale:
            for o, d in zip(stale, self.describer.describe([o.state for o in stale]).float().cpu().numpy()):
                o.descriptor = d
        return np.stack([o.descriptor for o in tracks])

    def _queries(self, observations: list[FrameObservation | None], usable: list[bool]) -> np.ndarray | None:
        """The one-frame descriptors of the usable masks ``[masks, D]`` (rows of the others are unused), or None."""
        rows = [i for i, ok in enumerate(usable) if ok]
        if not rows or self.method == "iou":
            return None
        states = []
        for i in rows:
            state = ObjectState()
            self.describer.add(state, observations[i])
            states.append(state)
        described = self.describer.describe(states).float().cpu().numpy()
        out = np.zeros((len(observations), described.shape[1]), np.float32)
        out[rows] = described
        return out

    def _predict(self, track: Track) -> None:
        """Advance a track's filter one frame; its predicted box and mask for step 1."""
        if track.kalman is None:
            return
        box = track.kalman.predict()
        track.predicted_box = box
        m = track.mask  # the last mask, placed at the predicted centre
        dx = round((box[0] + box[2] - m.x0 - m.x1) / 2)
        dy = round((box[1] + box[3] - m.y0 - m.y1) / 2)
        track.predicted = track.mask.shifted(dx, dy) if (dx, dy) != (0, 0) else track.mask

    def _overlap(self, masks: list[BoxMask], tracks: list[Track]) -> np.ndarray:
        if self.settings.overlap == "box":
            return box_iou(np.array([m.box for m in masks]), np.array([t.predicted_box for t in tracks]))
        return mask_iou(masks, [t.predicted for t in tracks])

    def _move(self, track: Track, status: TrackStatus) -> None:
        """Change a track's status (the tracks are kept by status, so a frame visits the ones it needs)."""
        if track.status in self._by_status:
            del self._by_status[track.status][track.id]
        if MEMORY in (track.status, status):
            self._memory_version += 1
        track.status = status
        if status in self._by_status:
            self._by_status[status][track.id] = track

    def _stored(self) -> tuple[list[Track], np.ndarray, list[Track], np.ndarray | None]:
        """The memory's tracks and their last boxes ``[N, 4]``; those of them with a descriptor and their stacked
        descriptors. Rebuilt only when a track joins or leaves the memory (their states do not change there)."""
        if self._memory is None or self._memory[0] != self._memory_version:
            tracks = list(self._by_status[MEMORY].values())
            boxes = np.array([k.mask.box for k in tracks]).reshape(-1, 4)
            known = _described(tracks)
            gallery = self._describe(known) if known and self.method != "iou" else None
            self._memory = (self._memory_version, tracks, boxes, known, gallery)
        return self._memory[1:]

    def assign(self, masks: list[np.ndarray | BoxMask], observations: list[FrameObservation | None]) -> list[int]:
        """The identities of a frame's masks given their observations (`observe`); updates the tracks.

        Args:
            masks: The frame's masks, boolean ``[H, W]`` or `BoxMask`.
            observations: One per mask (None where there is none).

        Returns:
            As `step`.
        """
        if len(masks) != len(observations):
            raise ValueError(f"assign: {len(masks)} masks but {len(observations)} observations")
        masks = [as_box_mask(m) for m in masks]
        t = self._t
        self._t += 1
        self.stats.frames += 1
        self.stats.object_frames += len(masks)
        if self.method == "iou":
            usable = [True] * len(masks)
        else:
            usable = [self.describer.usable(o) and m.area > 0 for o, m in zip(observations, masks)]
        active, lost = list(self._by_status[ACTIVE].values()), list(self._by_status[LOST].values())
        for track in active + lost + self.tentative:
            self._predict(track)
        matched: dict[int, tuple[Track, float]] = {}
        queries = self._queries(observations, usable)

        # 1. the tracks seen in the last frame, by the fused, gated score with their predicted masks.
        self._match(active + self.tentative, masks, queries, usable, matched, predicted=True)

        # 2. re-identification by descriptor alone: lost tracks (and those of step 1 left unmatched), then the
        # memory; then by the overlap with their last masks (the IoU baseline's memory), gated by reid_iou_gate.
        stored, boxes, known, gallery = self._stored()
        if queries is not None:
            taken = {id(k) for k, _ in matched.values()}
            pool = _described([k for k in active + lost if id(k) not in taken])
            self._reidentify(pool, None, masks, queries, usable, matched)
            self._reidentify(known, gallery, masks, queries, usable, matched)
        left = [m for i, m in enumerate(masks) if i not in matched and m.area]
        if left:
            taken = {id(k) for k, _ in matched.values()}
            near = np.flatnonzero(box_iou(np.array([m.box for m in left]), boxes).max(0, initial=0) > 0)
            unseen = [k for k in active + lost if id(k) not in taken] + [
                stored[c] for c in near if id(stored[c]) not in taken
            ]
            gate = self.settings.iou_gate if self.settings.reid_iou_gate is None else self.settings.reid_iou_gate
            self.stats.reidentified += self._match(unseen, masks, queries, usable, matched, predicted=False, gate=gate)

        # Updates: matched tracks, new tracks, and the tracks not seen.
        ids = [0] * len(masks)
        seen = set()
        placed: dict[int, int] = {}  # id(track) -> its mask this frame
        for i, (track, score) in matched.items():
            self._continue(track, t, masks[i], observations[i] if usable[i] else None, score)
            seen.add(id(track))
            placed[id(track)] = i
            ids[i] = track.id
            self.stats.tentative += track.id == 0
        for i, mask in enumerate(masks):
            if i in matched:
                continue
            if not usable[i] and not (self.settings.start_without_descriptor and mask.area):
                self.stats.untracked += 1
                continue
            track = Track(0, TENTATIVE, mask, BoxKalman(mask.box), born=t)
            if self.method != "iou" and usable[i]:
                self.describer.add(track.state, observations[i])
            self._confirm_if_due(track, t)
            seen.add(id(track))
            placed[id(track)] = i
            if track.id:
                ids[i] = track.id
            else:
                self.tentative.append(track)
                self.stats.tentative += 1
        if self.settings.reid_frames and self.method != "iou":
            for young, old in self._merge_young(t, seen, placed):
                ids[placed[id(young)]] = old.id
                seen.add(id(old))
        self._age(seen)
        return ids

    def _match(
        self,
        tracks: list[Track],
        masks: list[BoxMask],
        queries: np.ndarray | None,
        usable: list[bool],
        matched: dict[int, tuple[Track, float]],
        predicted: bool,
        gate: float | None = None,
    ) -> int:
        """Steps 1 and the last of 2: the masks not matched yet against ``tracks`` by the overlap with their
        predicted (or last) masks or boxes (a candidate from ``gate``, default ``iou_gate``) and, where both sides
        have descriptors (a track has one once it has absorbed a frame), the fused score gated by the cosine; adds
        the matches, returns their number."""
        rows = [i for i, m in enumerate(masks) if i not in matched and m.area]
        if not tracks or not rows:
            return 0
        s = self.settings
        if s.overlap == "box":
            boxes = [k.predicted_box if predicted else k.mask.box for k in tracks]
            overlap = box_iou(np.array([masks[i].box for i in rows]), np.array(boxes))
        else:
            overlap = mask_iou([masks[i] for i in rows], [k.predicted if predicted else k.mask for k in tracks])
        gate = s.iou_gate if gate is None else gate
        blind = gate if s.blind_iou_gate is None or self.method == "iou" else s.blind_iou_gate
        candidates = overlap >= min(gate, blind)
        score = overlap
        known = np.zeros(overlap.shape, bool)  # the pairs a cosine checks: both sides described
        described = [r for r, i in enumerate(rows) if usable[i]]
        cols = [c for c in np.flatnonzero(candidates[described].any(0)) if tracks[c].state.frames] if described else []
        if queries is not None and len(cols):
            cosine = np.full(overlap.shape, np.nan)
            block = queries[[rows[r] for r in described]] @ self._describe([tracks[c] for c in cols]).T
            cosine[np.ix_(described, cols)] = block
            known = ~np.isnan(cosine)
            candidates &= ~known | (cosine >= s.cosine_gate)
            score = np.where(known, s.iou_weight * overlap + (1 - s.iou_weight) * np.nan_to_num(cosine), overlap)
        candidates &= overlap >= np.where(known, gate, blind)
        pairs = gated_assignment(score, candidates)
        for r, c in pairs:
            matched[rows[r]] = (tracks[c], float(score[r, c]))
        return len(pairs)

    def _reidentify(
        self,
        pool: list[Track],
        gallery: np.ndarray | None,
        masks: list[BoxMask],
        queries: np.ndarray,
        usable: list[bool],
        matched: dict[int, tuple[Track, float]],
    ) -> None:
        """Step 2 by descriptor alone: the masks not matched yet against ``pool`` (tracks with a descriptor; their
        stacked descriptors ``gallery``, or None to stack them)."""
        rows = [i for i in range(len(masks)) if usable[i] and i not in matched and masks[i].area]
        if not pool or not rows:
            return
        gallery = self._describe(pool) if gallery is None else gallery
        score = queries[rows] @ gallery.T
        threshold = self.settings.reid_threshold
        for r, c in gated_assignment(score - threshold, score >= threshold):
            matched[rows[r]] = (pool[c], float(score[r, c]))
            self.stats.reidentified += 1

    def _merge_young(self, t: int, seen: set[int], placed: dict[int, int]) -> list[tuple[Track, Track]]:
        """The second chance (``reid_frames``, module docstring): the young identities seen this frame against the
        identities not seen since each appeared, by descriptor; each pair found merged. Returns the pairs."""
        young = [
            k
            for k in self._by_status[ACTIVE].values()
            if id(k) in placed and k.hits > 1 and len(k.frames) <= self.settings.reid_frames and k.state.frames
        ]  # (seen once, it was compared in step 2 by the same descriptor)
        if not young:
            return []
        _, _, stored, gallery = self._stored()
        unseen = [k for k in [*self._by_status[ACTIVE].values(), *self._by_status[LOST].values()] if id(k) not in seen]
        unseen = _described(unseen)
        pool = unseen + stored
        if not pool:
            return []
        parts = [self._describe(unseen)] if unseen else []
        parts += [gallery] if stored else []
        score = self._describe(young) @ np.concatenate(parts).T
        before = np.array([k.frames[-1] for k in pool])
        threshold = self.settings.reid_threshold
        candidates = (score >= threshold) & (before[None, :] < np.array([k.born for k in young])[:, None])
        pairs = [(young[r], pool[c], float(score[r, c])) for r, c in gated_assignment(score - threshold, candidates)]
        for new, old, cosine in pairs:
            self._absorb(old, new, t, cosine)
        return [(new, old) for new, old, _ in pairs]

    def _absorb(self, old: Track, new: Track, t: int, score: float) -> None:
        """``old`` takes in the young track ``new`` at frame ``t``: its frames (descriptor), its last mask and
        filter; ``new`` ends (`MERGED`, its frame ``t`` given to ``old``)."""
        self.describer.merge(old.state, new.state)
        old.descriptor = None
        old.mask, old.kalman, old.missed, old.hits = new.mask, new.kalman, 0, old.hits + new.hits
        if old.status is not ACTIVE:
            self._move(old, ACTIVE)
        old.record(t, score)
        for history in (new.frames, new.boxes, new.scores):
            history.pop()
        if not new.frames:  # confirmed this frame (min_hits > 1): its identity was never given out
            self.tracks.remove(new)
        self._move(new, MERGED)
        new.merged_into = old.id
        self.stats.merged += 1

    def _confirm_if_due(self, track: Track, t: int, score: float | None = None) -> None:
        """Give a tentative track its identity once it has been seen in ``min_hits`` frames."""
        if track.id == 0 and track.hits >= self.settings.min_hits:
            self.stats.identities += 1
            track.id = self.stats.identities
            self._move(track, ACTIVE)
            self.tracks.append(track)
            track.record(t, score)

    def _continue(self, track: Track, t: int, mask: BoxMask, obs: FrameObservation | None, score: float) -> None:
        if track.status is MEMORY:
            track.kalman = BoxKalman(mask.box)
        elif mask.area:
            track.kalman.update(mask.box)
        track.mask, track.missed = mask, 0
        track.hits += 1
        if obs is not None:
            self.describer.add(track.state, obs)
            track.descriptor = None
        if track.id:
            if track.status is not ACTIVE:
                self._move(track, ACTIVE)
            track.record(t, score)
        else:
            self._confirm_if_due(track, t)
            if track.id:
                self.tentative.remove(track)

    def _age(self, seen: set[int]) -> None:
        """The tracks not seen this frame: tentative ones are dropped, active ones lost, old lost ones memorised."""
        self.stats.dropped += sum(id(k) not in seen for k in self.tentative)
        self.tentative = [k for k in self.tentative if id(k) in seen]
        for track in [*self._by_status[ACTIVE].values(), *self._by_status[LOST].values()]:
            if id(track) in seen:
                continue
            track.missed += 1
            if track.status is ACTIVE:
                self._move(track, LOST)
            elif track.missed > self.settings.max_age:
                self._move(track, MEMORY)
                track.kalman = None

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
            for o in self.tracks
        }

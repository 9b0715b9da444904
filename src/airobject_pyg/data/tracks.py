"""Object tracks (an object's valid frame graphs in time order) and the samples drawn from them."""

from __future__ import annotations

import random
from collections.abc import Iterator, Sequence
from dataclasses import dataclass

import numpy as np
import torch
from torch.utils.data import Sampler
from torch_geometric.data import Data

from ..sequence import ObjectSequence, make_sequence

MIN_KEYPOINTS = 3
"""An object's frame is valid when at least this many keypoints fall inside its mask (docs/METHOD.md 3)."""


@dataclass
class ObjectTrack:
    """One object of one video: its valid frames, in time order.

    Attributes:
        video: Video label (index of the video in its split).
        video_name: The reader's name of the video.
        obj: Object label, unique across the split (positives share it).
        object_id: The dataset's own id of the object inside its video.
        frames: Frame numbers of the valid frames.
        graphs: One object graph per valid frame.
    """

    video: int
    video_name: str
    obj: int
    object_id: int
    frames: list[int]
    graphs: list[Data]

    def sequence(self, positions: Sequence[int]) -> ObjectSequence:
        """The graphs at the given positions of this track as one `ObjectSequence`."""
        return make_sequence([self.graphs[i] for i in positions], obj=self.obj, video=self.video)


@dataclass
class TrackStats:
    """What building tracks skipped, so that nothing is dropped silently."""

    object_frames: int = 0
    empty: int = 0
    too_few: int = 0
    objects: int = 0
    objects_without_valid_frames: int = 0

    def summary(self) -> str:
        return (
            f"{self.objects} objects, {self.object_frames} object-frames; skipped {self.empty} with no keypoint and "
            f"{self.too_few} with fewer than {MIN_KEYPOINTS}; {self.objects_without_valid_frames} objects had no "
            "valid frame"
        )


def frame_graph(points, builder, min_keypoints: int = MIN_KEYPOINTS) -> Data | None:
    """One object's graph in one frame, as its track holds it (and as the tracker builds it while it tracks).

    Args:
        points: The object's `airobject_pyg.features.cache.ObjectPoints` in the frame.
        builder: The `ObjectGraphBuilder`.
        min_keypoints: Fewer keypoints inside the mask give no graph.

    Returns:
        The graph, its object-level embeddings (the crop embeddings) attached as ``[1, C]`` attributes; None with
        fewer than ``min_keypoints`` keypoints or when the builder makes none.
    """
    if len(points.keypoints) < min_keypoints:
        return None
    graph = builder.from_points(points.keypoints, points.descriptors, points.box)
    if graph is not None:
        for key, embedding in points.embeddings.items():  # object-level inputs: one row per frame graph
            graph[key] = torch.from_numpy(np.asarray(embedding, dtype=np.float32)).view(1, -1)
    return graph


def build_tracks(videos, builder, min_keypoints: int = MIN_KEYPOINTS) -> tuple[list[ObjectTrack], TrackStats]:
    """Turn cached per-frame object points into object tracks of graphs.

    Args:
        videos: `VideoFeatures` of a split, in a fixed order (their position is the video label).
        builder: An `ObjectGraphBuilder` (`from_points(points, descriptors, box) -> Data | None`).
        min_keypoints: Frames with fewer keypoints inside the mask are skipped and counted.

    Returns:
        The tracks (objects with at least one valid frame) and the counts of what was skipped.
    """
    if min_keypoints < 1:
        raise ValueError(f"min_keypoints must be >= 1, got {min_keypoints}")
    tracks: list[ObjectTrack] = []
    stats = TrackStats()
    for video_label, video in enumerate(videos):
        per_object: dict[int, tuple[list[int], list[Data]]] = {}
        for t, objects in enumerate(video.frames):
            for object_id, points in objects.items():
                frames, graphs = per_object.setdefault(object_id, ([], []))
                stats.object_frames += 1
                n = len(points.keypoints)
                if n == 0:
                    stats.empty += 1
                    continue
                if n < min_keypoints:
                    stats.too_few += 1
                    continue
                graph = frame_graph(points, builder, min_keypoints)
                if graph is None:
                    stats.empty += 1
                    continue
                frames.append(t)
                graphs.append(graph)
        for object_id in sorted(per_object):
            frames, graphs = per_object[object_id]
            stats.objects += 1
            if not frames:
                stats.objects_without_valid_frames += 1
                continue
            tracks.append(ObjectTrack(video_label, video.name, len(tracks), object_id, frames, graphs))
    return tracks, stats


def windows(
    num_frames: int, seq_len: int, dilation: int = 0, stride: int | None = None, start: int = 0, end: int | None = None
) -> list[list[int]]:
    """The authors' sequence sampler: windows of ``seq_len`` positions, ``dilation`` positions skipped between.

    A new window starts every ``stride`` positions (default ``seq_len * (dilation + 1)``: windows do not
    overlap); a window that would run past ``end`` is dropped.

    Returns:
        Lists of positions ``0..num_frames-1``.
    """
    if seq_len < 1:
        raise ValueError(f"seq_len must be >= 1, got {seq_len}")
    if dilation < 0:
        raise ValueError(f"dilation must be >= 0, got {dilation}")
    step = dilation + 1
    stride = seq_len * step if stride is None else stride
    if stride < 1:
        raise ValueError(f"stride must be >= 1, got {stride}")
    end = num_frames if end is None else min(end, num_frames)
    span = (seq_len - 1) * step + 1
    return [list(range(s, s + span, step)) for s in range(start, end - span + 1, stride)]


def process_group() -> tuple[int, int]:
    """``(rank, world size)`` of the ``torch.distributed`` process group, ``(0, 1)`` without one."""
    dist = torch.distributed
    if dist.is_available() and dist.is_initialized():
        return dist.get_rank(), dist.get_world_size()
    return 0, 1


@dataclass(frozen=True)
class Sample:
    """A training sample: positions of one track's frames."""

    track: int
    positions: tuple[int, ...]


def frame_samples(tracks: Sequence[ObjectTrack]) -> list[Sample]:
    """Stage 1: every valid frame of every track is a one-frame sample."""
    return [Sample(i, (p,)) for i, tr in enumerate(tracks) for p in range(len(tr.frames))]


def sequence_samples(
    tracks: Sequence[ObjectTrack], seq_len: int, dilation: int = 0, stride: int | None = None
) -> list[Sample]:
    """Stage 2: the windows of every track; a track shorter than one window gives one shorter sequence."""
    samples = []
    for i, tr in enumerate(tracks):
        ws = windows(len(tr.frames), seq_len, dilation, stride)
        if not ws:
            ws = [list(range(len(tr.frames)))]
        samples.extend(Sample(i, tuple(w)) for w in ws)
    return samples


def frame_offsets(tracks: Sequence[ObjectTrack]) -> list[int]:
    """Where each track's frames start in the flat numbering of all frames of all tracks (``frame_key``)."""
    offsets, total = [], 0
    for tr in tracks:
        offsets.append(total)
        total += len(tr.frames)
    return offsets


class SampleDataset:
    """Map-style dataset of `ObjectSequence`s built on access from tracks and samples.

    Each sequence also carries ``frame_key`` ``[num_frames]``: its frames' positions in the flat numbering of all
    frames of all tracks (`frame_offsets`), the rows of a per-frame feature cache (`FrameFeatureCache`).
    """

    def __init__(self, tracks: Sequence[ObjectTrack], samples: Sequence[Sample]):
        self.tracks = tracks
        self.samples = list(samples)
        self.offsets = frame_offsets(tracks)

    def __len__(self) -> int:
        return len(self.samples)

    def __getitem__(self, i: int) -> ObjectSequence:
        s = self.samples[i]
        seq = self.tracks[s.track].sequence(s.positions)
        seq.frame_key = torch.tensor([self.offsets[s.track] + p for p in s.positions])
        return seq


class VideoBatchSampler(Sampler[list[int]]):
    """Batches of samples drawn from ``videos_per_batch`` videos, so each batch holds positives (other samples of
    the same object) and negatives (other objects of those videos); videos and samples are shuffled.

    The authors did not shuffle (mostly one video per batch); we shuffle videos and keep a video's samples together
    in chunks of ``ceil(batch_size / videos_per_batch)``. With one video per batch (the default) a batch is one
    chunk: the paper's within-video negatives. Several videos per batch give single-object videos (DAVIS-2016)
    negatives from other scenes, and give BatchNorm batch statistics closer to the running averages that
    evaluation uses. A video's last chunk smaller than ``min_batch_size`` is merged into its previous one; with one
    video per batch, a video with fewer samples than that gives no batch.

    Args:
        video_of_sample: The video label of every sample.
        batch_size: Samples per batch (at least 2, so that the matching loss has pairs).
        shuffle: Shuffle samples within videos, and the batches.
        seed: Seed of the order; epoch ``e`` uses ``seed + e``.
        min_batch_size: See above.
        videos_per_batch: Videos whose chunks make one batch.
        num_replicas: Processes sharing each epoch (data parallelism); default: the ``torch.distributed`` world
            size when a process group is initialised, else 1.
        rank: This process's share; default: the ``torch.distributed`` rank, else 0.

    Data parallelism: every process builds the same epoch's batches (same seed and epoch) and takes every
    ``num_replicas``-th of them from ``rank`` on, so the processes see disjoint batches, the same number each (the
    last ``len % num_replicas`` batches of an epoch are left out; DDP needs equal step counts).

    The epoch: Lightning calls ``set_epoch`` at the start of every epoch, with the number of finished epochs,
    also when a run resumes from a checkpoint, so a resumed run continues the batch order. (Lightning looks for
    ``set_epoch`` on ``batch_sampler.sampler``, hence ``self.sampler = self``.) Used outside Lightning, each
    ``iter()`` moves on to the next epoch.
    """

    def __init__(
        self,
        video_of_sample: Sequence[int],
        batch_size: int,
        shuffle: bool = True,
        seed: int = 0,
        min_batch_size: int = 2,
        videos_per_batch: int = 1,
        num_replicas: int | None = None,
        rank: int | None = None,
    ):
        if batch_size < 2:
            raise ValueError(f"batch_size must be >= 2 for the matching loss to have pairs, got {batch_size}")
        if not 1 <= videos_per_batch <= batch_size:
            raise ValueError(f"videos_per_batch must be in [1, batch_size={batch_size}], got {videos_per_batch}")
        self.groups: dict[int, list[int]] = {}
        for i, v in enumerate(video_of_sample):
            self.groups.setdefault(int(v), []).append(i)
        self.batch_size = batch_size
        self.shuffle = shuffle
        self.seed = seed
        self.min_batch_size = min_batch_size
        self.videos_per_batch = videos_per_batch
        self._num_replicas, self._rank = num_replicas, rank
        if num_replicas is not None and not 0 <= (rank or 0) < num_replicas:
            raise ValueError(f"rank must be in [0, num_replicas={num_replicas}), got {rank}")
        self.epoch = 0
        self.sampler = self  # where Lightning's fit loop calls set_epoch

    @property
    def num_replicas(self) -> int:
        return self._num_replicas if self._num_replicas is not None else process_group()[1]

    @property
    def rank(self) -> int:
        return self._rank if self._rank is not None else process_group()[0]

    def set_epoch(self, epoch: int) -> None:
        """Make the next ``iter()`` give epoch ``epoch``'s batches."""
        self.epoch = int(epoch)

    def _share(self) -> list[list[int]]:
        batches = self._batches()
        n = self.num_replicas
        return batches[self.rank : len(batches) - len(batches) % n : n]

    def _batches(self) -> list[list[int]]:
        rng = random.Random(self.seed + self.epoch)
        per_chunk = -(-self.batch_size // self.videos_per_batch)
        chunks = []
        for v in sorted(self.groups):
            idx = list(self.groups[v])
            if self.shuffle:
                rng.shuffle(idx)
            parts = [idx[i : i + per_chunk] for i in range(0, len(idx), per_chunk)]
            if len(parts) > 1 and len(parts[-1]) < self.min_batch_size:
                parts[-2].extend(parts.pop())
            chunks.extend(parts)
        if self.videos_per_batch == 1:
            batches = [c for c in chunks if len(c) >= self.min_batch_size]
        else:
            if self.shuffle:
                rng.shuffle(chunks)
            k = self.videos_per_batch
            batches = [sum(chunks[i : i + k], []) for i in range(0, len(chunks), k)]
            batches = [b for b in batches if len(b) >= self.min_batch_size]
        if self.shuffle:
            rng.shuffle(batches)
        return batches

    def __iter__(self) -> Iterator[list[int]]:
        # A generator: the epoch's batches are drawn at the first next(), not at iter(). Lightning makes the first
        # epoch's iterator before it calls set_epoch, which on a resume names a later epoch.
        batches = self._share()
        self.epoch += 1
        yield from batches

    def __len__(self) -> int:
        return len(self._share())

"""The LightningDataModule: videos -> cached keypoints -> object tracks -> PyG batches (both stages, evaluation)."""

from __future__ import annotations

import copy
import logging
from collections.abc import Mapping
from pathlib import Path

import lightning as L
import torch
from torch.utils.data import DataLoader

from ..data.tracks import (
    MIN_KEYPOINTS,
    ObjectTrack,
    SampleDataset,
    VideoBatchSampler,
    build_tracks,
    frame_offsets,
    frame_samples,
    process_group,
    sequence_samples,
)
from ..data.video import VideoDataset
from ..eval.protocol import evaluation_positions
from ..features.cache import FeatureCache
from ..sequence import ObjectSequence, collate

log = logging.getLogger(__name__)

SAMPLES = ("frames", "sequences")


def evaluation_items(tracks: list[ObjectTrack], seq_len: int | None = None) -> list[ObjectSequence]:
    """The paper's evaluation view over every valid frame of each object: the sequences of
    `airobject_pyg.eval.protocol.evaluation_positions` (query half, then reference half, in chunks of ``seq_len``
    frames; objects with fewer than 4 valid frames give none). Each item carries ``side``
    (`airobject_pyg.eval.protocol.QUERY` or ``REFERENCE``) besides ``obj`` and ``video``, and ``frame_key``: its
    frames' rows in a per-frame cache of the tracks (`frame_offsets`, `FrameFeatureCache`).
    """
    items = []
    for tr, offset in zip(tracks, frame_offsets(tracks)):
        for side, positions in evaluation_positions(len(tr.frames), seq_len):
            seq = tr.sequence(positions)
            seq.side = torch.tensor([side])
            seq.frame_key = torch.tensor([offset + p for p in positions])
            items.append(seq)
    return items


class VideoObjectDataModule(L.LightningDataModule):
    """Object sequences of a video dataset for training (stage 1: frames, stage 2: sequences) and evaluation.

    Args:
        name: The data config's name (part of the feature cache key).
        splits: Split name -> a callable that builds its `VideoDataset` (called on first use, so building the
            module is cheap and the built-in data is generated only when needed).
        backend: The keypoint backend (`airobject_pyg.features.KeypointBackend`).
        cache_dir: Root of the feature cache.
        builder: The object graph builder (`airobject_pyg.graphs.ObjectGraphBuilder`).
        batch_size: Samples per training batch.
        videos_per_batch: Videos a training batch draws from (`VideoBatchSampler`); 1 is the paper's batches.
        seq_len: Frames per training sequence (stage 2).
        dilation: Frames skipped between consecutive frames of a training window.
        stride: Start-to-start distance of training windows (default: windows do not overlap).
        min_keypoints: Object-frames with fewer keypoints are skipped (and counted).
        eval_seq_len: Frames per evaluation descriptor (`None`: one per half).
        eval_batch_size: Evaluation items per batch.
        num_workers: DataLoader workers.
        seed: Seed of the training batch order.
        sample: ``"frames"`` (stage 1) or ``"sequences"`` (stage 2): what the training loader draws; `sampling`
            gives a view with the other mode.
        bad_frames: What extraction does with an unreadable frame image (`FeatureCache`): ``"error"`` or ``"skip"``.
        crops: The crop embedder (`airobject_pyg.features.CropEmbedder`) whose embeddings the cache stores beside the
            keypoints, or None.
        cache_names: Split -> the data name its feature cache is kept under, where it is not ``name`` (stage 0
            validates on the main data's val split: its cache is the main data's, extracted once for both stages).
    """

    def __init__(
        self,
        name: str,
        splits: Mapping,
        backend,
        cache_dir: str | Path,
        builder,
        batch_size: int = 16,
        videos_per_batch: int = 1,
        seq_len: int = 4,
        dilation: int = 0,
        stride: int | None = None,
        min_keypoints: int = MIN_KEYPOINTS,
        eval_seq_len: int | None = None,
        eval_batch_size: int = 32,
        num_workers: int = 0,
        seed: int = 0,
        sample: str = "frames",
        bad_frames: str = "error",
        crops=None,
        cache_names: Mapping[str, str] | None = None,
    ):
        super().__init__()
        self.crops = crops
        self.cache_names = dict(cache_names or {})
        self.bad_frames = bad_frames
        self.name = name
        self.split_factories = dict(splits)
        self.backend = backend
        self.cache_dir = Path(cache_dir)
        self.builder = builder
        self.batch_size = batch_size
        self.videos_per_batch = videos_per_batch
        self.seq_len = seq_len
        self.dilation = dilation
        self.stride = stride
        self.min_keypoints = min_keypoints
        self.eval_seq_len = eval_seq_len
        self.eval_batch_size = eval_batch_size
        self.num_workers = num_workers
        self.seed = seed
        self.sample = sample
        self._datasets: dict[str, VideoDataset] = {}
        self.tracks: dict[str, list[ObjectTrack]] = {}

    def sampling(self, sample: str) -> VideoObjectDataModule:
        """This DataModule with a training loader that draws ``sample`` (``"frames"``: stage 1, ``"sequences"``:
        stage 2): a shallow copy sharing the readers and the tracks built so far."""
        if sample not in SAMPLES:
            raise ValueError(f"sample must be one of {SAMPLES}, got {sample!r}")
        view = copy.copy(self)
        view.sample = sample
        return view

    @property
    def frame_cache_dir(self) -> Path:
        """Where frozen frame models' per-frame outputs for these tracks are kept (`FrameFeatureCache.load_or_build`):
        beside the feature cache, keyed by the model's and the tracks' content."""
        return self.cache_dir / "frame_outputs"

    def has_split(self, split: str) -> bool:
        return self.split_factories.get(split) is not None

    def dataset(self, split: str) -> VideoDataset:
        """The reader of a split (generating the built-in data on first use)."""
        if not self.has_split(split):
            raise KeyError(f"data '{self.name}' has no '{split}' split; it has {sorted(self.split_factories)}")
        if split not in self._datasets:
            self._datasets[split] = self.split_factories[split]()
        return self._datasets[split]

    def cache(self, split: str) -> FeatureCache:
        return FeatureCache.for_dataset(
            self.cache_dir,
            self.backend,
            self.cache_names.get(split, self.name),
            self.dataset(split),
            bad_frames=self.bad_frames,
            crops=self.crops,
        )

    def prepare_data(self) -> None:
        """Generate (built-in data) and extract keypoints for every split; resumes, and skips what is cached."""
        for split in self.split_factories:
            if self.has_split(split):
                self.cache(split).extract(self.dataset(split))

    def load_tracks(self, split: str) -> list[ObjectTrack]:
        """Object tracks of a split, built once from the feature cache."""
        if split not in self.tracks:
            dataset, cache = self.dataset(split), self.cache(split)
            cache.extract(dataset)
            tracks, stats = build_tracks([cache.load(n) for n in dataset.names()], self.builder, self.min_keypoints)
            log.info("%s/%s: %s", self.name, split, stats.summary())
            if not tracks:
                raise ValueError(f"data '{self.name}' split '{split}' has no object with a valid frame")
            self.tracks[split] = tracks
        return self.tracks[split]

    def setup(self, stage: str | None = None) -> None:
        if stage in (None, "fit"):
            self.load_tracks("train")
            if self.has_split("val"):
                self.load_tracks("val")
        if stage in (None, "test"):
            self.load_tracks("test")

    def train_dataset(self) -> SampleDataset:
        tracks = self.load_tracks("train")
        if self.sample == "frames":
            samples = frame_samples(tracks)
        elif self.sample == "sequences":
            samples = sequence_samples(tracks, self.seq_len, self.dilation, self.stride)
        else:
            raise ValueError(f"sample must be 'frames' or 'sequences', got {self.sample!r}")
        return SampleDataset(tracks, samples)

    def train_dataloader(self) -> DataLoader:
        ds = self.train_dataset()
        videos = [ds.tracks[s.track].video for s in ds.samples]
        sampler = VideoBatchSampler(
            videos, self.batch_size, shuffle=True, seed=self.seed, videos_per_batch=self.videos_per_batch
        )
        return DataLoader(ds, batch_sampler=sampler, collate_fn=collate, num_workers=self.num_workers)

    def eval_dataloader(self, split: str, seq_len: int | None = None, shard: bool = False) -> DataLoader:
        """Query and reference items of a split (see `evaluation_items`), in a fixed order.

        With ``shard`` and a ``torch.distributed`` process group, each process takes every world-size-th item
        from its rank on (disjoint shares, no padding): validation's `ProtocolMetric` gathers them back whole.
        """
        tracks = self.load_tracks(split)
        items = evaluation_items(tracks, seq_len)
        evaluated = sum(bool(evaluation_positions(len(tr.frames))) for tr in tracks)
        log.info(
            "%s/%s evaluation: %d of %d objects; %d skipped with fewer than 4 valid frames (2 per half)",
            self.name,
            split,
            evaluated,
            len(tracks),
            len(tracks) - evaluated,
        )
        if not items:
            longest = max(len(tr.frames) for tr in tracks)
            raise ValueError(
                f"data '{self.name}' split '{split}': nothing to evaluate. The protocol needs objects with at least 4 "
                f"valid frames (2 per half), and none of its {len(tracks)} objects has them (the longest has "
                f"{longest}; a frame is valid with at least {self.min_keypoints} keypoints inside the mask)"
            )
        if shard:
            rank, world = process_group()
            if len(items) < world:  # a process without items would leave the others waiting in the gather
                raise ValueError(f"split '{split}' has {len(items)} evaluation items for {world} processes")
            items = items[rank::world]
        return DataLoader(items, batch_size=self.eval_batch_size, shuffle=False, collate_fn=collate)

    def val_dataloader(self) -> DataLoader:
        return self.eval_dataloader("val", self.eval_seq_len, shard=True)

    def test_dataloader(self) -> DataLoader:
        return self.eval_dataloader("test", self.eval_seq_len)

"""Stage 2 from cached stage-1 features: the frozen frame model's per-frame outputs, computed once per run.

With the graph encoder frozen (and in eval mode: BatchNorm uses its running averages, attention stays inside each
frame's graph), a frame's node features depend on that frame's keypoints only. The temporal encoders that pool per
frame before anything else (`PooledEncoder`: `TCN`, `SLP`, `MeanOfFrames`, `FrameSeqNet`; and `ConcatSLPSeqNet`,
made of two of them) need only, per frame, the sum of its nodes' ``x_s``, its node count and its descriptor
(`FrameStats`, `TemporalEncoder.from_frame_stats`). So those are computed once for every frame of every training
track, and each stage-2 step gathers its sequences' rows instead of re-running the encoder. The same rows describe
evaluation items of any length (`airobject_pyg.inference.Describer` with a ``frame_cache``): stage 2's validation
passes and an evaluation's sequence lengths run the frame model once.

`FrameFeatureCache.load_or_build` keeps them on disk, keyed by the content of the frame model (its weights) and of
the tracks (every tensor of every frame graph), so that the runs over one stage-1 model (the temporal ablations of
a seed, and their evaluations) compute them once.
"""

from __future__ import annotations

import hashlib
import logging
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import torch
from torch import Tensor, nn

from ..data.tracks import ObjectTrack
from ..inference import Describer, reads_frame_stats
from ..io import atomic_write
from ..nn.encoder import inference_autocast
from ..nn.temporal.stats import FrameStats, frame_stats
from ..sequence import collate, make_sequence

log = logging.getLogger(__name__)

FORMAT = 1
"""Version of the cached file's content; part of its key."""


def _update(digest, tensor: Tensor) -> None:
    tensor = tensor.detach().cpu().contiguous()
    digest.update(f"{tensor.dtype}{tuple(tensor.shape)}".encode())
    if tensor.numel():
        digest.update(tensor.reshape(-1).view(torch.uint8).numpy())


def module_digest(module: nn.Module) -> str:
    """A key of a network's content: its class and every tensor of its state (weights and buffers)."""
    digest = hashlib.blake2b(type(module).__qualname__.encode(), digest_size=12)
    for name, tensor in module.state_dict().items():
        digest.update(name.encode())
        _update(digest, tensor)
    return digest.hexdigest()


def tracks_digest(tracks: Sequence[ObjectTrack]) -> str:
    """A key of the frames of some tracks, in order: every tensor attribute of every frame graph (keypoints,
    descriptors, edges, object-level embeddings), so that other features, graphs or frames give another key."""
    digest = hashlib.blake2b(digest_size=12)
    for tr in tracks:
        digest.update(f"track{len(tr.graphs)}".encode())
        for graph in tr.graphs:
            for key in sorted(graph.keys()):
                if isinstance(graph[key], Tensor):
                    digest.update(key.encode())
                    _update(digest, graph[key])
    return digest.hexdigest()


@dataclass
class FrameFeatureCache:
    """Per-frame outputs of a frozen frame model, one row per frame of every track (`frame_offsets` order).

    Attributes:
        sums: ``[K, D_o]`` sum of the frame's nodes' structural features ``x_s`` (``[K, 0]`` for frame models
            without node features, e.g. NetVLAD).
        counts: ``[K]`` the frame's node count.
        descriptors: ``[K, D]`` the frame model's unit descriptor of the frame (the 2D baseline).
    """

    sums: Tensor
    counts: Tensor
    descriptors: Tensor

    def to(self, device: torch.device | str) -> FrameFeatureCache:
        return FrameFeatureCache(self.sums.to(device), self.counts.to(device), self.descriptors.to(device))

    def stats(self, rows: Tensor) -> FrameStats:
        """The `FrameStats` of some frames (``rows``: their indices, e.g. a batch's ``frame_key``)."""
        return FrameStats(self.sums[rows], self.counts[rows], self.descriptors[rows])

    def __len__(self) -> int:
        return int(self.counts.numel())

    @classmethod
    @torch.no_grad()
    def build(
        cls,
        frame_model: nn.Module,
        tracks: Sequence[ObjectTrack],
        batch_size: int = 64,
        device: str = "cpu",
        bf16: bool = False,
    ) -> FrameFeatureCache:
        """Run the frozen frame model once over every frame of ``tracks``, ``batch_size`` frames per pass (under bf16
        autocast with ``bf16``, as `Describer` runs it; the rows are stored in float32)."""
        if frame_model.training:
            raise ValueError("FrameFeatureCache.build needs the frame model in eval mode (frozen BatchNorm)")
        graphs = [g for tr in tracks for g in tr.graphs]
        sums, counts, descriptors = [], [], []
        for start in range(0, len(graphs), batch_size):
            part = graphs[start : start + batch_size]
            batch = collate([make_sequence([g], obj=0, video=0) for g in part]).to(device)
            with inference_autocast(bf16, torch.device(device).type):
                out = frame_model(batch)
                stats = frame_stats(batch, out.nodes, out.descriptors)
            sums.append(stats.sums.float() if stats.sums is not None else out.descriptors.new_zeros(len(stats), 0))
            counts.append(stats.counts)
            descriptors.append(out.descriptors.float())
        if not graphs:
            raise ValueError("FrameFeatureCache.build got no frame")
        return cls(torch.cat(sums), torch.cat(counts), torch.cat(descriptors))

    @classmethod
    def load_or_build(
        cls,
        frame_model: nn.Module,
        tracks: Sequence[ObjectTrack],
        cache_dir: str | Path | None,
        device: str = "cpu",
        bf16: bool = False,
    ) -> FrameFeatureCache:
        """`build`, kept in ``<cache_dir>/<model key>-<tracks key>.pt`` (`module_digest`, `tracks_digest`; written
        atomically) and read from there when present; ``cache_dir`` None: built, not kept. A file that cannot be read
        or does not fit the tracks is built again."""
        if cache_dir is None:
            return cls.build(frame_model, tracks, device=device, bf16=bf16)
        key = f"{module_digest(frame_model)}-{tracks_digest(tracks)}-{'bf16' if bf16 else 'fp32'}-v{FORMAT}"
        path = Path(cache_dir) / f"{key}.pt"
        frames = sum(len(tr.graphs) for tr in tracks)
        if path.is_file():
            try:
                rows = torch.load(path, map_location="cpu", weights_only=True)
                found = cls(rows["sums"], rows["counts"], rows["descriptors"])
                if len(found) == frames:
                    log.info("frame outputs of %d frames from %s", frames, path)
                    return found.to(device)
                log.warning("%s holds %d frames, the tracks %d: built again", path, len(found), frames)
            except (OSError, RuntimeError, KeyError, EOFError) as err:
                log.warning("%s cannot be read (%s): built again", path, err)
        built = cls.build(frame_model, tracks, device=device, bf16=bf16)
        rows = {"sums": built.sums.cpu(), "counts": built.counts.cpu(), "descriptors": built.descriptors.cpu()}
        atomic_write(path, lambda f: torch.save(rows, f))
        log.info("frame outputs of %d frames kept in %s", frames, path)
        return built


def cached_describer(
    describer: Describer, tracks: Sequence[ObjectTrack], cache_dir: str | Path | None, device: str = "cpu"
) -> Describer:
    """``describer`` reading its frame model's outputs for ``tracks`` (`FrameFeatureCache.load_or_build`, under its
    own bf16 setting) instead of running the model for every batch; unchanged when its temporal encoder reads
    every node (`reads_frame_stats`)."""
    if not reads_frame_stats(describer.temporal):
        return describer
    cache = FrameFeatureCache.load_or_build(describer.frame_model, tracks, cache_dir, device, describer.bf16)
    return describer.with_frame_cache(cache)

"""Stage 2 from cached stage-1 features: the frozen frame model's per-frame outputs, computed once per run.

With the graph encoder frozen (and in eval mode: BatchNorm uses its running averages, attention stays inside each
frame's graph), a frame's node features depend on that frame's keypoints only. The temporal encoders that pool per
frame before anything else (`PooledEncoder`: `TCN`, `SLP`, `MeanOfFrames`, `FrameSeqNet`) need only, per frame, the
sum of its nodes' ``x_s``, its node count and its descriptor (`FrameStats`, `TemporalEncoder.from_frame_stats`). So
those are computed once for every frame of every training track, and each stage-2 step gathers its sequences' rows
instead of re-running the encoder.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import torch
from torch import Tensor, nn

from ..data.tracks import ObjectTrack
from ..nn.temporal.stats import FrameStats, frame_stats
from ..sequence import collate, make_sequence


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

    @classmethod
    @torch.no_grad()
    def build(
        cls, frame_model: nn.Module, tracks: Sequence[ObjectTrack], batch_size: int = 64, device: str = "cpu"
    ) -> FrameFeatureCache:
        """Run the frozen frame model once over every frame of ``tracks``, ``batch_size`` frames per pass."""
        if frame_model.training:
            raise ValueError("FrameFeatureCache.build needs the frame model in eval mode (frozen BatchNorm)")
        graphs = [g for tr in tracks for g in tr.graphs]
        sums, counts, descriptors = [], [], []
        for start in range(0, len(graphs), batch_size):
            part = graphs[start : start + batch_size]
            batch = collate([make_sequence([g], obj=0, video=0) for g in part]).to(device)
            out = frame_model(batch)
            stats = frame_stats(batch, out.nodes, out.descriptors)
            sums.append(stats.sums if stats.sums is not None else out.descriptors.new_zeros(len(stats), 0))
            counts.append(stats.counts)
            descriptors.append(out.descriptors)
        if not graphs:
            raise ValueError("FrameFeatureCache.build got no frame")
        return cls(torch.cat(sums), torch.cat(counts), torch.cat(descriptors))

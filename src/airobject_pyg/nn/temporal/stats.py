"""Per-frame statistics: what a frame contributes to the pooled temporal encoders (`PooledEncoder`).

One frame's row is computed the same way wherever it comes from, by `frame_stats`: from the nodes of a batch of
sequences (`PooledEncoder.forward`), once per training frame for cached stage 2 (`FrameFeatureCache`,
`airobject_pyg.lightning.frame_cache`), or one frame at a time for a tracker. A frozen frame model in eval mode
gives a frame the same outputs whatever else is in its batch (its graph attention stays inside the frame's graph),
so the rows agree, and so do the descriptors read from them.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import Tensor
from torch_geometric.data import Batch
from torch_geometric.utils import scatter

from airobject_pyg.nn.node_features import NodeFeatures
from airobject_pyg.sequence import total_frames


@dataclass(frozen=True)
class FrameStats:
    """Statistics of ``F`` frames, one row per frame; a field an encoder does not read may be None.

    Attributes:
        sums: ``[F, D_o]`` sum of the frame's nodes' structural features ``x_s`` (``[F, 0]`` or None for frame
            models without node features, e.g. NetVLAD).
        counts: ``[F]`` the frame's node count.
        descriptors: ``[F, D]`` the frame model's unit descriptor of the frame (the 2D baseline's, NetVLAD's).
        keypoints: ``[F, D_p]`` sum of the frame's L2-normalised keypoint descriptors (the untrained floor's).
    """

    sums: Tensor | None
    counts: Tensor
    descriptors: Tensor | None = None
    keypoints: Tensor | None = None

    def __len__(self) -> int:
        return int(self.counts.numel())

    def __getitem__(self, rows: int | slice | Tensor) -> FrameStats:
        """Some of the rows, e.g. one object's of a frame's statistics (an int gives a 1-row `FrameStats`)."""
        if isinstance(rows, int):
            rows = slice(rows, rows + 1 or None)

        def pick(value: Tensor | None) -> Tensor | None:
            return None if value is None else value[rows]

        return FrameStats(pick(self.sums), self.counts[rows], pick(self.descriptors), pick(self.keypoints))

    @classmethod
    def cat(cls, parts: Sequence[FrameStats]) -> FrameStats:
        """The rows of ``parts``, in order (a field is None when it is None in any part)."""

        def join(name: str) -> Tensor | None:
            values = [getattr(p, name) for p in parts]
            return None if any(v is None for v in values) else torch.cat(values)

        return cls(join("sums"), torch.cat([p.counts for p in parts]), join("descriptors"), join("keypoints"))


def frame_stats(
    batch: Batch,
    feats: NodeFeatures | None = None,
    frame_descriptors: Tensor | None = None,
    keypoints: bool = False,
) -> FrameStats:
    """The statistics of every frame of a batch of sequences.

    Args:
        batch: A `Batch` of `ObjectSequence` objects (``batch.frame``: the frame of each node, ``batch.x``: the
            keypoint descriptors).
        feats: The frame model's node features (None: no ``sums``).
        frame_descriptors: The frame model's descriptor of each frame ``[F, D]``, passed through.
        keypoints: Also sum each frame's L2-normalised keypoint descriptors (in float32).

    Returns:
        `FrameStats` with ``F = total_frames(batch)`` rows.
    """
    frames = total_frames(batch)
    sums = None if feats is None else scatter(feats.x_s, batch.frame, dim=0, dim_size=frames, reduce="sum")
    units = None
    if keypoints:
        units = scatter(F.normalize(batch.x.float(), dim=1), batch.frame, dim=0, dim_size=frames, reduce="sum")
    return FrameStats(sums, torch.bincount(batch.frame, minlength=frames), frame_descriptors, units)

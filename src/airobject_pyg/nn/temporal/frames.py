"""Temporal encoders built on per-frame pooling: SLP, the 3D baseline, and the SLP & SeqNet concatenation."""

from __future__ import annotations

from typing import ClassVar

import torch
import torch.nn.functional as F
from torch import Tensor, nn
from torch_geometric.data import Batch

from airobject_pyg.nn.baselines import SeqNet
from airobject_pyg.nn.node_features import NodeFeatures
from airobject_pyg.nn.temporal.base import TemporalEncoder
from airobject_pyg.nn.temporal.pooled import PooledEncoder
from airobject_pyg.nn.temporal.stats import FrameStats


class SLP(PooledEncoder):
    """Single-layer perceptron ablation (paper Table 5): per-frame sum, one shared Linear+ReLU, mean over frames.

    Each frame is pooled the way the 2D head pools it (sum of its nodes' ``x_s``), mapped by one Linear+ReLU shared
    by all frames, and the sequence descriptor is the L2-normalised mean over its frames. Unlike the TCN every
    frame weighs the same, whatever its keypoint count. (A Linear on the mean of all nodes would be the TCN itself.)

    Args:
        d_o: Node feature and descriptor width ``D_o``.

    Shapes:
        - feats.x_s: ``[N, D_o]``; feats.x_l: ``[N, D_o]`` (unused).
        - output: ``[B, D_o]``, unit rows (a zero row if the ReLU kills every unit of every frame).
    """

    def __init__(self, d_o: int = 2048) -> None:
        super().__init__(d_o, d_o)
        self.lin = nn.Linear(d_o, d_o)

    def frame_terms(self, stats: FrameStats) -> tuple[Tensor, Tensor]:
        """``relu(lin(sum of the frame's x_s))``, weight 1 per frame."""
        hidden = torch.relu(self.lin(stats.sums))
        return hidden, torch.ones_like(stats.counts, dtype=hidden.dtype)

    def read(self, mean: Tensor) -> Tensor:
        return F.normalize(mean, dim=1)


class MeanOfFrames(PooledEncoder):
    """The 3D baseline: mean of a sequence's 2D-baseline descriptors, re-normalised.

    The authors averaged the unit frame descriptors and left the mean as it was; we L2-normalise it, because the
    evaluation's cosine is a plain dot product of unit vectors and its thresholds assume values in [-1, 1]. The
    paper's 3D-baseline numbers were therefore computed on slightly different scores. No learnable parameters; the
    node features are not read.

    Args:
        d_o: Width ``D_o`` of the frame descriptors (checked, and the output width).

    Shapes:
        - frame_descriptors: ``[F, D_o]``.
        - output: ``[B, D_o]``, unit rows.
    """

    uses_frame_descriptors: ClassVar[bool] = True
    uses_node_features: ClassVar[bool] = False

    def __init__(self, d_o: int = 2048) -> None:
        super().__init__(d_o, d_o)

    def frame_terms(self, stats: FrameStats) -> tuple[Tensor, Tensor]:
        """The frame descriptor, weight 1 per frame."""
        return stats.descriptors, torch.ones_like(stats.counts, dtype=stats.descriptors.dtype)

    def read(self, mean: Tensor) -> Tensor:
        return F.normalize(mean, dim=1)


class ConcatSLPSeqNet(TemporalEncoder):
    """Normalised concatenation of the SLP descriptor and a SeqNet over the 2D-baseline descriptors (Table 5).

    The SLP branch reads the node features; the SeqNet branch reads the sequence of frame descriptors of a frozen
    stage-1 `FrameHead` (``frame_descriptors``). Both are unit vectors, so after the final L2 each contributes
    half of the cosine. Both branches read per-frame statistics only (the SLP a frame's sum of ``x_s``, SeqNet its
    descriptor), so it trains from cached stage-1 outputs too (``supports_frame_sums``).

    Args:
        d_o: Node feature and frame descriptor width ``D_o``.
        seqnet_dim: SeqNet output width.
        seq_kernel: SeqNet temporal filter length; 1 (the default) accepts sequences of any length, a longer filter
            needs at least that many frames per sequence.

    Shapes:
        - feats.x_s: ``[N, D_o]``; frame_descriptors: ``[F, D_o]``.
        - output: ``[B, D_o + seqnet_dim]``, unit rows.
    """

    uses_frame_descriptors: ClassVar[bool] = True
    supports_frame_sums: ClassVar[bool] = True

    def __init__(self, d_o: int = 2048, seqnet_dim: int = 4096, seq_kernel: int = 1) -> None:
        super().__init__(d_o, d_o + seqnet_dim)
        self.slp = SLP(d_o)
        self.seqnet = SeqNet(d_o, seqnet_dim, kernel=seq_kernel)

    @property
    def min_frames(self) -> int:
        return self.seqnet.kernel

    def forward(self, feats: NodeFeatures, batch: Batch, frame_descriptors: Tensor | None = None) -> Tensor:
        """The SLP descriptor and SeqNet over the frame descriptors, concatenated, L2: ``[B, D_o + seqnet_dim]``
        (`TemporalEncoder.forward`)."""
        self.check_inputs(feats, batch, frame_descriptors)
        slp = self.slp(feats, batch)
        seq = self.seqnet(frame_descriptors, torch.as_tensor(batch.num_frames, device=frame_descriptors.device))
        return F.normalize(torch.cat([slp, seq], dim=1), dim=1)

    def from_frame_stats(self, stats: FrameStats, sequence: Tensor, num_sequences: int) -> Tensor:
        """The SLP's pooled descriptor and SeqNet over the rows' frame descriptors, concatenated, L2
        (`TemporalEncoder.from_frame_stats`)."""
        slp = self.slp.from_frame_stats(stats, sequence, num_sequences)
        seq = self.seqnet(stats.descriptors, torch.bincount(sequence, minlength=num_sequences))
        return F.normalize(torch.cat([slp, seq], dim=1), dim=1)

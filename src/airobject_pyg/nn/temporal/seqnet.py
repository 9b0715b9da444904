"""The SeqNet baseline's temporal encoder: SeqNet over the frozen stage-1 NetVLAD descriptors of each frame."""

from __future__ import annotations

from typing import ClassVar

import torch
import torch.nn.functional as F
from torch import Tensor

from airobject_pyg.nn.baselines import SeqNet
from airobject_pyg.nn.temporal.pooled import PooledEncoder
from airobject_pyg.nn.temporal.stats import FrameStats


class FrameSeqNet(PooledEncoder):
    """SeqNet (Garg & Milford 2021) over each sequence's NetVLAD frame descriptors (the paper's SeqNet baseline).

    NetVLAD has no node features: ``feats`` is not read, the frame descriptors ``[F, num_clusters * d_p]`` are.
    With ``kernel=1`` (the paper's) SeqNet is the mean over frames of ``W d_t + b``, L2; a Linear map commutes with
    the mean, so it pools: the state is the running sum of the frame descriptors, read out as
    ``normalize(W mean + b)`` (`PooledEncoder`). A longer temporal filter reads windows of ``kernel`` consecutive
    frames (`SeqNet`): it does not stream (``streams`` is false), batch and cached stage 2 still agree.

    Args:
        d_p: Keypoint descriptor width of the NetVLAD backbone.
        num_clusters: NetVLAD clusters (the frame descriptors have ``num_clusters * d_p`` dims).
        out_dim: SeqNet output width (4096 in the paper).
        kernel: Temporal filter length (1: any sequence length).
    """

    uses_frame_descriptors: ClassVar[bool] = True
    uses_node_features: ClassVar[bool] = False

    def __init__(self, d_p: int, num_clusters: int = 32, out_dim: int = 4096, kernel: int = 1):
        super().__init__(d_p * num_clusters, out_dim)
        self.seqnet = SeqNet(self.d_o, out_dim, kernel=kernel)

    @property
    def streams(self) -> bool:
        return self.seqnet.kernel == 1

    @property
    def min_frames(self) -> int:
        return self.seqnet.kernel

    def frame_terms(self, stats: FrameStats) -> tuple[Tensor, Tensor]:
        """The frame descriptor, weight 1 per frame (``kernel=1`` only)."""
        self._check_streams()
        return stats.descriptors, torch.ones_like(stats.counts, dtype=stats.descriptors.dtype)

    def read(self, mean: Tensor) -> Tensor:
        """``normalize(W mean + b)``, SeqNet's kernel-1 convolution of the mean frame descriptor."""
        conv = self.seqnet.conv
        return F.normalize(F.linear(mean, conv.weight[:, :, 0], conv.bias), dim=1)

    def from_frame_stats(self, stats: FrameStats, sequence: Tensor, num_sequences: int) -> Tensor:
        if self.streams:
            return super().from_frame_stats(stats, sequence, num_sequences)
        return self.seqnet(stats.descriptors, torch.bincount(sequence, minlength=num_sequences))

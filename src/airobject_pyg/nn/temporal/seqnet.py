"""The SeqNet baseline's temporal encoder: SeqNet over the frozen stage-1 NetVLAD descriptors of each frame."""

from __future__ import annotations

from typing import ClassVar

import torch
from torch import Tensor
from torch_geometric.data import Batch

from airobject_pyg.nn.baselines import SeqNet
from airobject_pyg.nn.node_features import NodeFeatures
from airobject_pyg.nn.temporal.base import TemporalEncoder, check_batch, check_frame_tensor


class FrameSeqNet(TemporalEncoder):
    """SeqNet (Garg & Milford 2021) over each sequence's NetVLAD frame descriptors (the paper's SeqNet baseline).

    NetVLAD has no node features: ``feats`` is not read, the frame descriptors ``[F, num_clusters * d_p]`` are.

    Args:
        d_p: Keypoint descriptor width of the NetVLAD backbone.
        num_clusters: NetVLAD clusters (the frame descriptors have ``num_clusters * d_p`` dims).
        out_dim: SeqNet output width (4096 in the paper).
        kernel: Temporal filter length (1: any sequence length).
    """

    uses_frame_descriptors: ClassVar[bool] = True
    supports_frame_sums = True

    def __init__(self, d_p: int, num_clusters: int = 32, out_dim: int = 4096, kernel: int = 1):
        super().__init__(d_p * num_clusters, out_dim)
        self.seqnet = SeqNet(self.d_o, out_dim, kernel=kernel)

    def from_frame_sums(
        self, sums: Tensor, counts: Tensor, frame_descriptors: Tensor, sequence: Tensor, num_sequences: int
    ) -> Tensor:
        # SeqNet reads the frame descriptors only; ``sequence`` is sorted (frames grouped sequence by sequence).
        return self.seqnet(frame_descriptors, torch.bincount(sequence, minlength=num_sequences))

    def forward(self, feats: NodeFeatures | None, batch: Batch, frame_descriptors: Tensor | None = None) -> Tensor:
        check_batch(batch, type(self).__name__)
        check_frame_tensor(frame_descriptors, "frame_descriptors", batch, self.d_o, type(self).__name__)
        return self.seqnet(frame_descriptors, torch.as_tensor(batch.num_frames, device=frame_descriptors.device))

"""Temporal encoders: one unit descriptor per object sequence from the node features of all its frames.

Every encoder is called as ``encoder(feats, batch, frame_descriptors=None) -> [B, encoder.out_dim]``; those with
``uses_frame_descriptors`` need the frozen stage-1 `FrameHead` descriptors ``[F, D_o]`` of the batch's frames.
"""

from airobject_pyg.nn.temporal.attention import AttentionTCN
from airobject_pyg.nn.temporal.base import TemporalEncoder
from airobject_pyg.nn.temporal.frames import SLP, ConcatSLPSeqNet, MeanOfFrames
from airobject_pyg.nn.temporal.gat import TemporalGAT, temporal_knn_edges
from airobject_pyg.nn.temporal.seqnet import FrameSeqNet
from airobject_pyg.nn.temporal.tcn import TCN, UniqueFeaturesTCN

__all__ = [
    "SLP",
    "TCN",
    "AttentionTCN",
    "ConcatSLPSeqNet",
    "FrameSeqNet",
    "MeanOfFrames",
    "TemporalEncoder",
    "TemporalGAT",
    "UniqueFeaturesTCN",
    "temporal_knn_edges",
]

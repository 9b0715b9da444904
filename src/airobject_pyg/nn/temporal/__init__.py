"""Temporal encoders: one unit descriptor per object sequence from the node features of all its frames.

Every encoder is called as ``encoder(feats, batch, frame_descriptors=None) -> [B, encoder.out_dim]``; those with
``uses_frame_descriptors`` need the frozen stage-1 `FrameHead` descriptors ``[F, D_o]`` of the batch's frames.
Those that pool per frame first (`PooledEncoder`: `TCN`, `SLP`, `MeanOfFrames`, `FrameSeqNet`, the floor
`MeanDescriptor`) state their pooling once, as per-frame terms of a state (`pooled`), over per-frame statistics
(`FrameStats`, `frame_stats`), for batches, cached stage 2 and streaming alike.
"""

from airobject_pyg.nn.temporal.attention import AttentionTCN
from airobject_pyg.nn.temporal.base import TemporalEncoder
from airobject_pyg.nn.temporal.floor import MeanDescriptor
from airobject_pyg.nn.temporal.frames import SLP, ConcatSLPSeqNet, MeanOfFrames
from airobject_pyg.nn.temporal.gat import TemporalGAT, temporal_knn_edges
from airobject_pyg.nn.temporal.pooled import PooledEncoder
from airobject_pyg.nn.temporal.seqnet import FrameSeqNet
from airobject_pyg.nn.temporal.stats import FrameStats, frame_stats
from airobject_pyg.nn.temporal.tcn import TCN, UniqueFeaturesTCN

__all__ = [
    "SLP",
    "TCN",
    "AttentionTCN",
    "ConcatSLPSeqNet",
    "FrameSeqNet",
    "FrameStats",
    "MeanDescriptor",
    "MeanOfFrames",
    "PooledEncoder",
    "TemporalEncoder",
    "TemporalGAT",
    "UniqueFeaturesTCN",
    "frame_stats",
    "temporal_knn_edges",
]

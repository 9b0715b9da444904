"""The pooled kernel-1 TCN (AirObject's temporal encoder) and its unique-features ablation (paper Table 4)."""

from __future__ import annotations

from typing import ClassVar

import torch
import torch.nn.functional as F
from torch import Tensor, nn
from torch_geometric.data import Batch
from torch_geometric.utils import scatter

from airobject_pyg.nn.node_features import NodeFeatures
from airobject_pyg.nn.temporal.base import TemporalEncoder, num_sequences
from airobject_pyg.nn.temporal.pooled import PooledEncoder
from airobject_pyg.nn.temporal.stats import FrameStats


class TCN(PooledEncoder):
    """The AirObject temporal encoder: kernel-1 Conv1d over the ``N_s`` nodes of a sequence, mean, L2.

    A kernel-1 convolution is the same affine map ``W x + b`` at every node, so the mean over nodes commutes with
    it: ``mean_i(W x_i + b) == W mean_i(x_i) + b``. The module therefore averages ``x_s`` over each sequence's
    nodes first and applies the map once per sequence (docs/METHOD.md 1.6), the same function at a fraction of the
    cost; an object's state (`PooledEncoder`) is the sum of its frames' ``x_s`` sums and its node count. Nodes of
    every frame count, so frames with more keypoints weigh more. The weights are kept as an
    ``nn.Conv1d(d_o, d_o, 1)`` (``conv.weight [D_o, D_o, 1]``, ``conv.bias [D_o]``), so a state dict of the
    authors' per-node convolution loads unchanged.

    The bias starts at zero: the structural features are small, non-negative products, so their mean is tiny
    next to a default-initialised bias, and every untrained descriptor would be ``normalize(b)`` (all cosines 1),
    a collapse that training at the paper's learning rate escapes only slowly.

    ``normalize_frames=True`` (beyond the paper; the real-video recipe's choice, docs/METHOD.md 5) maps each
    frame's *sum* of ``x_s`` (the 2D head's pooling) by the same ``W x + b``, L2-normalises it, and averages the
    frames: every frame weighs the same, and the bias keeps its share on objects with few keypoints. Started from
    the 2D head (weight and bias) it is exactly the 3D baseline, which stage 2 then trains. Node-weighted pooling
    lost to the 3D baseline on the held-out DAVIS-2017 videos, whose objects have about ten times smaller frame
    sums than the training videos' (the head's bias is then 30% of ``W s`` there, 3-4% on the validation videos).

    Args:
        d_o: Node feature and descriptor width ``D_o``.
        normalize_frames: Pool per frame and L2 each frame before the mean over frames (see above).

    Shapes:
        - feats.x_s: ``[N, D_o]``; feats.x_l: ``[N, D_o]`` (unused).
        - output: ``[B, D_o]``, unit rows.
    """

    def __init__(self, d_o: int = 2048, normalize_frames: bool = False) -> None:
        super().__init__(d_o, d_o)
        self.normalize_frames = bool(normalize_frames)
        self.conv = nn.Conv1d(d_o, d_o, kernel_size=1)
        self.reset_parameters()

    def _map(self, x: Tensor) -> Tensor:
        return F.linear(x, self.conv.weight[:, :, 0], self.conv.bias)

    def frame_units(self, sums: Tensor) -> Tensor:
        """``normalize_frames``' per-frame terms: ``[F, D_o]`` frame sums of ``x_s`` -> unit rows of ``W s + b``."""
        return F.normalize(self._map(sums), dim=1)

    def frame_terms(self, stats: FrameStats) -> tuple[Tensor, Tensor]:
        """The frame's sum of ``x_s`` weighted by its node count (the mean over all nodes), or with
        ``normalize_frames`` its unit term `frame_units` (weight 1: the mean over frames)."""
        if self.normalize_frames:
            units = self.frame_units(stats.sums)
            return units, torch.ones_like(stats.counts, dtype=units.dtype)
        return stats.sums, stats.counts

    def read(self, mean: Tensor) -> Tensor:
        """``normalize(W mean + b)`` (the mean over nodes), or with ``normalize_frames`` ``normalize(mean)``."""
        return F.normalize(mean if self.normalize_frames else self._map(mean), dim=1)

    def reset_parameters(self) -> None:
        """Default (Kaiming-uniform) weights, zero bias."""
        self.conv.reset_parameters()
        nn.init.zeros_(self.conv.bias)

    @torch.no_grad()
    def init_from_head(self, head: nn.Module) -> bool:
        """Take the map of a trained `FrameHead` (``head.lin``, ``D_o -> D_o``), with a zero bias or the head's.

        The pooled TCN then equals the 2D head applied to the mean of all the sequence's nodes: a node-weighted
        3D baseline (the head's bias is dropped: next to ``W`` applied to a node *mean* it would dominate). With
        ``normalize_frames`` the head's bias is taken too, and the TCN is the 3D baseline itself.
        """
        weight = head.lin.weight
        if weight.shape != self.conv.weight.shape[:2]:
            raise ValueError(
                f"init_from_head: the head's map is {list(weight.shape)}, the TCN's {list(self.conv.weight.shape[:2])}"
            )
        self.conv.weight.copy_(weight[:, :, None])
        if self.normalize_frames:
            self.conv.bias.copy_(head.lin.bias)
        else:
            nn.init.zeros_(self.conv.bias)
        return True

    def pool(self, x: Tensor, index: Tensor, dim_size: int) -> Tensor:
        """The node-weighted TCN of rows ``x`` grouped by ``index`` (the encoders that transform the nodes first:
        attention, temporal GAT, unique features): mean, the kernel-1 conv, L2, ``[M, D_o] -> [dim_size, D_o]``."""
        if self.normalize_frames:
            raise ValueError("TCN.pool pools nodes, which the frame-normalised TCN (normalize_frames) does not")
        return self.read(scatter(x, index, dim=0, dim_size=dim_size, reduce="mean"))


class UniqueFeaturesTCN(TemporalEncoder):
    """The TCN over the unique locations of a sequence (paper Table 4, "unique multi-frame graph features").

    A node's dominant location is the argmax of its location feature ``x_l``. Nodes of one sequence that share a
    dominant location are merged into one node whose structural feature is the mean of theirs, so each location
    counts once however many frames (or keypoints) recur on it; the TCN then averages over these unique nodes.
    Nodes of the same frame that share a location merge too ("each location once"). Ties in the argmax go to the
    lowest index (``torch.argmax``), so an all-zero ``x_l`` row (possible after a ReLU) lands on location 0.
    Vectorised with a key ``sequence * D_o + argmax`` and ``torch.unique(..., return_inverse=True)``.

    Args:
        d_o: Node feature and descriptor width ``D_o``.

    Shapes:
        - feats.x_s, feats.x_l: ``[N, D_o]``.
        - output: ``[B, D_o]``, unit rows.
    """

    uses_node_locations: ClassVar[bool] = True

    def __init__(self, d_o: int = 2048) -> None:
        super().__init__(d_o, d_o)
        self.tcn = TCN(d_o)

    def forward(self, feats: NodeFeatures, batch: Batch, frame_descriptors: Tensor | None = None) -> Tensor:
        """Merge each sequence's nodes by dominant location, then the TCN (`TemporalEncoder.forward`)."""
        self.check_inputs(feats, batch, frame_descriptors)
        key = batch.batch * self.d_o + feats.x_l.argmax(dim=1)
        unique_key, inverse = torch.unique(key, return_inverse=True)
        merged = scatter(feats.x_s, inverse, dim=0, dim_size=unique_key.numel(), reduce="mean")
        return self.tcn.pool(merged, unique_key // self.d_o, num_sequences(batch))

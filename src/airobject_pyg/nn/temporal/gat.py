"""Temporal GAT ablation (paper Table 5): graph attention over the temporal node set, then the TCN pool."""

from __future__ import annotations

from collections.abc import Callable
from typing import ClassVar

import torch
import torch.nn.functional as F
from torch import Tensor, nn
from torch_geometric.data import Batch
from torch_geometric.nn import GATConv, MessagePassing

from airobject_pyg.nn.node_features import NodeFeatures
from airobject_pyg.nn.temporal.base import TemporalEncoder, num_sequences
from airobject_pyg.nn.temporal.tcn import TCN


@torch.no_grad()
def temporal_knn_edges(x_l: Tensor, sequence: Tensor, frame: Tensor, k: int, max_elements: int = 1 << 24) -> Tensor:
    """Edges from each node's ``k`` nearest nodes, by cosine of ``x_l``, among the OTHER frames of its sequence.

    Never an edge inside a frame, never one across sequences. A node whose sequence has fewer than ``k`` nodes in
    other frames gets all of them (none for a single-frame sequence). Each sequence's similarity is computed alone
    (its nodes are contiguous: ``sequence`` is sorted), masked by frame, and ``topk`` picks the neighbours: the
    work is the sum of the sequences' squared sizes, where padding every sequence to the largest of a batch (a
    street scene's dozens of people beside one object) made it the batch size times the largest square. Rows are
    taken in chunks so one chunk's similarity holds at most ``max_elements`` numbers. Ties go to ``topk``'s choice.

    Args:
        x_l: Location features ``[N, D]``.
        sequence: Sequence of every node ``[N]``, sorted (``batch.batch``).
        frame: Frame of every node ``[N]`` (``batch.frame``).
        k: Neighbours per node.
        max_elements: Memory bound of one chunk.

    Returns:
        ``edge_index [2, E]``, row 0 the neighbour (source), row 1 the node (target), in PyG's source-to-target flow;
        sorted by target, each node's neighbours nearest first (the same whatever the chunking).
    """
    if k < 1:
        raise ValueError(f"temporal_knn_edges: k must be >= 1, got {k}")
    if x_l.size(0) == 0:
        return torch.empty(2, 0, dtype=torch.long, device=x_l.device)
    z = F.normalize(x_l, dim=1)
    sizes = torch.bincount(sequence).tolist()
    sources, targets = [], []
    start = 0
    for size in sizes:
        nodes, frames = z[start : start + size], frame[start : start + size]
        num = min(k, size)
        chunk = max(1, max_elements // max(1, size))
        for lo in range(0, size, chunk):
            sim = nodes[lo : lo + chunk] @ nodes.T
            same_frame = frames[lo : lo + chunk, None] == frames[None, :]
            value, neighbour = sim.masked_fill(same_frame, float("-inf")).topk(num, dim=1)
            keep = torch.isfinite(value)
            node = torch.arange(start + lo, start + lo + sim.size(0), device=x_l.device)
            sources.append((start + neighbour)[keep])
            targets.append(node[:, None].expand_as(neighbour)[keep])
        start += size
    # Per sequence, per chunk, targets ascending: already sorted by target, nearest first.
    return torch.stack([torch.cat(sources), torch.cat(targets)])


class TemporalGAT(TemporalEncoder):
    """A graph attention layer over the temporal node set, residual, then the TCN pool.

    The graph joins every node to its ``k`` nearest neighbours in (normalised) ``x_l`` among the nodes of the other
    frames of its sequence (`temporal_knn_edges`) and keeps its own frame's edges (``batch.edge_index``). The layer
    is ``x_s + up(conv(down(x_s), edges))``; by default ``conv`` is ``GATConv(D_o, D_o, heads=1)`` (4.2M
    parameters at D_o = 2048). Its messages are ``E x width`` numbers (E about ``(k + 7) N``), so ``width``
    (a Linear bottleneck ``D_o -> width -> D_o`` around the layer) bounds memory on long sequences. The
    bottleneck's ``up`` map starts at zero (and `reset_parameters` puts it back there): the layer then adds nothing,
    and the untrained encoder is its TCN pool of ``x_s``, where the pooled encoders start (from the 2D head,
    `init_from_head`); training only adds the layer's messages to it. Without a bottleneck the layer starts drawn.

    Args:
        d_o: Node feature and descriptor width ``D_o``.
        k: Cross-frame neighbours per node.
        conv: Factory ``conv(in_channels=..., out_channels=...) -> MessagePassing`` called as ``layer(x, edge_index)``
            (a Hydra ``_partial_`` target); None gives ``GATConv(heads=1)``.
        width: Bottleneck width of the layer, or None for full width ``D_o``.

    Shapes:
        - feats.x_s, feats.x_l: ``[N, D_o]``.
        - output: ``[B, D_o]``, unit rows.
    """

    uses_node_locations: ClassVar[bool] = True

    def __init__(
        self,
        d_o: int = 2048,
        k: int = 4,
        conv: Callable[[int, int], MessagePassing] | None = None,
        width: int | None = None,
    ) -> None:
        super().__init__(d_o, d_o)
        if k < 1:
            raise ValueError(f"TemporalGAT: k must be >= 1, got {k}")
        self.k = k
        inner = d_o if width is None else width
        self.down = nn.Identity() if width is None else nn.Linear(d_o, width)
        self.conv = GATConv(inner, inner, heads=1) if conv is None else conv(in_channels=inner, out_channels=inner)
        self.up = nn.Identity() if width is None else nn.Linear(width, d_o)
        self.tcn = TCN(d_o)
        self._start_at_the_pool()

    def _start_at_the_pool(self) -> None:
        """Zero the bottleneck's ``up`` map (class docstring): the residual layer then adds nothing."""
        if isinstance(self.up, nn.Linear):
            nn.init.zeros_(self.up.weight)
            nn.init.zeros_(self.up.bias)

    def reset_parameters(self) -> None:
        """Re-draw every layer, the bottleneck's ``up`` map back to zero."""
        super().reset_parameters()
        self._start_at_the_pool()

    def forward(self, feats: NodeFeatures, batch: Batch, frame_descriptors: Tensor | None = None) -> Tensor:
        """A graph attention layer over the temporal node graph, then the TCN (`TemporalEncoder.forward`)."""
        self.check_inputs(feats, batch, frame_descriptors)
        knn = temporal_knn_edges(feats.x_l, batch.batch, batch.frame, self.k)
        edge_index = torch.cat([batch.edge_index, knn], dim=1)
        x = feats.x_s + self.up(self.conv(self.down(feats.x_s), edge_index))
        return self.tcn.pool(x, batch.batch, num_sequences(batch))

"""Attention-based TCN ablation (paper Table 5): self-attention across all temporal states, then the TCN."""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor, nn
from torch_geometric.data import Batch

from airobject_pyg.nn.node_features import NodeFeatures
from airobject_pyg.nn.temporal.base import TemporalEncoder, num_sequences
from airobject_pyg.nn.temporal.tcn import TCN


class AttentionTCN(TemporalEncoder):
    """One multi-head self-attention layer over all ``N_s`` nodes of each sequence, residual, then the TCN.

    Attention is fully connected across the frames of a sequence and never crosses sequences: each sequence's nodes
    attend among themselves (`attend`, memory linear in its node count).

    Cost: at ``D_o = 2048`` a full-width ``nn.MultiheadAttention`` costs ``4 D_o^2`` (16.8M) multiply-adds per
    node in its projections. With ``attn_dim = E`` the layer works in a bottleneck instead: a Linear ``D_o -> E``
    gives the attention's input, ``nn.MultiheadAttention(E, heads)`` attends, a Linear ``E -> D_o`` maps the
    result back, and it is added to ``x_s``: ``2 D_o E + 4 E^2`` per node (1.3M at E = 256, 13x less), plus
    ``N_s^2 E`` per sequence for the scores. ``attn_dim=None`` uses the full-width layer, no bottleneck.

    Args:
        d_o: Node feature and descriptor width ``D_o``.
        heads: Attention heads (must divide the attention width).
        attn_dim: Bottleneck width ``E``, or None for full width ``D_o``.
        dropout: Attention dropout (training only).

    Shapes:
        - feats.x_s: ``[N, D_o]``; feats.x_l: ``[N, D_o]`` (unused).
        - output: ``[B, D_o]``, unit rows.
    """

    def __init__(self, d_o: int = 2048, heads: int = 4, attn_dim: int | None = 256, dropout: float = 0.0) -> None:
        super().__init__(d_o, d_o)
        width = d_o if attn_dim is None else attn_dim
        if width % heads != 0:
            raise ValueError(f"AttentionTCN: the attention width {width} must be divisible by heads={heads}")
        self.down = nn.Identity() if attn_dim is None else nn.Linear(d_o, attn_dim)
        self.attn = nn.MultiheadAttention(width, heads, dropout=dropout, batch_first=True)
        self.up = nn.Identity() if attn_dim is None else nn.Linear(attn_dim, d_o)
        self.tcn = TCN(d_o)

    def reset_parameters(self) -> None:
        """Re-initialise the projections, the attention layer (its own reset leaves ``out_proj.weight``) and the TCN."""
        for module in (self.down, self.up, self.tcn):
            if hasattr(module, "reset_parameters"):
                module.reset_parameters()
        self.attn.out_proj.reset_parameters()
        self.attn._reset_parameters()

    def attend(self, h: Tensor) -> Tensor:
        """``self.attn`` over the ``[n, E]`` nodes of one sequence, through
        `torch.nn.functional.scaled_dot_product_attention`: the same numbers as ``self.attn(h, h, h)``, without the
        ``[heads, n, n]`` score matrix (its fused kernels keep memory linear in ``n``; a whole half of a real object
        has tens of thousands of nodes, whose padded scores over a batch need tens of gigabytes)."""
        attn, n = self.attn, h.size(0)
        heads, width = attn.num_heads, attn.embed_dim
        q, k, v = F.linear(h, attn.in_proj_weight, attn.in_proj_bias).chunk(3, dim=-1)
        q, k, v = (t.view(n, heads, width // heads).transpose(0, 1).unsqueeze(0) for t in (q, k, v))
        dropout = attn.dropout if self.training else 0.0
        out = F.scaled_dot_product_attention(q, k, v, dropout_p=dropout)
        return attn.out_proj(out.squeeze(0).transpose(0, 1).reshape(n, width))

    def forward(self, feats: NodeFeatures, batch: Batch, frame_descriptors: Tensor | None = None) -> Tensor:
        """Self-attention over each sequence's nodes, then the TCN (`TemporalEncoder.forward`)."""
        self.check_inputs(feats, batch, frame_descriptors)
        size = num_sequences(batch)
        order = torch.argsort(batch.batch, stable=True)  # a sequence's nodes together (a PyG batch has them so)
        h = self.down(feats.x_s)[order]
        counts = torch.bincount(batch.batch, minlength=size).tolist()
        attended = torch.cat([self.attend(part) for part in torch.split(h, counts) if part.numel()])
        x = feats.x_s + self.up(attended[torch.argsort(order)])
        return self.tcn.pool(x, batch.batch, size)

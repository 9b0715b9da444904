"""Graph attention over complete graphs without the ``[E, H, C]`` message tensor (the topology ablation, paper Table 2).

PyG's `GATConv` materialises one message per edge and head, ``[E, H, C]``: on a complete graph of ``n`` keypoints
that is ``n^2 H C`` numbers (the encoder's first layer, ``H C = 2048``: 0.5 GB for one object of 250 keypoints, and
a real video's objects reach 1,800), which a training batch cannot hold. On a graph made of complete components, each
component's attention is a dense ``[H, n, n]`` matrix, and the messages are one batched matrix product with the
component's ``[H, n, C]`` features: ``n^2 H`` numbers instead. `CompleteGATConv` is `GATConv` (the same parameters,
so its state dict is a `GATConv`'s, and the same function) computed that way whenever the edges form such
components (`complete_blocks`), and by `GATConv` itself otherwise.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor
from torch_geometric.nn import GATConv
from torch_geometric.typing import Adj


def complete_blocks(edge_index: Tensor, num_nodes: int) -> Tensor | None:
    """The node ranges of the complete components of a graph, or None when it is not made of them.

    A graph is made of complete components when its nodes split into consecutive ranges (as a PyG batch of
    complete graphs lays them out) and, self-loops aside, its edges are exactly every ordered pair of distinct nodes
    of each range, once. A node without edges is a range of one.

    Args:
        edge_index: ``[2, E]`` (source, target).
        num_nodes: ``N``.

    Returns:
        ``ptr [G + 1]``: range ``g`` is nodes ``ptr[g]`` to ``ptr[g + 1] - 1``; None when the edges are anything
        else (a missing, repeated or crossing edge).
    """
    src, dst = edge_index
    keep = src != dst
    src, dst = src[keep], dst[keep]
    node = torch.arange(num_nodes, device=edge_index.device)
    lowest = torch.full((num_nodes,), num_nodes, dtype=torch.long, device=edge_index.device)
    lowest = lowest.scatter_reduce(0, dst, src, reduce="amin")
    start = torch.minimum(lowest, node)  # in a complete range, every node's smallest source is the range's first
    begins = start == node
    block = torch.cumsum(begins.long(), 0) - 1
    ptr = torch.cat([node[begins], node.new_tensor([num_nodes])])
    sizes = ptr.diff()
    if not torch.equal(start, ptr[block]) or not torch.equal(block[src], block[dst]):
        return None
    if src.numel() != int((sizes * (sizes - 1)).sum()):
        return None
    key = src * num_nodes + dst  # strictly increasing for a batch of `complete_edges` graphs: no repeated edge
    if not bool((key.diff() > 0).all()) and torch.unique(key).numel() != key.numel():
        return None
    return ptr


class CompleteGATConv(GATConv):
    """`GATConv` whose graphs of complete components (`complete_blocks`) are computed densely, component by
    component: the same function, with ``n^2 H`` numbers per component of ``n`` nodes instead of ``n^2 H C`` (module
    docstring). Any other graph, and the settings the dense path does not cover (edge features, separate source
    and target weights, no self-loops), go through `GATConv.forward` unchanged.

    Args:
        in_channels, out_channels, **kwargs: As `GATConv`.

    Shapes:
        - x: ``[N, in_channels]``; edge_index: ``[2, E]``.
        - output: ``[N, heads * out_channels]`` (``concat``) or ``[N, out_channels]``.
    """

    def forward(self, x: Tensor, edge_index: Adj) -> Tensor:  # type: ignore[override]
        """`GATConv.forward` of ``x`` over ``edge_index``, densely per complete component where it can."""
        dense = (
            isinstance(x, Tensor)
            and isinstance(edge_index, Tensor)
            and not edge_index.is_sparse
            and self.lin is not None
            and self.lin_edge is None
            and self.add_self_loops
        )
        ptr = complete_blocks(edge_index, x.size(0)) if dense else None
        if ptr is None:
            return super().forward(x, edge_index)
        heads, channels = self.heads, self.out_channels
        h = self.lin(x).view(-1, heads, channels)
        score_src = (h * self.att_src).sum(dim=-1)  # [N, H]
        score_dst = (h * self.att_dst).sum(dim=-1)
        parts = []
        for lo, hi in zip(ptr[:-1].tolist(), ptr[1:].tolist()):
            values = h[lo:hi].transpose(0, 1)  # [H, n, C]
            logits = score_dst[lo:hi].t()[:, :, None] + score_src[lo:hi].t()[:, None, :]  # [H, target, source]
            alpha = torch.softmax(F.leaky_relu(logits, self.negative_slope), dim=-1)
            alpha = F.dropout(alpha, p=self.dropout, training=self.training)
            parts.append(torch.bmm(alpha, values).transpose(0, 1))  # [n, H, C]
        out = torch.cat(parts) if parts else h
        out = out.reshape(-1, heads * channels) if self.concat else out.mean(dim=1)
        if self.res is not None:
            out = out + self.res(x)
        if self.bias is not None:
            out = out + self.bias
        return out

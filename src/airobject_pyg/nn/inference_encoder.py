"""The fused inference copy of the graph attention encoder: the same function as `GraphEncoder` in eval mode, faster.

`InferenceGraphEncoder(encoder)` copies a trained `GraphEncoder`: every BatchNorm folded into the Linear before it, and
for plain `GATConv` layers the merge folded into the head projections with the message passing done as one sparse
matrix product (`FusedGATMerge`, no ``[E, H, C]`` message tensor); other graph layers run as they are. Under
`airobject_pyg.nn.encoder.inference_autocast` the dense products run in bfloat16 and the outputs are float32
(``benchmarks/encode.py`` measures the speed and the cosine to float32).
"""

from __future__ import annotations

import copy
import warnings
from typing import NamedTuple

import torch
import torch.nn.functional as F
from torch import Tensor, nn
from torch_geometric.data import Batch, Data
from torch_geometric.nn import GATConv, MessagePassing
from torch_geometric.utils import add_self_loops, remove_self_loops, softmax

from airobject_pyg.nn.encoder import GraphEncoder
from airobject_pyg.nn.node_features import NodeFeatures


def _fold_batch_norm(linear: nn.Linear, bn: nn.BatchNorm1d) -> nn.Linear:
    """A Linear equal to ``bn(linear(x))`` with BatchNorm in eval mode (running statistics)."""
    if bn.running_mean is None or bn.running_var is None:
        raise ValueError("BatchNorm without running statistics cannot be folded into a Linear")
    scale = torch.rsqrt(bn.running_var + bn.eps)
    shift = -bn.running_mean * scale
    if bn.affine:
        scale, shift = scale * bn.weight, shift * bn.weight + bn.bias
    fused = nn.Linear(linear.in_features, linear.out_features)
    fused.weight.copy_(linear.weight * scale[:, None])
    bias = linear.bias if linear.bias is not None else torch.zeros_like(shift)
    fused.bias.copy_(bias * scale + shift)
    return fused


def _fold_sequential(seq: nn.Sequential) -> nn.Sequential:
    """Fold every ``Linear, BatchNorm1d`` pair of a Sequential; ReLUs become in-place, other modules are copied."""
    out: list[nn.Module] = []
    modules = list(seq)
    i = 0
    while i < len(modules):
        module = modules[i]
        follower = modules[i + 1] if i + 1 < len(modules) else None
        if isinstance(module, nn.Linear) and isinstance(follower, nn.BatchNorm1d):
            out.append(_fold_batch_norm(module, follower))
            i += 2
        else:
            out.append(nn.ReLU(inplace=True) if isinstance(module, nn.ReLU) else copy.deepcopy(module))
            i += 1
    return nn.Sequential(*out)


class _AttentionLayout(NamedTuple):
    """Where the ``[E, H]`` attention weights go in the CSR ``[N * H, N]`` attention matrix (row ``i * H + h``).

    Node-major rows make the product's ``[N * H, d]`` result a ``[N, H * d]`` matrix without a transpose.
    """

    src: Tensor  # [E] source of every edge, edges sorted by target
    dst: Tensor  # [E] target of every edge
    crow: Tensor  # [N * H + 1] CSR row pointer
    col: Tensor  # [E * H] CSR column (source node) of every entry
    take: Tensor  # [E * H] flat index ``e * H + h`` into the attention weights for every CSR entry


def _attention_layout(edge_index: Tensor, num_nodes: int, self_loops: bool, heads: int) -> _AttentionLayout:
    # As GATConv: with add_self_loops it replaces the graph's self-loops by one per node; without, it attends
    # over the edges as given, self-loops included.
    if self_loops:
        edge_index, _ = remove_self_loops(edge_index)
        edge_index, _ = add_self_loops(edge_index, num_nodes=num_nodes)
    src, dst = edge_index
    order = torch.sort(dst, stable=True).indices
    src, dst = src[order], dst[order]
    device, e = src.device, src.numel()
    degree = torch.bincount(dst, minlength=num_nodes)
    ptr = torch.zeros(num_nodes + 1, dtype=torch.long, device=device)
    ptr[1:] = torch.cumsum(degree, 0)
    head = torch.arange(heads, device=device)
    # entry (e, h) sits at H * ptr[i] + h * deg_i + (e - ptr[i]) for its target i
    start = ptr[dst]
    position = (heads * start + (torch.arange(e, device=device) - start)).view(-1, 1) + head * degree[dst].view(-1, 1)
    take = torch.empty(e * heads, dtype=torch.long, device=device)
    take[position.reshape(-1)] = torch.arange(e * heads, device=device)
    col = torch.empty_like(take)
    col[position.reshape(-1)] = src.repeat_interleave(heads)
    rows = (heads * ptr[:-1]).view(-1, 1) + head * degree.view(-1, 1)
    crow = torch.cat([rows.reshape(-1), ptr.new_tensor([heads * e])])
    return _AttentionLayout(src, dst, crow, col, take)


class FusedGATMerge(nn.Module):
    """``relu(merge(GATConv(x)))`` for a plain `GATConv`, with the merge folded into the head projections.

    For head h with projection ``W_h`` and merge block ``M_h``: ``merge(GAT(x))_i = sum_h M_h sum_j a_ij^h W_h x_j
    + c = sum_h (M_h W_h) (sum_j a_ij^h x_j) + c``. The attention-weighted sums of the *inputs* (width d) come from
    one sparse matrix product with the ``[H * N, N]`` attention matrix, and one dense product with the stacked
    ``M_h W_h`` maps them to the hidden width: no ``[E, H, C]`` message tensor and no separate merge product.
    """

    def __init__(self, conv: GATConv, merge: nn.Linear) -> None:
        super().__init__()
        h, c = conv.heads, conv.out_channels
        weight = conv.lin.weight.view(h, c, -1)  # [H, C, d]
        d = weight.shape[-1]
        self.heads, self.negative_slope, self.self_loops = h, conv.negative_slope, conv.add_self_loops
        # attention logits a_src = <W_h x, att_src_h> = x . (W_h^T att_src_h)
        att = torch.cat(
            [torch.einsum("hcd,hc->dh", weight, conv.att_src[0]), torch.einsum("hcd,hc->dh", weight, conv.att_dst[0])],
            dim=1,
        )
        self.register_buffer("att", att.t().contiguous())  # [2H, d]
        m = merge.weight if conv.concat else merge.weight.repeat(1, h) / h  # [hidden, H * C]
        fused = torch.einsum("ohc,hcd->ohd", m.view(-1, h, c), weight).reshape(-1, h * d)
        bias = merge.bias.clone() if merge.bias is not None else torch.zeros(merge.out_features)
        if conv.bias is not None:
            bias += merge.weight @ conv.bias
        self.proj = nn.Linear(h * d, merge.out_features)
        self.proj.weight.copy_(fused)
        self.proj.bias.copy_(bias)

    def forward(self, x: Tensor, graph: _AttentionLayout) -> Tensor:
        n, h = x.shape[0], self.heads
        with torch.autocast(x.device.type, enabled=False):
            xf = x.float()
            logits = F.linear(xf, self.att)  # [N, 2H]
            score = F.leaky_relu(logits[graph.src, :h] + logits[graph.dst, h:], self.negative_slope)
            alpha = softmax(score, graph.dst, num_nodes=n)  # [E, H]
            with warnings.catch_warnings():  # "sparse CSR support is in beta": the product used here is stable
                warnings.simplefilter("ignore", UserWarning)
                attention = torch.sparse_csr_tensor(
                    graph.crow, graph.col, alpha.reshape(-1)[graph.take], (n * h, n), check_invariants=False
                )
            summed = (attention @ xf).view(n, -1)  # [N, H * d]
        return F.relu(self.proj(summed), inplace=True)


class GenericMerge(nn.Module):
    """``relu(merge(conv(x, edge_index)))`` for any graph layer (kept as it is)."""

    def __init__(self, conv: MessagePassing, merge: nn.Linear) -> None:
        super().__init__()
        self.conv, self.merge = copy.deepcopy(conv), copy.deepcopy(merge)

    def forward(self, x: Tensor, edge_index: Tensor) -> Tensor:
        return F.relu(self.merge(self.conv(x, edge_index)))


def _fusable(conv: MessagePassing) -> bool:
    """A `GATConv` exactly (not a subclass), with shared weights, no edge features and no residual."""
    return (
        type(conv) is GATConv
        and conv.lin is not None
        and conv.lin_edge is None
        and conv.res is None
        and isinstance(conv.in_channels, int)
    )


class InferenceGraphEncoder(nn.Module):
    """A frozen, faster copy of a `GraphEncoder` in eval mode: the same function, for inference only.

    Built from the encoder it mirrors (``InferenceGraphEncoder(encoder)``). Every BatchNorm is folded into the Linear
    before it; a plain `GATConv` layer's merge is folded into its head projections and its message passing is one
    sparse matrix product (`FusedGATMerge`); any other graph layer runs as it is; the location and content heads
    share one product for their first layers. Weights are copied when it is built: build it again after further
    training.

    Args:
        encoder: The trained encoder.

    Shapes:
        As `GraphEncoder`.
    """

    def __init__(self, encoder: GraphEncoder) -> None:
        super().__init__()
        with torch.no_grad():
            self.d_p, self.d_o = encoder.d_p, encoder.d_o
            self.position = _fold_sequential(encoder.node_encoder.mlp)
            self.normalize_descriptors = encoder.node_encoder.normalize_descriptors
            self.merges = nn.ModuleList(
                FusedGATMerge(layer.conv, layer.merge)
                if _fusable(layer.conv)
                else GenericMerge(layer.conv, layer.merge)
                for layer in encoder.layers
            )
            self.mlps = nn.ModuleList(_fold_sequential(layer.mlp) for layer in encoder.layers)
            self.transform = copy.deepcopy(encoder.transform)
            loc, con = encoder.sparsity.location, encoder.sparsity.content
            self.first = nn.Linear(loc[0].in_features, loc[0].out_features + con[0].out_features)
            self.first.weight.copy_(torch.cat([loc[0].weight, con[0].weight]))
            self.first.bias.copy_(torch.cat([loc[0].bias, con[0].bias]))
            self.location, self.content = copy.deepcopy(loc[2]), copy.deepcopy(con[2])
            self.floor = copy.deepcopy(encoder.floor)
        self.requires_grad_(False)
        self.eval()

    def forward(self, batch: Data | Batch) -> NodeFeatures:
        """Encode every node of a batch, as `GraphEncoder.forward` in eval mode.

        Args:
            batch: A `Data`/`Batch` with ``x``, ``pos`` and ``edge_index``.

        Returns:
            ``NodeFeatures(x_s, x_l)``, each ``[N, D_o]`` float32.
        """
        x, pos, edge_index = batch.x, batch.pos, batch.edge_index
        if x is None or x.dim() != 2 or x.shape[1] != self.d_p:
            got = None if x is None else tuple(x.shape)
            raise ValueError(f"InferenceGraphEncoder was built for d_p={self.d_p}, but batch.x has shape {got}")
        n = x.shape[0]
        graphs: dict[tuple[bool, int], _AttentionLayout] = {}
        desc = x
        if self.normalize_descriptors:
            x = F.normalize(x, dim=-1)
        h = torch.cat([x, F.normalize(self.position(pos), dim=-1).to(x.dtype)], dim=-1)
        for merge, mlp in zip(self.merges, self.mlps):
            if isinstance(merge, FusedGATMerge):
                key = (merge.self_loops, merge.heads)
                if key not in graphs:
                    graphs[key] = _attention_layout(edge_index, n, *key)
                m = merge(h, graphs[key])
            else:
                m = merge(h, edge_index)
            h = mlp(torch.cat([h, m.to(h.dtype)], dim=-1))
        h = F.relu(self.transform(h), inplace=True)
        first = F.relu(self.first(h), inplace=True)
        loc, con = first.split([self.location.in_features, self.content.in_features], dim=-1)
        x_l = F.relu(self.location(loc), inplace=True)
        x_s = F.relu(self.content(con), inplace=True).mul_(x_l)
        if self.floor is not None:
            x_s = self.floor(x_s, desc, batch)
        return NodeFeatures(x_s=x_s.float(), x_l=x_l.float())

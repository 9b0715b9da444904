"""The graph attention encoder of AirObject (paper 3.3): node encoder, graph attention layers, sparsity module.

The encoder maps every keypoint node of a batch of object graphs to a structural feature ``x_s = x_l * x_c`` and a
location feature ``x_l`` (`NodeFeatures`), in one forward pass over the whole batch: frames and objects are the
disconnected components of one big graph, so no loop over them is needed.

The graph layers are pluggable: ``conv`` is a factory ``conv(in_channels=..., out_channels=...)`` that returns any
`torch_geometric.nn.MessagePassing` called as ``layer(x, edge_index)``. The default is PyG's `GATConv` with the
public code's 4 heads (concatenated) and LeakyReLU slope 0.2; from Hydra a layer is a ``_partial_: true`` target,
so a user's own class plugs in with ``model.encoder.conv._target_=theirpkg.MyConv``.

Starting at the floor (``floor_residual``, `FloorResidual`): the structural features get a residual path from the
input, ``x_s = g * x_s^GAT + P normalize(d)``, with ``P`` a ``D_p -> D_o`` projection that starts as the identity into
the first ``D_p`` dims and the gate ``g`` a scalar that starts at 0. Before training the encoder passes each node's
unit descriptor through unchanged, so a frame model pooling ``x_s`` (the 2D head started as the identity) *is* the
untrained floor, the mean of the input descriptors; training can only add to it (the gate opens as the GAT branch
becomes useful, and ``P`` learns a projection of the input). A model that starts below its own input cannot win.
With ``d_crop`` the object's crop embedding of each frame (``batch.crop``, `airobject_pyg.features.crops`) enters
the same path as a graph-level input, ``+ Q normalize(c_frame)`` at every node of the frame (``Q`` the identity into
the next ``d_crop`` dims at the start): the head and the temporal encoders, which pool ``x_s``, see it weighted
like the frame's nodes, and the untrained model is the floor of both inputs side by side.

Inference: `airobject_pyg.nn.inference_encoder.InferenceGraphEncoder` built from a trained encoder is its fused copy,
the same function as the encoder in eval mode, faster (that module reads this one, never the other way round).
Under `inference_autocast` either one runs its dense products in bfloat16 (fast on CPUs with AMX and on GPUs) and
returns float32; the descriptors stay within a cosine of 0.999 of the float32 ones (``benchmarks/encode.py``
measures both the speed and the cosine).
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Iterator
from functools import partial

import torch
import torch.nn.functional as F
from torch import Tensor, nn
from torch_geometric.data import Batch, Data
from torch_geometric.nn import GATConv, MessagePassing
from torch_geometric.typing import Adj

from airobject_pyg.nn.node_features import NodeFeatures

ConvFactory = Callable[..., MessagePassing]
"""``conv(in_channels=int, out_channels=int) -> MessagePassing`` with ``forward(x, edge_index) -> [N, C_out]``."""

GAT_DEFAULTS: dict = {"heads": 4, "concat": True, "negative_slope": 0.2, "add_self_loops": True}
"""The public code's graph attention settings: 4 concatenated heads, LeakyReLU slope 0.2, self-loops. The one
place they are written: the configs (``conf/model/encoder/conv/gat.yaml``, ``gatv2.yaml``) read them through the
``${gat_default:<key>}`` resolver."""

default_conv: ConvFactory = partial(GATConv, **GAT_DEFAULTS)
"""The public code's graph attention layer (`GAT_DEFAULTS`)."""


@contextlib.contextmanager
def inference_autocast(enabled: bool, device_type: str = "cpu") -> Iterator[None]:
    """Run the encoder's matrix products in bfloat16 (inference only).

    Wrap a `GraphEncoder` forward pass (and any head after it) in this context; `GraphEncoder.forward` returns
    float32 either way. With ``enabled=False`` it is a no-op, so callers can pass a config flag straight through.

    Args:
        enabled: Whether to autocast.
        device_type: The device the model runs on (``"cpu"`` or ``"cuda"``).

    Yields:
        Nothing; the body runs under ``torch.autocast(device_type, dtype=torch.bfloat16)`` when enabled.
    """
    with torch.autocast(device_type, dtype=torch.bfloat16, enabled=enabled):
        yield


def _reset(module: nn.Module) -> None:
    """Call ``reset_parameters`` on every child that has one, recursing into plain containers."""
    for child in module.children():
        if hasattr(child, "reset_parameters"):
            child.reset_parameters()
        else:
            _reset(child)


class NodeEncoder(nn.Module):
    """Node features ``x_i = [d_i || normalize(MLP(p_i))]`` (paper eq. 1, public code's `PointsEncoder`).

    The MLP is 2 -> 4 -> 8 -> ``d_m`` (Linear, BatchNorm, ReLU between the layers, the last Linear plain), its
    output L2-normalised.

    The descriptors are L2-normalised too (``normalize_descriptors``): SuperPoint's already are, so for the paper's
    input this changes nothing, but OpenCV's SIFT descriptors have norms near 512 and would swamp the unit-norm
    position code and saturate the attention (training then collapses to one descriptor for every object).

    Args:
        d_p: Keypoint descriptor dimension D_p.
        d_m: Position encoding dimension D_m (16 in the paper).
        normalize_descriptors: L2-normalise each keypoint descriptor first.

    Shapes:
        - desc ``[N, d_p]``, pos ``[N, 2]`` -> ``[N, d_p + d_m]``.
    """

    def __init__(self, d_p: int, d_m: int = 16, normalize_descriptors: bool = True) -> None:
        super().__init__()
        if d_p < 1 or d_m < 1:
            raise ValueError(f"NodeEncoder needs d_p >= 1 and d_m >= 1, got d_p={d_p}, d_m={d_m}")
        self.d_p, self.d_m = d_p, d_m
        self.normalize_descriptors = normalize_descriptors
        self.mlp = nn.Sequential(
            nn.Linear(2, 4),
            nn.BatchNorm1d(4),
            nn.ReLU(),
            nn.Linear(4, 8),
            nn.BatchNorm1d(8),
            nn.ReLU(),
            nn.Linear(8, d_m),
        )

    @property
    def out_channels(self) -> int:
        """D_n = D_p + D_m."""
        return self.d_p + self.d_m

    def reset_parameters(self) -> None:
        """Re-initialise every layer."""
        _reset(self)

    def forward(self, desc: Tensor, pos: Tensor) -> Tensor:
        """Concatenate descriptors with the normalised position encoding.

        Args:
            desc: Keypoint descriptors.
            pos: Normalised keypoint positions.

        Returns:
            Node features ``[N, D_n]``.
        """
        if self.normalize_descriptors:
            desc = F.normalize(desc, dim=-1)
        enc = F.normalize(self.mlp(pos), dim=-1)
        return torch.cat([desc, enc.to(desc.dtype)], dim=-1)


def conv_out_channels(conv: MessagePassing, in_channels: int) -> int:
    """Output width of a graph layer, found by one forward pass on a 2-node graph.

    This works for any layer whose ``forward(x, edge_index)`` returns ``[N, C_out]``, without knowing how it
    combines its heads. The layer is run in eval mode without gradients, so no running statistics change.

    Args:
        conv: The graph layer.
        in_channels: Its input width.

    Returns:
        ``C_out``.
    """
    param = next(conv.parameters(), None)
    device = param.device if param is not None else None
    x = torch.zeros(2, in_channels, device=device)
    edge_index = torch.tensor([[0, 1], [1, 0]], device=device)
    was_training = conv.training
    conv.eval()
    try:
        with torch.no_grad():
            out = conv(x, edge_index)
    finally:
        conv.train(was_training)
    if not isinstance(out, Tensor) or out.dim() != 2 or out.shape[0] != 2:
        got = tuple(out.shape) if isinstance(out, Tensor) else type(out).__name__
        raise TypeError(
            f"graph layer {type(conv).__name__} must return a [N, C_out] tensor from forward(x, edge_index); "
            f"on a 2-node graph it returned {got}"
        )
    return int(out.shape[1])


class GraphAttentionLayer(nn.Module):
    """One graph attention block of the public code: ``m = relu(merge(conv(x))); x' = mlp([x || m])``.

    ``mlp`` is Linear(d+h, d+h), BatchNorm, ReLU, Linear(d+h, d), BatchNorm, ReLU, so the block keeps the width d.

    Args:
        d: Node feature width (input and output).
        conv: Graph layer factory, called as ``conv(in_channels=d, out_channels=hidden)``.
        hidden: Hidden width h of the messages (512 in the public code).

    Shapes:
        - x ``[N, d]``, edge_index ``[2, E]`` -> ``[N, d]``.
    """

    def __init__(self, d: int, conv: ConvFactory = default_conv, hidden: int = 512) -> None:
        super().__init__()
        self.d, self.hidden = d, hidden
        self.conv = conv(in_channels=d, out_channels=hidden)
        if not isinstance(self.conv, MessagePassing):
            raise TypeError(f"conv must build a torch_geometric MessagePassing layer, got {type(self.conv).__name__}")
        self.conv_channels = conv_out_channels(self.conv, d)
        self.merge = nn.Linear(self.conv_channels, hidden)
        self.mlp = nn.Sequential(
            nn.Linear(d + hidden, d + hidden),
            nn.BatchNorm1d(d + hidden),
            nn.ReLU(),
            nn.Linear(d + hidden, d),
            nn.BatchNorm1d(d),
            nn.ReLU(),
        )

    def reset_parameters(self) -> None:
        """Re-initialise the graph layer, the merge and the MLP."""
        _reset(self)

    def forward(self, x: Tensor, edge_index: Adj) -> Tensor:
        """Propagate along the edges, then mix the message into the node feature.

        Args:
            x: Node features.
            edge_index: Edges (source row 0, target row 1).

        Returns:
            Updated node features ``[N, d]``.
        """
        m = F.relu(self.merge(self.conv(x, edge_index)))
        return self.mlp(torch.cat([x, m.to(x.dtype)], dim=-1))


class SparsityModule(nn.Module):
    """Location and content heads (paper eq. 2), each Linear+ReLU, Linear+ReLU; ``x_s = x_l * x_c``.

    Args:
        d_n: Input width D_n.
        d_o: Output width D_o (2048 in the paper).

    Shapes:
        - x ``[N, d_n]`` -> x_s ``[N, d_o]``, x_l ``[N, d_o]``.
    """

    def __init__(self, d_n: int, d_o: int = 2048) -> None:
        super().__init__()
        self.location = nn.Sequential(nn.Linear(d_n, d_n), nn.ReLU(), nn.Linear(d_n, d_o), nn.ReLU())
        self.content = nn.Sequential(nn.Linear(d_n, d_n), nn.ReLU(), nn.Linear(d_n, d_o), nn.ReLU())

    def reset_parameters(self) -> None:
        """Re-initialise both heads."""
        _reset(self)

    def forward(self, x: Tensor) -> tuple[Tensor, Tensor]:
        """Compute the structural and location features.

        Args:
            x: Node features after the graph layers.

        Returns:
            ``(x_s, x_l)``.
        """
        x_l = self.location(x)
        return x_l * self.content(x), x_l


class FloorResidual(nn.Module):
    """The residual path that makes an encoder start at its floor (see the module docstring).

    Args:
        d_p: Descriptor width ``D_p``.
        d_o: Output width ``D_o`` (at least ``d_p + d_crop``).
        d_crop: Width of the per-frame crop embedding added at every node (0: none).

    Shapes:
        - x_s ``[N, D_o]``, desc ``[N, D_p]``, crop ``[F, d_crop]``, frame ``[N]`` -> ``[N, D_o]``.
    """

    def __init__(self, d_p: int, d_o: int, d_crop: int = 0) -> None:
        super().__init__()
        if d_crop < 0 or d_o < d_p + d_crop:
            raise ValueError(
                f"floor_residual passes the descriptors (and crop embeddings) into x_s, so it needs d_o >= d_p + "
                f"d_crop; got d_o={d_o}, d_p={d_p}, d_crop={d_crop}"
            )
        self.d_p, self.d_o, self.d_crop = d_p, d_o, d_crop
        self.projection = nn.Linear(d_p, d_o, bias=False)
        self.crop_projection = nn.Linear(d_crop, d_o, bias=False) if d_crop else None
        self.gate = nn.Parameter(torch.zeros(()))
        self.reset_parameters()

    @torch.no_grad()
    def reset_parameters(self) -> None:
        """The start: ``P`` the identity into the first ``D_p`` dims, ``Q`` into the next ``d_crop``, gate 0."""
        self.projection.weight.copy_(torch.eye(self.d_o, self.d_p))
        if self.crop_projection is not None:
            self.crop_projection.weight.copy_(torch.eye(self.d_o, self.d_p + self.d_crop)[:, self.d_p :])
        self.gate.zero_()

    def forward(self, x_s: Tensor, desc: Tensor, batch: Data | Batch) -> Tensor:
        """``gate * x_s + P normalize(desc) (+ Q normalize(batch.crop)[batch.frame])``, float32."""
        out = self.gate * x_s.float() + self.projection(F.normalize(desc.float(), dim=-1)).float()
        if self.crop_projection is None:
            return out
        crop, frame = getattr(batch, "crop", None), getattr(batch, "frame", None)
        if crop is None or frame is None:
            raise ValueError(
                "this encoder takes each frame's crop embedding (d_crop > 0), but the batch has no `crop`: extract "
                "the features with their crops (features/crops=lite2, as the checkpoint's features config has)"
            )
        if crop.dim() != 2 or crop.shape[1] != self.d_crop:
            raise ValueError(f"batch.crop must have shape [F, {self.d_crop}], got {list(crop.shape)}")
        return out + self.crop_projection(F.normalize(crop.float(), dim=-1)).float()[frame]


class GraphEncoder(nn.Module):
    """AirObject's graph attention encoder: node encoder, ``num_layers`` graph layers, Linear+ReLU, sparsity module.

    Args:
        d_p: Keypoint descriptor dimension D_p (from the keypoint backend, ``${features.dim}`` in the config).
        d_m: Position encoding dimension D_m.
        d_o: Output dimension D_o.
        hidden: Hidden width of the graph layers' messages.
        conv: Graph layer factory ``conv(in_channels, out_channels) -> MessagePassing`` (default: `GATConv`, 4
            concatenated heads, slope 0.2).
        num_layers: Number of graph attention layers (2 in the paper).
        normalize_descriptors: L2-normalise the keypoint descriptors in the node encoder (see `NodeEncoder`).
        floor_residual: Add the residual path from the input descriptors (`FloorResidual`); needs
            ``d_o >= d_p + d_crop``.
        d_crop: With ``floor_residual``: the width of the crop embedding that enters the residual path as a
            graph-level input (0: none; 1280 for the EfficientNet-Lite crops).

    Shapes:
        - batch.x ``[N, d_p]``, batch.pos ``[N, 2]``, batch.edge_index ``[2, E]`` -> x_s, x_l ``[N, d_o]``.
    """

    def __init__(
        self,
        d_p: int,
        d_m: int = 16,
        d_o: int = 2048,
        hidden: int = 512,
        conv: ConvFactory = default_conv,
        num_layers: int = 2,
        normalize_descriptors: bool = True,
        floor_residual: bool = False,
        d_crop: int = 0,
    ) -> None:
        super().__init__()
        if num_layers < 1:
            raise ValueError(f"GraphEncoder needs num_layers >= 1, got {num_layers}")
        if d_o < 1 or hidden < 1:
            raise ValueError(f"GraphEncoder needs d_o >= 1 and hidden >= 1, got d_o={d_o}, hidden={hidden}")
        if d_crop and not floor_residual:
            raise ValueError(f"d_crop={d_crop}: the crop embedding enters through floor_residual, which is off")
        self.d_p, self.d_m, self.d_o = d_p, d_m, d_o
        self.node_encoder = NodeEncoder(d_p, d_m, normalize_descriptors)
        d_n = self.node_encoder.out_channels
        self.layers = nn.ModuleList(GraphAttentionLayer(d_n, conv, hidden) for _ in range(num_layers))
        self.transform = nn.Linear(d_n, d_n)
        self.sparsity = SparsityModule(d_n, d_o)
        self.floor = FloorResidual(d_p, d_o, d_crop) if floor_residual else None

    @property
    def floor_residual(self) -> bool:
        """Whether the encoder has the residual path that makes it start at its floor (`FloorResidual`)."""
        return self.floor is not None

    @property
    def d_n(self) -> int:
        """Node feature width D_n = D_p + D_m."""
        return self.node_encoder.out_channels

    def reset_parameters(self) -> None:
        """Re-initialise every layer (the residual path to its start at the floor)."""
        _reset(self)

    def forward(self, batch: Data | Batch) -> NodeFeatures:
        """Encode every node of a batch of object graphs.

        Under `inference_autocast` (or any ``torch.autocast``) the matrix products run in bfloat16; the returned
        features are float32 either way.

        Args:
            batch: A `Data`/`Batch` with ``x`` (descriptors), ``pos`` (normalised positions) and ``edge_index``.

        Returns:
            ``NodeFeatures(x_s, x_l)``, each ``[N, D_o]`` float32.
        """
        x, pos, edge_index = batch.x, batch.pos, batch.edge_index
        if x is None or pos is None or edge_index is None:
            raise ValueError("GraphEncoder needs a batch with x, pos and edge_index")
        if x.dim() != 2 or x.shape[1] != self.d_p:
            raise ValueError(
                f"GraphEncoder was built for descriptors of dimension d_p={self.d_p}, but batch.x has shape "
                f"{tuple(x.shape)}: the model and the keypoint backend (features.dim) disagree"
            )
        if pos.shape != (x.shape[0], 2):
            raise ValueError(f"batch.pos must have shape [N, 2] = [{x.shape[0]}, 2], got {tuple(pos.shape)}")
        if edge_index.dim() != 2 or edge_index.shape[0] != 2:
            raise ValueError(f"batch.edge_index must have shape [2, E], got {tuple(edge_index.shape)}")
        h = self.node_encoder(x, pos)
        for layer in self.layers:
            h = layer(h, edge_index)
        h = F.relu(self.transform(h))
        x_s, x_l = self.sparsity(h)
        if self.floor is not None:
            x_s = self.floor(x_s, x, batch)
        return NodeFeatures(x_s=x_s.float(), x_l=x_l.float())

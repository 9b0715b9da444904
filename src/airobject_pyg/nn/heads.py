"""The single-frame head: the 2D baseline (AirCode) descriptor of every frame of a batch."""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor, nn
from torch_geometric.data import Batch
from torch_geometric.utils import scatter

from airobject_pyg.nn.temporal.base import check_batch, check_node_tensor
from airobject_pyg.sequence import total_frames


class FrameHead(nn.Module):
    """2D-baseline head: per frame, the sum of its nodes' ``x_s``, one Linear ``D_o -> D_o``, L2.

    Stage 1 trains it with the graph encoder on single frames; frozen, its descriptors are the input of the 3D
    baseline (`MeanOfFrames`) and of the SeqNet branch of `ConcatSLPSeqNet`.

    Args:
        d_o: Node feature and descriptor width ``D_o``.
        init: ``"default"`` (PyTorch's Linear initialisation) or ``"identity"`` (weight I, bias 0: the head then
            normalises the frame's pooled ``x_s`` unchanged; with the encoder's ``floor_residual`` the untrained
            frame model is the floor).

    Shapes:
        - x_s: ``[N, D_o]``.
        - output: ``[F, D_o]``, one unit row per frame of the batch.
    """

    def __init__(self, d_o: int = 2048, init: str = "default") -> None:
        super().__init__()
        if d_o < 1:
            raise ValueError(f"FrameHead: d_o must be >= 1, got {d_o}")
        if init not in ("default", "identity"):
            raise ValueError(f"FrameHead: init must be 'default' or 'identity', got {init!r}")
        self.d_o = d_o
        self.out_dim = d_o
        self.init = init
        self.lin = nn.Linear(d_o, d_o)
        if init == "identity":
            self._identity()

    @torch.no_grad()
    def _identity(self) -> None:
        self.lin.weight.copy_(torch.eye(self.d_o))
        self.lin.bias.zero_()

    def reset_parameters(self) -> None:
        """Re-initialise the Linear layer (``init``)."""
        self.lin.reset_parameters()
        if self.init == "identity":
            self._identity()

    def forward(self, x_s: Tensor, batch: Batch) -> Tensor:
        """One descriptor per frame of ``batch``.

        Args:
            x_s: Structural node features of the batch's nodes.
            batch: A `Batch` of `ObjectSequence` objects (a single-frame sample is a one-frame sequence).

        Returns:
            ``[F, D_o]`` unit descriptors, frames in batch order.
        """
        check_batch(batch, "FrameHead")
        check_node_tensor(x_s, "x_s", batch, self.d_o, "FrameHead")
        pooled = scatter(x_s, batch.frame, dim=0, dim_size=total_frames(batch), reduce="sum")
        return F.normalize(self.lin(pooled), dim=1)

"""What every temporal encoder shares: the interface and the input checks.

Encoders that pool per frame first (the TCN, SLP, the 3D baseline, SeqNet over frame descriptors, the untrained
floor) state their pooling once, on `airobject_pyg.nn.temporal.pooled.PooledEncoder`."""

from __future__ import annotations

from typing import ClassVar

import torch
from torch import Tensor, nn
from torch_geometric.data import Batch

from airobject_pyg.nn.node_features import NodeFeatures
from airobject_pyg.nn.temporal.stats import FrameStats
from airobject_pyg.sequence import total_frames


def num_sequences(batch: Batch) -> int:
    """Number of sequences ``B`` of a batch (the ``dim_size`` of per-sequence pooling)."""
    return int(torch.as_tensor(batch.num_frames).numel())


def check_batch(batch: Batch, owner: str) -> None:
    """Fail early, naming ``owner``, when ``batch`` is not a `Batch` of `ObjectSequence` objects."""
    for key in ("batch", "frame", "num_frames"):
        if getattr(batch, key, None) is None:
            raise ValueError(
                f"{owner}: batch has no '{key}'; pass a Batch of ObjectSequence objects "
                "(airobject_pyg.sequence.collate), not a single sequence or a plain Data"
            )


def check_node_tensor(x: Tensor, name: str, batch: Batch, dim: int, owner: str) -> None:
    """Check that ``x`` is ``[N, dim]`` with ``N`` the batch's node count."""
    if x.dim() != 2 or x.size(0) != batch.num_nodes or x.size(1) != dim:
        raise ValueError(f"{owner}: {name} must be [N={batch.num_nodes}, {dim}], got {list(x.shape)}")


def check_frame_tensor(x: Tensor | None, name: str, batch: Batch, dim: int, owner: str) -> Tensor:
    """Check that ``x`` is given and is ``[F, dim]`` with ``F`` the batch's frame count; return it."""
    frames = total_frames(batch)
    if x is None:
        raise ValueError(
            f"{owner}: needs {name} [F={frames}, {dim}] (the 2D-baseline descriptor of every frame), got None"
        )
    if x.dim() != 2 or x.size(0) != frames or x.size(1) != dim:
        raise ValueError(f"{owner}: {name} must be [F={frames}, {dim}], got {list(x.shape)}")
    return x


class TemporalEncoder(nn.Module):
    """Base of the temporal encoders: one unit descriptor per sequence from the nodes of all its frames.

    Subclasses implement `forward`, whose contract is written once, here.

    Attributes:
        uses_frame_descriptors: True when ``forward`` needs ``frame_descriptors`` ``[F, D_o]``, the unit
            descriptors of a frozen stage-1 `FrameHead`, which the caller computes and passes in.
        uses_node_features: False for encoders that never read ``feats`` (it may then be None).
        uses_node_locations: True for encoders that read ``feats.x_l`` too (temporal GAT, unique features); for the
            others it may be None (a `NodeFeatureCache` keeps it only for those that read it).
        uses_keypoints: True for encoders that read the keypoint descriptors ``batch.x`` ``[N, D_o]`` (the floor).
        supports_frame_sums: Whether `from_frame_stats` gives this encoder's output (stage 2 from cached per-frame
            outputs).
        streams: Whether an object's descriptor can be kept as a state that each new frame updates in constant
            time (`PooledEncoder.init_state`, ``update``, ``readout``); the others need the frames themselves (a
            tracker keeps a window of them).
        min_frames: The fewest frames a sequence may have (SeqNet's temporal filter length; 1 for the others).
        out_dim: Length of the output descriptor.
        d_o: Width of what the encoder reads per node (``x_s``; the keypoint descriptors for the floor) or per frame
            (the frame descriptors, for encoders that read only those).
    """

    uses_frame_descriptors: ClassVar[bool] = False
    uses_node_features: ClassVar[bool] = True
    uses_node_locations: ClassVar[bool] = False
    uses_keypoints: ClassVar[bool] = False
    supports_frame_sums: ClassVar[bool] = False
    streams: ClassVar[bool] = False
    min_frames: int = 1

    def __init__(self, d_o: int, out_dim: int) -> None:
        super().__init__()
        if d_o < 1:
            raise ValueError(f"{type(self).__name__}: d_o must be >= 1, got {d_o}")
        self.d_o = d_o
        self.out_dim = out_dim

    def forward(self, feats: NodeFeatures | None, batch: Batch, frame_descriptors: Tensor | None = None) -> Tensor:
        """One unit descriptor per sequence of ``batch``.

        Args:
            feats: The frozen graph encoder's node features of the batch's nodes, ``x_s`` and ``x_l`` ``[N, D_o]``
                (None for frame models without nodes, e.g. NetVLAD, whose encoders read only the frame
                descriptors).
            batch: A `Batch` of `ObjectSequence` objects (`airobject_pyg.sequence.collate`): ``batch.batch``
                maps nodes to sequences, ``batch.frame`` nodes to the batch's frames.
            frame_descriptors: The stage-1 unit descriptor of every frame of the batch ``[F, D]``, for encoders
                with ``uses_frame_descriptors``; the others ignore it.

        Returns:
            ``[B, out_dim]``, unit rows, one per sequence in batch order.

        Raises:
            ValueError: An input has the wrong shape or is missing (`check_inputs`; the message names it).
        """
        raise NotImplementedError(f"{type(self).__name__} does not implement forward")

    def check_inputs(self, feats: NodeFeatures | None, batch: Batch, frame_descriptors: Tensor | None) -> None:
        """Validate the arguments of ``forward`` that this encoder reads (shapes named in the error)."""
        owner = type(self).__name__
        check_batch(batch, owner)
        if self.uses_node_features:
            check_node_tensor(feats.x_s, "feats.x_s", batch, self.d_o, owner)
        if self.uses_node_locations:
            check_node_tensor(feats.x_l, "feats.x_l", batch, self.d_o, owner)
        if self.uses_keypoints:
            check_node_tensor(batch.x, "batch.x", batch, self.d_o, owner)
        if self.uses_frame_descriptors:
            check_frame_tensor(frame_descriptors, "frame_descriptors", batch, self.d_o, owner)

    def from_frame_stats(self, stats: FrameStats, sequence: Tensor, num_sequences: int) -> Tensor:
        """The encoder's output from per-frame statistics (stage 2 from cached stage-1 features), for encoders with
        ``supports_frame_sums``.

        Args:
            stats: One row per frame (`FrameStats`).
            sequence: ``[F]`` the sequence of each frame, ``0..num_sequences-1``, sorted (frames grouped sequence by
                sequence, as `airobject_pyg.sequence.collate` orders them).
            num_sequences: B.

        Returns:
            ``[B, out_dim]``, equal to ``forward`` on the same frames' nodes.
        """
        raise NotImplementedError(f"{type(self).__name__} cannot be computed from per-frame statistics")

    def from_frame_sums(
        self, sums: Tensor, counts: Tensor, frame_descriptors: Tensor | None, sequence: Tensor, num_sequences: int
    ) -> Tensor:
        """`from_frame_stats` with the statistics as tensors: ``sums [F, D_o]`` of each frame's ``x_s``,
        ``counts [F]`` its node count, ``frame_descriptors [F, D]`` its 2D descriptor."""
        return self.from_frame_stats(FrameStats(sums, counts, frame_descriptors), sequence, num_sequences)

    def init_from_head(self, head: nn.Module) -> bool:
        """Start from a trained 2D head where the encoder pools with a TCN (``self.tcn``: the attention TCN, the
        temporal GAT, unique features); see `TCN.init_from_head`. Returns whether it took the head's weights."""
        tcn = getattr(self, "tcn", None)
        if tcn is None:
            return False
        return tcn.init_from_head(head)

    def reset_parameters(self) -> None:
        """Re-initialise every learnable sub-module (those that define ``reset_parameters``)."""
        for module in self.children():
            if hasattr(module, "reset_parameters"):
                module.reset_parameters()

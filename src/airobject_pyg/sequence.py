"""The batching contract: one object's frames as one PyG graph, many objects as one `Batch`."""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import Tensor
from torch_geometric.data import Batch, Data


class ObjectSequence(Data):
    """The frames of one object, their graphs concatenated into one disconnected graph.

    Attributes:
        x: Keypoint descriptors ``[N, D_p]``.
        pos: Normalised keypoint positions ``[N, 2]`` in [-1, 1].
        edge_index: Edges inside each frame ``[2, E]``.
        frame: Frame number of every node ``[N]``, ``0..num_frames-1`` within the sequence. When batched it is
            shifted by ``num_frames`` (see `__inc__`), so in a `Batch` it numbers all frames of the batch.
        num_frames: Number of frames (int).
        obj: Object label ``[1]``, unique across the dataset (positives share it).
        video: Video label ``[1]`` (negatives of the paper's protocol share it).
        crop, crop_masked: Optional object-level embeddings, one row per frame ``[num_frames, C]`` (the crop
            embeddings of `airobject_pyg.features.crops`; in a `Batch`, ``[F, C]`` in frame order).

    The node-to-frame attribute is called ``frame`` and not ``frame_index``: PyG shifts every attribute whose name
    contains ``index`` by the node count when batching.
    """

    def __inc__(self, key: str, value, *args, **kwargs):
        if key == "frame":
            return self.num_frames
        return super().__inc__(key, value, *args, **kwargs)


FRAME_ATTRS = ("crop", "crop_masked")
"""Object-level attributes of a frame graph (``[1, C]``) that a sequence stacks into one row per frame."""


def make_sequence(frames: Sequence[Data], obj: int, video: int) -> ObjectSequence:
    """Concatenate single-frame object graphs (each with ``x``, ``pos``, ``edge_index``, optionally the
    `FRAME_ATTRS`, which every frame must then have) into one sequence."""
    if len(frames) == 0:
        raise ValueError("make_sequence needs at least one frame graph, got none")
    per_frame = {}
    for key in FRAME_ATTRS:
        present = [key in g for g in frames]
        if any(present) and not all(present):
            raise ValueError(f"make_sequence: {sum(present)} of {len(frames)} frame graphs have {key!r}; all or none")
        if all(present):
            per_frame[key] = torch.cat([g[key] for g in frames])
    xs, poss, edges, frame = [], [], [], []
    offset = 0
    for t, g in enumerate(frames):
        xs.append(g.x)
        poss.append(g.pos)
        edges.append(g.edge_index + offset)
        frame.append(torch.full((g.num_nodes,), t, dtype=torch.long))
        offset += g.num_nodes
    return ObjectSequence(
        x=torch.cat(xs),
        pos=torch.cat(poss),
        edge_index=torch.cat(edges, dim=1),
        frame=torch.cat(frame),
        num_frames=len(frames),
        obj=torch.tensor([obj]),
        video=torch.tensor([video]),
        **per_frame,
    )


def collate(sequences: Sequence[ObjectSequence]) -> Batch:
    """Batch sequences; ``batch.batch`` maps nodes to sequences and ``batch.frame`` nodes to frames of the batch."""
    return Batch.from_data_list(list(sequences))


def frame_to_sequence(batch: Batch) -> Tensor:
    """Sequence id of every frame of a batch ``[F]`` (frames are numbered sequence by sequence)."""
    num_frames = torch.as_tensor(batch.num_frames, device=batch.x.device).view(-1)
    return torch.repeat_interleave(torch.arange(num_frames.numel(), device=batch.x.device), num_frames)


def total_frames(batch: Batch) -> int:
    """Number of frames in a batch (the ``dim_size`` of per-frame pooling)."""
    return int(torch.as_tensor(batch.num_frames).sum())

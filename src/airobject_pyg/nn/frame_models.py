"""Stage-1 models: a batch of object frames in, one descriptor per frame out.

(SeqNet over their output, the SeqNet baseline's stage 2, is `airobject_pyg.nn.temporal.FrameSeqNet`.)
"""

from __future__ import annotations

import copy
from collections.abc import Iterable
from typing import NamedTuple

import torch
from torch import Tensor, nn
from torch_geometric.data import Batch

from .inference_encoder import InferenceGraphEncoder
from .node_features import NodeFeatures


class FrameOutput(NamedTuple):
    """What a stage-1 model gives.

    Attributes:
        descriptors: Unit descriptors ``[F, D]``, one per frame of the batch.
        nodes: The graph encoder's node features (``None`` for models without one, e.g. NetVLAD).
    """

    descriptors: Tensor
    nodes: NodeFeatures | None


class AirCode(nn.Module):
    """The graph attention encoder with the single-frame head: the paper's "2D baseline" and stage-1 model.

    Args:
        encoder: A `GraphEncoder`.
        head: A `FrameHead`.
    """

    def __init__(self, encoder: nn.Module, head: nn.Module):
        super().__init__()
        self.encoder = encoder
        self.head = head

    @property
    def starts_at_floor(self) -> bool:
        """Whether the untrained model is the untrained floor: the encoder's ``floor_residual`` with an identity
        head (`GraphEncoder`, `FrameHead`)."""
        return bool(getattr(self.encoder, "floor_residual", False)) and getattr(self.head, "init", None) == "identity"

    def forward(self, batch: Batch) -> FrameOutput:
        nodes = self.encoder(batch)
        return FrameOutput(self.head(nodes.x_s, batch), nodes)

    def for_inference(self) -> AirCode:
        """A frozen copy with the encoder's fast inference path (`InferenceGraphEncoder`): the same function as this
        model in eval mode, 2x faster on CPU (benchmarks/encode.py)."""
        fast = AirCode(InferenceGraphEncoder(self.encoder), copy.deepcopy(self.head)).requires_grad_(False).eval()
        # Where it came from, for the key of cached outputs (lightning/frame_cache.py, module_digest); set past
        # nn.Module's __setattr__, so that it is no submodule (outside the copy's state_dict and .to()).
        object.__setattr__(fast, "inference_of", self)
        return fast


class NetVLADFrames(nn.Module):
    """NetVLAD over each frame's keypoint descriptors (the NetVLAD baseline; SeqNet's backbone).

    Args:
        netvlad: A `NetVLAD` layer.
    """

    def __init__(self, netvlad: nn.Module):
        super().__init__()
        self.netvlad = netvlad
        # In the state dict, so that a resumed run does not re-draw the centroids it already trained.
        self.register_buffer("initialised", torch.tensor(False))

    def forward(self, batch: Batch) -> FrameOutput:
        return FrameOutput(self.netvlad(batch.x, batch), None)

    def _load_from_state_dict(self, state_dict, prefix, *args, **kwargs):
        # Checkpoints written before the flag existed hold trained centroids.
        state_dict.setdefault(prefix + "initialised", torch.tensor(True))
        super()._load_from_state_dict(state_dict, prefix, *args, **kwargs)

    @torch.no_grad()
    def initialise(self, batches: Iterable[Batch], max_descriptors: int = 20000, seed: int = 0) -> None:
        """Centroids by k-means on keypoint descriptors of the training data, once (before training starts)."""
        if bool(self.initialised):
            return
        sample, total = [], 0
        for batch in batches:
            sample.append(batch.x)
            total += batch.x.size(0)
            if total >= max_descriptors:
                break
        self.netvlad.init_from(torch.cat(sample)[:max_descriptors], seed=seed)
        self.initialised.fill_(True)


# Checkpoints written before FrameSeqNet moved to nn/temporal/ name it here.
from .temporal.seqnet import FrameSeqNet  # noqa: E402, F401

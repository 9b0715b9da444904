"""Streaming object descriptors: an object's state absorbs one frame at a time.

For the pooled TCN (docs/METHOD.md 1.6) an object's descriptor depends on its frames only through the sum of all
their nodes' structural features and the node count, so the state holds those two and a new frame costs the same
whatever the object has seen: the descriptor equals the batch encoder's over all the object's frames, exactly. The
3D baseline streams the same way (the running sum of the frames' 2D descriptors), as does the frame-normalised TCN
(``normalize_frames``: the running sum of its per-frame unit terms), the untrained floor (the sum of the unit
keypoint descriptors) and the crop embeddings (the sum of the unit per-frame embeddings), and a single-frame method
needs only the last frame. Temporal encoders that cannot stream exactly (attention TCN, temporal GAT, SLP, unique
features, SeqNet) keep the graphs of the object's last ``window`` frames and run the encoder over them: a bounded
cost, and the descriptor of those frames only.

What each method needs of a frame (`StreamingDescriber.usable`): the model's methods and the floor a graph (enough
keypoints in the mask), the crop methods the frame's crop embedding (`airobject_pyg.features.crops`), which every
non-empty mask has. The untrained methods (``floor``, ``crop``, ``crop_masked``) need no model: a describer without
a frame model offers them alone.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor, nn
from torch_geometric.data import Data
from torch_geometric.utils import scatter

from airobject_pyg.features.crops import CROP_KEYS
from airobject_pyg.nn.encoder import inference_autocast
from airobject_pyg.nn.temporal import TCN, MeanOfFrames
from airobject_pyg.sequence import collate, make_sequence, total_frames

MODEL_METHODS = ("temporal", "single_frame", "mean_of_frames")
"""The methods that need a trained frame model (and ``temporal`` its temporal encoder)."""
METHODS = (*MODEL_METHODS, "floor", *CROP_KEYS)


def _add(total: Tensor | None, term: Tensor | None) -> Tensor | None:
    if term is None:
        return total
    return term.clone() if total is None else total + term


@dataclass
class FrameObservation:
    """What one frame tells about one object: its graph, the frozen frame model's outputs and its crop embeddings.

    Attributes:
        graph: The object's graph in the frame (None when too few keypoints fall in its mask).
        sum_x: ``[D_o]`` sum of its nodes' structural features ``x_s`` (None without a graph, a frame model, or for
            frame models without nodes).
        count: Its node count.
        descriptor: ``[D]`` the frame model's unit descriptor (the 2D baseline; None without a graph or a model).
        keypoint_sum: ``[D_p]`` sum of its L2-normalised keypoint descriptors (the untrained floor's state).
        frame_unit: ``[D_o]`` the frame-normalised TCN's term for this frame (`TCN.frame_units`; None otherwise).
        embeddings: The unit crop embeddings by name (`CROP_KEYS`, ``[C]`` each), empty without a crop embedder.
    """

    graph: Data | None
    sum_x: Tensor | None = None
    count: int = 0
    descriptor: Tensor | None = None
    keypoint_sum: Tensor | None = None
    frame_unit: Tensor | None = None
    embeddings: dict[str, Tensor] = field(default_factory=dict)


@dataclass
class ObjectState:
    """An object's running state (see the module docstring); ``frames`` counts the frames it has absorbed."""

    sum_x: Tensor | None = None
    count: int = 0
    descriptor_sum: Tensor | None = None
    keypoint_sum: Tensor | None = None
    frame_unit_sum: Tensor | None = None
    embedding_sums: dict[str, Tensor] = field(default_factory=dict)
    last_descriptor: Tensor | None = None
    frames: int = 0
    window: deque = field(default_factory=deque)

    def add(self, obs: FrameObservation, window: int) -> None:
        """Absorb one frame (constant cost)."""
        self.sum_x = _add(self.sum_x, obs.sum_x)
        self.count += obs.count
        self.descriptor_sum = _add(self.descriptor_sum, obs.descriptor)
        self.keypoint_sum = _add(self.keypoint_sum, obs.keypoint_sum)
        self.frame_unit_sum = _add(self.frame_unit_sum, obs.frame_unit)
        for key, embedding in obs.embeddings.items():
            self.embedding_sums[key] = _add(self.embedding_sums.get(key), embedding)
        if obs.descriptor is not None:
            self.last_descriptor = obs.descriptor
        self.frames += 1
        if obs.graph is not None:
            self.window.append(obs.graph)
            while len(self.window) > window:
                self.window.popleft()


class StreamingDescriber:
    """Descriptors of objects seen one frame at a time, from a trained frame model and temporal encoder.

    Args:
        frame_model: The frozen stage-1 model (eval mode; `AirCode` or `NetVLADFrames`), or None for the untrained
            methods alone.
        temporal: The stage-2 temporal encoder, or None (then not ``temporal``).
        method: ``"temporal"`` (the temporal encoder: exact streaming for the TCN, a window of frames for the
            others), ``"single_frame"`` (the last frame's 2D descriptor, the authors' ``airobj_single_frame``),
            ``"mean_of_frames"`` (the 3D baseline), ``"floor"`` (the untrained floor: the mean of all the object's
            L2-normalised keypoint descriptors, exact), ``"crop"`` / ``"crop_masked"`` (the mean of the object's
            unit box-crop / masked-crop embeddings: an ImageNet CNN's appearance, untrained, as DeepSORT's).
        window: Frames kept per object for temporal encoders that cannot stream exactly.
        device: Where the networks run (and the states are kept).
        bf16: Run the frame model's dense products in bfloat16 (`inference_autocast`); states stay float32.
    """

    def __init__(
        self,
        frame_model: nn.Module | None,
        temporal: nn.Module | None = None,
        method: str = "temporal",
        window: int = 16,
        device: str | torch.device = "cpu",
        bf16: bool = False,
    ) -> None:
        if method not in METHODS:
            raise ValueError(f"method must be one of {METHODS}, got {method!r}")
        if method == "temporal" and temporal is None:
            raise ValueError("method 'temporal' needs a temporal encoder (a stage-2 checkpoint)")
        if method in MODEL_METHODS and frame_model is None:
            raise ValueError(f"method {method!r} needs a trained frame model (a checkpoint)")
        if window < 1:
            raise ValueError(f"window must be >= 1, got {window}")
        self.frame_model = frame_model.eval() if frame_model is not None else None
        self.temporal = temporal.eval() if temporal is not None else None
        self.method = method
        self.window = window
        self.device = torch.device(device)
        self.bf16 = bool(bf16)

    @property
    def exact(self) -> bool:
        """Whether the descriptor covers every frame the object has absorbed (else its last ``window`` frames)."""
        return self.method != "temporal" or type(self.temporal) in (TCN, MeanOfFrames)

    @property
    def keeps_graphs(self) -> bool:
        """Whether observations keep their graphs: the states of a temporal encoder that does not stream exactly
        keep those of their last frames."""
        return self.temporal is not None and type(self.temporal) not in (TCN, MeanOfFrames)

    def usable(self, obs: FrameObservation | None) -> bool:
        """Whether an observation carries what this method describes (see the module docstring)."""
        if obs is None:
            return False
        if self.method in CROP_KEYS:
            return self.method in obs.embeddings
        if self.method == "floor":
            return obs.keypoint_sum is not None
        return obs.descriptor is not None

    @torch.no_grad()
    def observe(self, graphs: list[Data]) -> list[FrameObservation]:
        """One batched pass of the frame model over object graphs (those of one frame, or of many); the graphs'
        crop embeddings (``crop``, ``crop_masked`` ``[1, C]``, as the feature cache attaches them) are carried over.

        Shapes:
            Returns one observation per graph, tensors on the describer's device.
        """
        if not graphs:
            return []
        batch = collate([make_sequence([g], obj=0, video=0) for g in graphs]).to(self.device)
        frames = total_frames(batch)
        counts = torch.bincount(batch.frame, minlength=frames).tolist()
        keypoints = scatter(F.normalize(batch.x.float(), dim=1), batch.frame, dim=0, dim_size=frames, reduce="sum")
        embeddings = {key: batch[key].float() for key in CROP_KEYS if key in batch}
        sums = descriptors = units = None
        if self.frame_model is not None:
            with inference_autocast(self.bf16, self.device.type):
                out = self.frame_model(batch)
            descriptors = out.descriptors.float()
            if out.nodes is not None:
                sums = scatter(out.nodes.x_s.float(), batch.frame, dim=0, dim_size=frames, reduce="sum")
            units = self.temporal.frame_units(sums) if self._frame_normalised_tcn else None
        return [
            FrameObservation(
                g,
                None if sums is None else sums[i],
                counts[i],
                None if descriptors is None else descriptors[i],
                keypoints[i],
                None if units is None else units[i],
                {key: e[i] for key, e in embeddings.items()},
            )
            for i, g in enumerate(graphs)
        ]

    def observe_embeddings(self, embeddings: dict[str, np.ndarray]) -> FrameObservation:
        """The observation of an object without a graph (too few keypoints) from its crop embeddings alone."""
        tensors = {k: torch.as_tensor(v, dtype=torch.float32, device=self.device) for k, v in embeddings.items()}
        return FrameObservation(None, embeddings=tensors)

    @property
    def _frame_normalised_tcn(self) -> bool:
        return self.method == "temporal" and type(self.temporal) is TCN and self.temporal.normalize_frames

    @torch.no_grad()
    def describe(self, states: list[ObjectState]) -> Tensor:
        """The current unit descriptors ``[len(states), D]`` of objects (each has absorbed at least one frame)."""
        if not states:
            raise ValueError("describe needs at least one object state")
        if self.method == "single_frame":
            return torch.stack([s.last_descriptor for s in states])
        if self.method == "floor":
            return F.normalize(torch.stack([s.keypoint_sum for s in states]), dim=1)
        if self.method in CROP_KEYS:
            return F.normalize(torch.stack([s.embedding_sums[self.method] for s in states]), dim=1)
        # Exact types, as `exact` says: a subclass may compute something the running sums do not give.
        if self.method == "mean_of_frames" or type(self.temporal) is MeanOfFrames:
            return F.normalize(torch.stack([s.descriptor_sum for s in states]), dim=1)
        if self._frame_normalised_tcn:  # the mean of the per-frame unit terms, kept as a running sum
            return F.normalize(torch.stack([s.frame_unit_sum for s in states]), dim=1)
        if type(self.temporal) is TCN:
            sums = torch.stack([s.sum_x for s in states])
            counts = torch.tensor([s.count for s in states], device=sums.device)
            sequence = torch.arange(len(states), device=sums.device)
            return self.temporal.from_frame_sums(sums, counts, None, sequence, len(states))
        sequences = [make_sequence(list(s.window), obj=0, video=0) for s in states]
        batch = collate(sequences).to(self.device)
        with inference_autocast(self.bf16, self.device.type):
            out = self.frame_model(batch)
            fd = out.descriptors if getattr(self.temporal, "uses_frame_descriptors", False) else None
            return self.temporal(out.nodes, batch, fd).float()

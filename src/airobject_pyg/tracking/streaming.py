"""Streaming object descriptors: an object's state absorbs one frame at a time.

For the pooled TCN (docs/METHOD.md 1.6) an object's descriptor depends on its frames only through the sum of all
their nodes' structural features and the node count, so the state holds those two and a new frame costs the same
whatever the object has seen: the descriptor equals the batch encoder's over all the object's frames, exactly. The
3D baseline streams the same way (the running sum of the frames' 2D descriptors), as does the frame-normalised TCN
(``normalize_frames``: the running sum of its per-frame unit terms), and a single-frame method needs
only the last frame. Temporal encoders that cannot stream exactly (attention TCN, temporal GAT, SLP, unique
features, SeqNet) keep the graphs of the object's last ``window`` frames and run the encoder over them: a bounded
cost, and the descriptor of those frames only.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

import torch
import torch.nn.functional as F
from torch import Tensor, nn
from torch_geometric.data import Data
from torch_geometric.utils import scatter

from airobject_pyg.nn.encoder import inference_autocast
from airobject_pyg.nn.temporal import TCN, MeanOfFrames
from airobject_pyg.sequence import collate, make_sequence, total_frames

METHODS = ("temporal", "single_frame", "mean_of_frames", "floor")


@dataclass
class FrameObservation:
    """What one frame tells about one object: its graph and the frozen frame model's outputs for it.

    Attributes:
        graph: The object's graph in the frame.
        sum_x: ``[D_o]`` sum of its nodes' structural features ``x_s`` (None for frame models without nodes).
        count: Its node count.
        descriptor: ``[D]`` the frame model's unit descriptor (the 2D baseline).
        keypoint_sum: ``[D_p]`` sum of its L2-normalised keypoint descriptors (the untrained floor's state).
        frame_unit: ``[D_o]`` the frame-normalised TCN's term for this frame (`TCN.frame_units`; None otherwise).
    """

    graph: Data
    sum_x: Tensor | None
    count: int
    descriptor: Tensor
    keypoint_sum: Tensor | None = None
    frame_unit: Tensor | None = None


@dataclass
class ObjectState:
    """An object's running state (see the module docstring); ``frames`` counts the frames it has absorbed."""

    sum_x: Tensor | None = None
    count: int = 0
    descriptor_sum: Tensor | None = None
    keypoint_sum: Tensor | None = None
    frame_unit_sum: Tensor | None = None
    last_descriptor: Tensor | None = None
    frames: int = 0
    window: deque = field(default_factory=deque)

    def add(self, obs: FrameObservation, window: int) -> None:
        """Absorb one frame (constant cost)."""
        if obs.sum_x is not None:
            self.sum_x = obs.sum_x.clone() if self.sum_x is None else self.sum_x + obs.sum_x
        self.count += obs.count
        self.descriptor_sum = (
            obs.descriptor.clone() if self.descriptor_sum is None else self.descriptor_sum + obs.descriptor
        )
        if obs.keypoint_sum is not None:
            kp = self.keypoint_sum
            self.keypoint_sum = obs.keypoint_sum.clone() if kp is None else kp + obs.keypoint_sum
        if obs.frame_unit is not None:
            fu = self.frame_unit_sum
            self.frame_unit_sum = obs.frame_unit.clone() if fu is None else fu + obs.frame_unit
        self.last_descriptor = obs.descriptor
        self.frames += 1
        self.window.append(obs.graph)
        while len(self.window) > window:
            self.window.popleft()


class StreamingDescriber:
    """Descriptors of objects seen one frame at a time, from a trained frame model and temporal encoder.

    Args:
        frame_model: The frozen stage-1 model (eval mode; `AirCode` or `NetVLADFrames`).
        temporal: The stage-2 temporal encoder, or None (then only ``single_frame`` and ``mean_of_frames``).
        method: ``"temporal"`` (the temporal encoder: exact streaming for the TCN, a window of frames for the
            others), ``"single_frame"`` (the last frame's 2D descriptor, the authors' ``airobj_single_frame``) or
            ``"mean_of_frames"`` (the 3D baseline) or ``"floor"`` (the untrained floor: the mean of all the object's
            L2-normalised keypoint descriptors, exact).
        window: Frames kept per object for temporal encoders that cannot stream exactly.
        device: Where the networks run.
        bf16: Run the frame model's dense products in bfloat16 (`inference_autocast`); states stay float32.
    """

    def __init__(
        self,
        frame_model: nn.Module,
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
        if window < 1:
            raise ValueError(f"window must be >= 1, got {window}")
        self.frame_model = frame_model.eval()
        self.temporal = temporal.eval() if temporal is not None else None
        self.method = method
        self.window = window
        self.device = torch.device(device)
        self.bf16 = bool(bf16)

    @property
    def exact(self) -> bool:
        """Whether the descriptor covers every frame the object has absorbed (else its last ``window`` frames)."""
        return self.method != "temporal" or type(self.temporal) in (TCN, MeanOfFrames)

    @torch.no_grad()
    def observe(self, graphs: list[Data]) -> list[FrameObservation]:
        """One batched pass of the frame model over the graphs of every object of one frame."""
        if not graphs:
            return []
        batch = collate([make_sequence([g], obj=0, video=0) for g in graphs]).to(self.device)
        with inference_autocast(self.bf16, self.device.type):
            out = self.frame_model(batch)
        frames = total_frames(batch)
        counts = torch.bincount(batch.frame, minlength=frames).tolist()
        sums = None
        if out.nodes is not None:
            sums = scatter(out.nodes.x_s.float(), batch.frame, dim=0, dim_size=frames, reduce="sum")
        keypoints = scatter(F.normalize(batch.x.float(), dim=1), batch.frame, dim=0, dim_size=frames, reduce="sum")
        units = self.temporal.frame_units(sums) if self._frame_normalised_tcn else None
        return [
            FrameObservation(
                g,
                None if sums is None else sums[i],
                counts[i],
                out.descriptors[i].float(),
                keypoints[i],
                None if units is None else units[i],
            )
            for i, g in enumerate(graphs)
        ]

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
        # Exact types, as `exact` says: a subclass may compute something the running sums do not give.
        if self.method == "mean_of_frames" or type(self.temporal) is MeanOfFrames:
            return F.normalize(torch.stack([s.descriptor_sum for s in states]), dim=1)
        if self._frame_normalised_tcn:  # the mean of the per-frame unit terms, kept as a running sum
            return F.normalize(torch.stack([s.frame_unit_sum for s in states]), dim=1)
        if type(self.temporal) is TCN:
            sums = torch.stack([s.sum_x for s in states])
            counts = torch.tensor([s.count for s in states], device=sums.device)
            return self.temporal.from_frame_sums(sums, counts, None, torch.arange(len(states)), len(states))
        sequences = [make_sequence(list(s.window), obj=0, video=0) for s in states]
        batch = collate(sequences).to(self.device)
        with inference_autocast(self.bf16, self.device.type):
            out = self.frame_model(batch)
            fd = out.descriptors if getattr(self.temporal, "uses_frame_descriptors", False) else None
            return self.temporal(out.nodes, batch, fd).float()

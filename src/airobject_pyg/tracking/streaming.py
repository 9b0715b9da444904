"""Streaming object descriptors: an object's state absorbs one frame at a time.

The descriptors come from the encoders' own pooling (`airobject_pyg.nn.temporal.pooled.PooledEncoder`): a frame's
objects are observed in one batched pass of the frame model, which gives each object its row of the frame's
statistics (`FrameStats`: the sum of its nodes' ``x_s``, its node count, its 2D descriptor, its keypoints); an
object's state starts as ``encoder.init_state(1, device)``, absorbs each frame by ``encoder.update(state, row)`` in
constant time whatever it has seen, and ``encoder.readout(state)`` is its descriptor: after every frame the batch
encoder's over all the frames it has absorbed (tests/test_tracking.py). That covers the temporal encoders that
stream (``streams``: the TCN in both forms, SLP, the 3D baseline, SeqNet of kernel 1), ``mean_of_frames`` (the 3D
baseline, `MeanOfFrames`) and ``floor`` (the untrained floor, `MeanDescriptor`). The crop methods keep the running
sum of the unit per-frame embeddings (the crop floors' mean, `airobject_pyg.inference.mean_of_frame_rows`), and
``single_frame`` needs only the last frame. Temporal encoders that cannot stream (attention TCN, temporal GAT,
unique features, SLP & SeqNet, SeqNet with a longer filter) keep the graphs of the object's last ``window`` frames
and run the frame model and encoder over them: a bounded cost, and the descriptor of those frames only (SeqNet's
filter of ``k`` frames reads an object seen fewer times with its first frame repeated in front).

What each method needs of a frame (`StreamingDescriber.usable`): the model's methods and the floor a graph (enough
keypoints in the mask), the crop methods the frame's crop embedding (`airobject_pyg.features.crops`), which every
non-empty mask has. The untrained methods (``floor``, ``crop``, ``crop_masked``) need no model: a describer without
a frame model offers them alone. The method names are `airobject_pyg.inference.METHODS`.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor, nn
from torch_geometric.data import Data

from airobject_pyg.features.crops import CROP_KEYS
from airobject_pyg.inference import DESCRIPTOR_METHODS, MODEL_METHODS
from airobject_pyg.nn.encoder import inference_autocast
from airobject_pyg.nn.node_features import NodeFeatures
from airobject_pyg.nn.temporal import MeanDescriptor, MeanOfFrames, PooledEncoder
from airobject_pyg.nn.temporal.stats import FrameStats, frame_stats
from airobject_pyg.sequence import collate, make_sequence


@dataclass
class FrameObservation:
    """What one frame tells about one object: its graph, its row of the frame's statistics and its crop embeddings.

    Attributes:
        graph: The object's graph in the frame (None when too few keypoints fall in its mask, or when the describer
            does not keep graphs).
        stats: Its row of the frame's `FrameStats` (one row: ``sums`` None without a frame model or for frame
            models without nodes, ``descriptors`` None without a frame model); None without a graph.
        embeddings: The unit crop embeddings by name (`CROP_KEYS`, ``[C]`` each), empty without a crop embedder.
        terms: Its state rows by pooled encoder (`StreamingDescriber.terms`), computed at first use.
    """

    graph: Data | None
    stats: FrameStats | None = None
    embeddings: dict[str, Tensor] = field(default_factory=dict)
    terms: dict[nn.Module, Tensor] = field(default_factory=dict, repr=False, compare=False)

    @property
    def descriptor(self) -> Tensor | None:
        """``[D]`` the frame model's unit descriptor of the object (None without a graph or a model)."""
        if self.stats is None or self.stats.descriptors is None:
            return None
        return self.stats.descriptors[0]


@dataclass
class ObjectState:
    """An object's running state (see the module docstring); ``frames`` counts the frames it has absorbed.

    Attributes:
        pooled: ``[1, S + 1]`` the pooled encoder's state (`PooledEncoder.init_state`), None before the first
            frame with a graph and for the methods that do not pool.
        embedding_sums: The running sums of the unit crop embeddings, by name.
        last_descriptor: The last frame's 2D descriptor (``single_frame``).
        window: The graphs of the last frames, for temporal encoders that do not stream.
    """

    pooled: Tensor | None = None
    embedding_sums: dict[str, Tensor] = field(default_factory=dict)
    last_descriptor: Tensor | None = None
    frames: int = 0
    window: deque = field(default_factory=deque)


class StreamingDescriber:
    """Descriptors of objects seen one frame at a time, from a trained frame model and temporal encoder.

    Args:
        frame_model: The frozen stage-1 model (eval mode; `AirCode` or `NetVLADFrames`), or None for the untrained
            methods alone.
        temporal: The stage-2 temporal encoder, or None (then not ``temporal``).
        method: ``"temporal"`` (the temporal encoder: exact streaming where it ``streams``, a window of frames for
            the others), ``"single_frame"`` (the last frame's 2D descriptor, the authors' ``airobj_single_frame``),
            ``"mean_of_frames"`` (the 3D baseline), ``"floor"`` (the untrained floor: the mean of all the object's
            L2-normalised keypoint descriptors, exact), ``"crop"`` / ``"crop_masked"`` (the mean of the object's
            unit box-crop / masked-crop embeddings: an ImageNet CNN's appearance, untrained, as DeepSORT's).
        window: Frames kept per object for temporal encoders that cannot stream.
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
        if method not in DESCRIPTOR_METHODS:
            raise ValueError(f"method must be one of {DESCRIPTOR_METHODS}, got {method!r}")
        if method == "temporal" and temporal is None:
            raise ValueError("method 'temporal' needs a temporal encoder (a stage-2 checkpoint)")
        if method in MODEL_METHODS and frame_model is None:
            raise ValueError(f"method {method!r} needs a trained frame model (a checkpoint)")
        if window < 1:
            raise ValueError(f"window must be >= 1, got {window}")
        if method == "temporal" and window < temporal.min_frames:
            raise ValueError(
                f"window={window} is shorter than the temporal encoder's {temporal.min_frames} frames (SeqNet's "
                "temporal filter): give window >= that"
            )
        self.frame_model = frame_model.eval() if frame_model is not None else None
        self.temporal = temporal.eval() if temporal is not None else None
        self.method = method
        self.window = window
        self.device = torch.device(device)
        self.bf16 = bool(bf16)
        self._encoder: PooledEncoder | None = self.temporal if method == "temporal" and self.exact else None

    def for_method(self, method: str) -> StreamingDescriber:
        """A describer of another method over the same networks, device and settings."""
        return type(self)(self.frame_model, self.temporal, method, self.window, self.device, self.bf16)

    @property
    def exact(self) -> bool:
        """Whether the descriptor covers every frame the object has absorbed (else its last ``window`` frames)."""
        return self.method != "temporal" or bool(self.temporal.streams)

    @property
    def keeps_graphs(self) -> bool:
        """Whether observations keep their graphs: the states of a temporal encoder that does not stream keep those
        of their last frames."""
        return not self.exact

    def pooling(self, stats: FrameStats) -> PooledEncoder | None:
        """The pooled encoder of the method (`PooledEncoder`), None for ``single_frame``, the crop methods and a
        temporal encoder that does not stream; the floor's and the 3D baseline's are built at the first frame's
        statistics, which give their widths."""
        if self._encoder is None and self.method == "floor":
            self._encoder = MeanDescriptor(stats.keypoints.shape[1]).to(self.device)
        elif self._encoder is None and self.method == "mean_of_frames":
            self._encoder = MeanOfFrames(stats.descriptors.shape[1]).to(self.device)
        return self._encoder

    def usable(self, obs: FrameObservation | None) -> bool:
        """Whether an observation carries what this method describes (see the module docstring)."""
        if obs is None:
            return False
        if self.method in CROP_KEYS:
            return self.method in obs.embeddings
        if self.method == "floor":
            return obs.stats is not None
        return obs.descriptor is not None

    @torch.no_grad()
    def observe(self, graphs: list[Data]) -> list[FrameObservation]:
        """One batched pass of the frame model over object graphs (those of one frame, or of many): each graph's
        row of the statistics (`frame_stats`, in float32); the graphs' crop embeddings (``crop``, ``crop_masked``
        ``[1, C]``, as the feature cache attaches them) are carried over.

        Shapes:
            Returns one observation per graph, tensors on the describer's device.
        """
        if not graphs:
            return []
        batch = collate([make_sequence([g], obj=0, video=0) for g in graphs]).to(self.device)
        embeddings = {key: batch[key].float() for key in CROP_KEYS if key in batch}
        nodes = descriptors = None
        if self.frame_model is not None:
            with inference_autocast(self.bf16, self.device.type):
                out = self.frame_model(batch)
            descriptors = out.descriptors.float()
            if out.nodes is not None:
                nodes = NodeFeatures(out.nodes.x_s.float(), out.nodes.x_l.float())
        stats = frame_stats(batch, nodes, descriptors, keypoints=True)
        return [
            FrameObservation(g, stats[i], {key: e[i] for key, e in embeddings.items()}) for i, g in enumerate(graphs)
        ]

    def observe_embeddings(self, embeddings: dict[str, np.ndarray]) -> FrameObservation:
        """The observation of an object without a graph (too few keypoints) from its crop embeddings alone."""
        tensors = {k: torch.as_tensor(v, dtype=torch.float32, device=self.device) for k, v in embeddings.items()}
        return FrameObservation(None, embeddings=tensors)

    @torch.no_grad()
    def terms(self, encoder: PooledEncoder, obs: FrameObservation) -> Tensor:
        """The observation's state row ``[1, S + 1]`` for ``encoder`` (`PooledEncoder.terms`), computed once per
        observation and kept on it: a tracker adds each observation twice (to its one-frame query and to the track
        it joins), and `track_eval` replays the same observations under every setting it tries, where the TCN's
        per-frame map was 9 of every 10 seconds."""
        rows = obs.terms.get(encoder)
        if rows is None:
            rows = obs.terms[encoder] = encoder.terms(obs.stats)
        return rows

    @torch.no_grad()
    def add(self, state: ObjectState, obs: FrameObservation) -> None:
        """Absorb one frame into an object's state (constant cost; the window's graphs bounded by ``window``)."""
        if obs.stats is not None:
            encoder = self.pooling(obs.stats)
            if encoder is not None:
                if state.pooled is None:
                    state.pooled = encoder.init_state(1, self.device)
                state.pooled = encoder.update(state.pooled, obs.stats, self.terms(encoder, obs))
            if obs.descriptor is not None:
                state.last_descriptor = obs.descriptor
        for key, embedding in obs.embeddings.items():
            total = state.embedding_sums.get(key)
            state.embedding_sums[key] = embedding.clone() if total is None else total + embedding
        state.frames += 1
        if obs.graph is not None:
            state.window.append(obs.graph)
            while len(state.window) > self.window:
                state.window.popleft()

    @torch.no_grad()
    def merge(self, into: ObjectState, other: ObjectState) -> None:
        """``into`` absorbs every frame ``other`` has absorbed, as if ``other``'s frames had been added after its own
        (a tracker found them to be one object): the pooled states and crop sums add (exact: a state is a sum over
        frames), the last descriptor is ``other``'s, the window is both windows' frames in order, bounded."""
        if other.pooled is not None:
            into.pooled = other.pooled.clone() if into.pooled is None else into.pooled + other.pooled
        for key, total in other.embedding_sums.items():
            mine = into.embedding_sums.get(key)
            into.embedding_sums[key] = total.clone() if mine is None else mine + total
        if other.last_descriptor is not None:
            into.last_descriptor = other.last_descriptor
        into.frames += other.frames
        into.window.extend(other.window)
        while len(into.window) > self.window:
            into.window.popleft()

    @torch.no_grad()
    def describe(self, states: list[ObjectState]) -> Tensor:
        """The current unit descriptors ``[len(states), D]`` of objects (each has absorbed a frame that this method
        reads)."""
        if not states:
            raise ValueError("describe needs at least one object state")
        if self.method == "single_frame":
            return torch.stack([s.last_descriptor for s in states])
        if self.method in CROP_KEYS:
            return F.normalize(torch.stack([s.embedding_sums[self.method] for s in states]), dim=1)
        if self._encoder is not None:
            return self._encoder.readout(torch.cat([s.pooled for s in states]))
        # A window shorter than the encoder reads (SeqNet's filter over an object's first frames) is read with its
        # first frame repeated in front: the object as first seen, held still until it has enough frames.
        need = self.temporal.min_frames
        windows = [[s.window[0]] * (need - len(s.window)) + list(s.window) for s in states]
        sequences = [make_sequence(w, obj=0, video=0) for w in windows]
        batch = collate(sequences).to(self.device)
        with inference_autocast(self.bf16, self.device.type):
            out = self.frame_model(batch)
            fd = out.descriptors if self.temporal.uses_frame_descriptors else None
            return self.temporal(out.nodes, batch, fd).float()

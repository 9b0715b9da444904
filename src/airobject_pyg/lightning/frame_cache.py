"""Stage 2 from cached stage-1 features: the frozen frame model's per-frame outputs, computed once per run.

With the graph encoder frozen (and in eval mode: BatchNorm uses its running averages, attention stays inside each
frame's graph), a frame's node features depend on that frame's keypoints only. The temporal encoders that pool per
frame before anything else (`PooledEncoder`: `TCN`, `SLP`, `MeanOfFrames`, `FrameSeqNet`; and `ConcatSLPSeqNet`,
made of two of them) need only, per frame, the sum of its nodes' ``x_s``, its node count and its descriptor
(`FrameStats`, `TemporalEncoder.from_frame_stats`). So those are computed once for every frame of every training
track, and each stage-2 step gathers its sequences' rows instead of re-running the encoder. The same rows describe
evaluation items of any length (`airobject_pyg.inference.Describer` with a ``frame_cache``): stage 2's validation
passes and an evaluation's sequence lengths run the frame model once.

The encoders that read every node (`AttentionTCN`, `TemporalGAT`, `UniqueFeaturesTCN`) get the nodes themselves:
`NodeFeatureCache` keeps every frame's ``x_s`` and ``x_l`` (read by encoders with ``uses_node_locations``) in float16,
half the memory of float32 (the descriptors from it differ from the model's by float16 rounding, about 1e-3 of
their scale: tested), so their stage 2 and evaluations run the frame model once too.

`load_or_build` keeps either on disk, keyed by the content of the frame model (its weights; its fused inference copy
has its key) and of the tracks (every tensor of every frame graph), so that the runs over one stage-1 model (the
temporal ablations of a seed, and their evaluations) compute them once.
"""

from __future__ import annotations

import dataclasses
import hashlib
import logging
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import torch
from torch import Tensor, nn

from ..data.tracks import ObjectTrack
from ..inference import Describer, reads_frame_stats
from ..io import atomic_write
from ..nn.encoder import inference_autocast
from ..nn.node_features import NodeFeatures
from ..nn.temporal.stats import FrameStats, frame_stats
from ..sequence import collate, make_sequence

log = logging.getLogger(__name__)

FORMAT = 1
"""Version of the cached file's content; part of its key."""

NODE_DTYPE = torch.float16
"""How `NodeFeatureCache` stores node features (read back as float32)."""


def _update(digest, tensor: Tensor) -> None:
    tensor = tensor.detach().cpu().contiguous()
    digest.update(f"{tensor.dtype}{tuple(tensor.shape)}".encode())
    if tensor.numel():
        digest.update(tensor.reshape(-1).view(torch.uint8).numpy())


def module_digest(module: nn.Module) -> str:
    """A key of a network's content: its class and every tensor of its state (weights and buffers). A fast
    inference copy (``inference_of``: `AirCode.for_inference`) has its source's key: the same function, so an
    evaluation reads the outputs its training's validation passes kept (equal to float rounding: tested)."""
    source = getattr(module, "inference_of", None)
    if source is not None:
        return module_digest(source)
    digest = hashlib.blake2b(type(module).__qualname__.encode(), digest_size=12)
    for name, tensor in module.state_dict().items():
        digest.update(name.encode())
        _update(digest, tensor)
    return digest.hexdigest()


def tracks_digest(tracks: Sequence[ObjectTrack]) -> str:
    """A key of the frames of some tracks, in order: every tensor attribute of every frame graph (keypoints,
    descriptors, edges, object-level embeddings), so that other features, graphs or frames give another key."""
    digest = hashlib.blake2b(digest_size=12)
    for tr in tracks:
        digest.update(f"track{len(tr.graphs)}".encode())
        for graph in tr.graphs:
            for key in sorted(graph.keys()):
                if isinstance(graph[key], Tensor):
                    digest.update(key.encode())
                    _update(digest, graph[key])
    return digest.hexdigest()


@dataclass
class FrameFeatureCache:
    """Per-frame outputs of a frozen frame model, one row per frame of every track (`frame_offsets` order).

    Attributes:
        sums: ``[K, D_o]`` sum of the frame's nodes' structural features ``x_s`` (``[K, 0]`` for frame models
            without node features, e.g. NetVLAD).
        counts: ``[K]`` the frame's node count.
        descriptors: ``[K, D]`` the frame model's unit descriptor of the frame (the 2D baseline).
    """

    sums: Tensor
    counts: Tensor
    descriptors: Tensor

    def to(self, device: torch.device | str) -> FrameFeatureCache:
        return FrameFeatureCache(self.sums.to(device), self.counts.to(device), self.descriptors.to(device))

    def stats(self, rows: Tensor) -> FrameStats:
        """The `FrameStats` of some frames (``rows``: their indices, e.g. a batch's ``frame_key``)."""
        return FrameStats(self.sums[rows], self.counts[rows], self.descriptors[rows])

    def __len__(self) -> int:
        return int(self.counts.numel())

    @classmethod
    @torch.no_grad()
    def build(
        cls,
        frame_model: nn.Module,
        tracks: Sequence[ObjectTrack],
        batch_size: int = 64,
        device: str = "cpu",
        bf16: bool = False,
    ) -> FrameFeatureCache:
        """Run the frozen frame model once over every frame of ``tracks`` (`_frame_passes`); the rows are stored in
        float32."""
        sums, counts, descriptors = [], [], []
        for batch, out in _frame_passes(frame_model, tracks, batch_size, device, bf16, cls.__name__):
            stats = frame_stats(batch, out.nodes, out.descriptors)
            sums.append(stats.sums.float() if stats.sums is not None else out.descriptors.new_zeros(len(stats), 0))
            counts.append(stats.counts)
            descriptors.append(out.descriptors.float())
        return cls(torch.cat(sums), torch.cat(counts), torch.cat(descriptors))

    @classmethod
    def load_or_build(
        cls,
        frame_model: nn.Module,
        tracks: Sequence[ObjectTrack],
        cache_dir: str | Path | None,
        device: str = "cpu",
        bf16: bool = False,
    ) -> FrameFeatureCache:
        """`build`, kept on disk (`load_or_build`)."""
        return load_or_build(cls, frame_model, tracks, cache_dir, device, bf16)


@dataclass
class NodeFeatureCache:
    """Node features of a frozen frame model, every node of every frame of every track, frames in `frame_offsets`
    order, each frame's nodes in its graph's order: for the temporal encoders that read every node.

    Attributes:
        x_s: ``[N, D_o]`` structural features (`NODE_DTYPE`).
        x_l: ``[N, D_o]`` location features (`NODE_DTYPE`), or None (a frame model without them, or read for an
            encoder that does not use them).
        offsets: ``[K + 1]`` where each frame's nodes start in ``x_s``; the last is N.
        descriptors: ``[K, D]`` the frame model's unit descriptor of each frame (float32).
    """

    x_s: Tensor
    x_l: Tensor | None
    offsets: Tensor
    descriptors: Tensor

    def to(self, device: torch.device | str) -> NodeFeatureCache:
        x_l = None if self.x_l is None else self.x_l.to(device)
        return NodeFeatureCache(self.x_s.to(device), x_l, self.offsets.to(device), self.descriptors.to(device))

    def __len__(self) -> int:
        return int(self.descriptors.size(0))

    def outputs(self, rows: Tensor) -> tuple[NodeFeatures, Tensor]:
        """The node features (float32, the frames' nodes in ``rows`` order, as a batch of those frames holds them)
        and the descriptors of some frames (``rows``: their indices, e.g. a batch's ``frame_key``)."""
        rows = rows.to(self.offsets.device)
        starts, counts = self.offsets[rows], self.offsets[rows + 1] - self.offsets[rows]
        first = torch.cumsum(counts, 0) - counts  # where each frame's nodes start in the output
        index = torch.repeat_interleave(starts - first, counts) + torch.arange(int(counts.sum()), device=rows.device)
        x_l = None if self.x_l is None else self.x_l[index].float()
        return NodeFeatures(self.x_s[index].float(), x_l), self.descriptors[rows]

    @classmethod
    @torch.no_grad()
    def build(
        cls,
        frame_model: nn.Module,
        tracks: Sequence[ObjectTrack],
        batch_size: int = 64,
        device: str = "cpu",
        bf16: bool = False,
    ) -> NodeFeatureCache:
        """Run the frozen frame model once over every frame of ``tracks`` (as `FrameFeatureCache.build`), keeping
        every node's ``x_s``, and its ``x_l`` where the model gives one: one cache serves every encoder that reads
        nodes, with locations or without. The rows are written into tensors of their final size (no second copy
        of gigabytes of nodes to concatenate them)."""
        counts = torch.tensor([g.num_nodes for tr in tracks for g in tr.graphs])
        offsets = torch.cat([counts.new_zeros(1), torch.cumsum(counts, 0)])
        x_s = x_l = None
        descriptors, start = [], 0
        for batch, out in _frame_passes(frame_model, tracks, batch_size, device, bf16, cls.__name__):
            if out.nodes is None or out.nodes.x_s.size(0) != batch.num_nodes:
                raise ValueError(
                    f"NodeFeatureCache needs a frame model with one node feature per keypoint; "
                    f"{type(frame_model).__name__} gives {None if out.nodes is None else out.nodes.x_s.shape}"
                )
            if x_s is None:
                x_s = torch.empty(int(offsets[-1]), out.nodes.x_s.size(1), dtype=NODE_DTYPE)
                if out.nodes.x_l is not None:
                    x_l = torch.empty(int(offsets[-1]), out.nodes.x_l.size(1), dtype=NODE_DTYPE)
            end = start + batch.num_nodes
            x_s[start:end] = out.nodes.x_s
            if x_l is not None:
                x_l[start:end] = out.nodes.x_l
            start = end
            descriptors.append(out.descriptors.float().cpu())
        return cls(x_s, x_l, offsets, torch.cat(descriptors)).to(device)

    @classmethod
    def load_or_build(
        cls,
        frame_model: nn.Module,
        tracks: Sequence[ObjectTrack],
        cache_dir: str | Path | None,
        device: str = "cpu",
        bf16: bool = False,
        locations: bool = False,
    ) -> NodeFeatureCache:
        """`build`, kept on disk (`load_or_build`); without ``locations`` the cache read has no ``x_l`` (the
        encoder does not read it), with them a kept file without ``x_l`` is built again."""
        return load_or_build(cls, frame_model, tracks, cache_dir, device, bf16, locations=locations)


def _frame_passes(
    frame_model: nn.Module, tracks: Sequence[ObjectTrack], batch_size: int, device: str, bf16: bool, owner: str
):
    """Every frame of ``tracks`` through the frozen ``frame_model``, ``batch_size`` frames a pass, under bf16
    autocast with ``bf16`` (as `Describer` runs it): yields each pass's batch and output."""
    if frame_model.training:
        raise ValueError(f"{owner}.build needs the frame model in eval mode (frozen BatchNorm)")
    graphs = [g for tr in tracks for g in tr.graphs]
    if not graphs:
        raise ValueError(f"{owner}.build got no frame")
    for start in range(0, len(graphs), batch_size):
        part = graphs[start : start + batch_size]
        batch = collate([make_sequence([g], obj=0, video=0) for g in part]).to(device)
        with inference_autocast(bf16, torch.device(device).type):
            yield batch, frame_model(batch)


def load_or_build(cache, frame_model, tracks, cache_dir, device: str = "cpu", bf16: bool = False, locations=False):
    """``cache.build(...)`` kept in ``<cache_dir>/<model key>-<tracks key>-<precision>[-nodes]-v<FORMAT>.pt``
    (`module_digest`, `tracks_digest`; written atomically) and read from there when present; ``cache_dir`` None:
    built, not kept. Node features are read memory-mapped (the pages stay on disk until a batch reads them, and the
    system may drop them again); ``locations``: the node cache must hold ``x_l`` (without, it is read without). A
    file that cannot be read or does not fit the tracks is built again."""
    nodes = cache is NodeFeatureCache
    if cache_dir is None:
        built = cache.build(frame_model, tracks, device=device, bf16=bf16)
        return _without_locations(built) if nodes and not locations else built
    stem = f"{module_digest(frame_model)}-{tracks_digest(tracks)}-{'bf16' if bf16 else 'fp32'}"
    path = Path(cache_dir) / f"{stem}{'-nodes' if nodes else ''}-v{FORMAT}.pt"
    frames = sum(len(tr.graphs) for tr in tracks)
    what = "node features" if nodes else "frame outputs"
    if path.is_file():
        try:
            found = _read(cache, path)
            if len(found) != frames:
                log.warning("%s holds %d frames, the tracks %d: built again", path, len(found), frames)
            elif nodes and locations and found.x_l is None:
                log.warning("%s holds no x_l (kept by an earlier version): built again", path)
            else:
                log.info("%s of %d frames from %s", what, frames, path)
                return (_without_locations(found) if nodes and not locations else found).to(device)
        except (OSError, RuntimeError, KeyError, EOFError, TypeError) as err:
            log.warning("%s cannot be read (%s): built again", path, err)
    built = cache.build(frame_model, tracks, device=device, bf16=bf16)
    rows = {f.name: getattr(built, f.name) for f in dataclasses.fields(built)}
    rows = {k: v.cpu() if isinstance(v, Tensor) else v for k, v in rows.items()}
    atomic_write(path, lambda f, rows=rows: torch.save(rows, f))
    log.info("%s of %d frames kept in %s", what, frames, path)
    if not nodes:
        return built
    del built, rows  # the memory-mapped file in their place
    found = _read(cache, path)
    return (found if locations else _without_locations(found)).to(device)


def _read(cache, path: Path):
    return cache(**torch.load(path, map_location="cpu", weights_only=True, mmap=cache is NodeFeatureCache))


def _without_locations(nodes: NodeFeatureCache) -> NodeFeatureCache:
    return dataclasses.replace(nodes, x_l=None)


def cached_describer(
    describer: Describer, tracks: Sequence[ObjectTrack], cache_dir: str | Path | None, device: str = "cpu"
) -> Describer:
    """``describer`` reading its frame model's outputs for ``tracks`` (`load_or_build`, under its own bf16 setting)
    instead of running the model for every batch: per-frame statistics (`FrameFeatureCache`) where its temporal
    encoder pools per frame (`reads_frame_stats`), else every node (`NodeFeatureCache`)."""
    cache = frame_outputs(describer.frame_model, describer.temporal, tracks, cache_dir, device, describer.bf16)
    return describer.with_frame_cache(cache)


def frame_outputs(
    frame_model: nn.Module,
    temporal: nn.Module | None,
    tracks: Sequence[ObjectTrack],
    cache_dir: str | Path | None,
    device: str = "cpu",
    bf16: bool = False,
) -> FrameFeatureCache | NodeFeatureCache:
    """What ``temporal`` needs of the frozen ``frame_model`` for every frame of ``tracks``, computed once (kept on
    disk): `FrameFeatureCache` for the encoders that pool per frame, `NodeFeatureCache` for the others."""
    if reads_frame_stats(temporal):
        return FrameFeatureCache.load_or_build(frame_model, tracks, cache_dir, device, bf16)
    locations = bool(getattr(temporal, "uses_node_locations", False))
    return NodeFeatureCache.load_or_build(frame_model, tracks, cache_dir, device, bf16, locations=locations)

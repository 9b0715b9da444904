"""Trained models over evaluation items: descriptors per method, then the evaluation protocol."""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import Tensor, nn
from torch_geometric.data import Batch
from torch_geometric.utils import scatter

from .eval.protocol import QUERY, REFERENCE, evaluate_descriptors, evaluate_scores
from .features.crops import CROP_KEYS
from .nn.baselines import local_matching_scores
from .nn.encoder import inference_autocast
from .nn.temporal import MeanDescriptor, MeanOfFrames
from .sequence import frame_to_sequence, total_frames


@dataclass
class Descriptors:
    """Descriptors of evaluation items with their labels (one row per item).

    Attributes:
        desc: ``[M, D]`` unit descriptors.
        obj: ``[M]`` object labels.
        video: ``[M]`` video labels.
        side: ``[M]`` `QUERY` or `REFERENCE` (`airobject_pyg.eval.protocol`).
    """

    desc: Tensor
    obj: Tensor
    video: Tensor
    side: Tensor

    @classmethod
    def cat(cls, parts: list[Descriptors]) -> Descriptors:
        return cls(*(torch.cat([getattr(p, k) for p in parts]) for k in ("desc", "obj", "video", "side")))

    def of_videos(self, videos: Tensor) -> Descriptors:
        """The rows of the items of these videos (labels ``[V]``): a part of the set, scored alone."""
        keep = torch.isin(self.video, videos.to(self.video.device))
        return Descriptors(self.desc[keep], self.obj[keep], self.video[keep], self.side[keep])

    def score(self, negatives: str = "within_video") -> dict:
        """The protocol's summary (PR-AUC, best-F1 point, curve) of query against reference items."""
        q, r = self.side == QUERY, self.side == REFERENCE
        return evaluate_descriptors(
            self.desc[q], self.obj[q], self.video[q], self.desc[r], self.obj[r], self.video[r], negatives=negatives
        )


MODEL_METHODS = ("temporal", "single_frame", "mean_of_frames")
"""The methods that describe an object with a trained model: the temporal encoder (a stage-2 checkpoint), the frame
model's descriptor of the last frame, the mean of its frames' descriptors (the 3D baseline; stage 1 or 2)."""
UNTRAINED_METHODS = ("floor", *CROP_KEYS)
"""The methods that need no model: the mean of the object's keypoint descriptors (`FLOOR_NAME`), of its crop
embeddings (`CROP_FLOOR_NAMES`)."""
DESCRIPTOR_METHODS = (*MODEL_METHODS, *UNTRAINED_METHODS)
"""Every way to describe an object; `Describer` reports them all on evaluation items, the tracker's
`airobject_pyg.tracking.StreamingDescriber` one of them."""
METHODS = (*DESCRIPTOR_METHODS, "iou")
"""The methods of the tracking commands: a descriptor, or ``iou`` (no descriptor: the overlap alone). The one list
of method names: the configs' ``method``, the checks and the describer factory read it."""

FLOOR_NAME = "baseline_mean_descriptor"
"""Results name of the untrained floor: what any trained method must beat to have learned something."""

CROP_FLOOR_NAMES = {"crop": "baseline_crop_embedding", "crop_masked": "baseline_crop_masked"}
"""Results names of the second untrained floor, by the batch attribute it is the mean of: an ImageNet CNN's
embedding of the object's box crop (and of the crop with the background masked out), what a user would compute
instead (`airobject_pyg.features.crops`). Reported when the features carry crop embeddings (``features.crops``)."""


def mean_descriptor(batch: Batch) -> Tensor:
    """The untrained floor: the mean of an item's L2-normalised keypoint descriptors (all its frames), L2
    (`MeanDescriptor`, the floor as a pooled temporal encoder).

    Shapes:
        ``batch.x`` ``[N, D_p]`` -> ``[B, D_p]``, one unit row per item.
    """
    return MeanDescriptor(batch.x.size(1))(None, batch)


def mean_of_frame_rows(rows: Tensor, batch: Batch) -> Tensor:
    """The crop floor's pooling: the mean of an item's L2-normalised per-frame rows (e.g. ``batch.crop``), L2.

    Shapes:
        rows ``[F, C]`` (one per frame of the batch) -> ``[B, C]``, one unit row per item.
    """
    mean = scatter(
        F.normalize(rows.float(), dim=1), frame_to_sequence(batch), dim=0, dim_size=batch.num_graphs, reduce="mean"
    )
    return F.normalize(mean, dim=1)


def reads_frame_stats(temporal: nn.Module | None) -> bool:
    """Whether a temporal encoder (None: none) describes a sequence from per-frame statistics alone (`FrameStats`:
    the pooled encoders), so that its describer can read a frame cache instead of running the frame model."""
    return temporal is None or bool(getattr(temporal, "supports_frame_sums", False))


def encode_sequences(temporal: nn.Module, nodes, frame_descriptors: Tensor, batch: Batch) -> Tensor:
    """``temporal``'s descriptors of a batch from its frames' node features and frame descriptors (passed on only
    to encoders with ``uses_frame_descriptors``), whether those come from the frame model or from a cache."""
    fd = frame_descriptors if getattr(temporal, "uses_frame_descriptors", False) else None
    return temporal(nodes, batch, fd)


def frame_labels(batch: Batch) -> tuple[Tensor, Tensor, Tensor]:
    """Object, video and side of every frame of a batch of evaluation items."""
    seq = frame_to_sequence(batch)
    return batch.obj[seq], batch.video[seq], batch.side[seq]


class Describer:
    """Computes every method's descriptors for batches of evaluation items.

    Args:
        frame_model: The stage-1 model (`AirCode` or `NetVLADFrames`), giving `FrameOutput`.
        frame_name: Results name of the single-frame method (e.g. ``"2d_baseline"``, ``"netvlad"``).
        temporal: The stage-2 temporal encoder, or ``None``.
        temporal_name: Results name of the sequence method (e.g. ``"airobject"``).
        mean_name: Results name of the mean of frame descriptors per sequence (``None`` to skip), the
            paper's "3D baseline" when the frame model is AirCode.
        bf16: Run the encoders under bf16 autocast (CPU AMX / GPU).
        floor_name: Results name of the untrained floor (`mean_descriptor`), reported beside every model so that a
            reader sees what training adds; ``None`` to skip (the crop floors, `CROP_FLOOR_NAMES`, too).
        frame_cache: The frame model's outputs for every frame of the items' tracks, rows by the batch's
            ``frame_key``, read instead of running the frame model: per-frame statistics
            (`airobject_pyg.lightning.frame_cache.FrameFeatureCache`) where `reads_frame_stats`, else every node
            (`NodeFeatureCache`). The same descriptors (the frame model in eval mode gives a frame the same outputs
            whatever else is in its batch; node features to float16 rounding), one frame-model pass for every
            sequence length and every validation epoch.
    """

    def __init__(
        self,
        frame_model: nn.Module,
        frame_name: str,
        temporal: nn.Module | None = None,
        temporal_name: str | None = None,
        mean_name: str | None = "3d_baseline",
        bf16: bool = False,
        floor_name: str | None = FLOOR_NAME,
        frame_cache=None,
    ):
        if temporal is not None and not temporal_name:
            raise ValueError("a temporal encoder needs a temporal_name for the results")
        if frame_cache is not None and hasattr(frame_cache, "stats") and not reads_frame_stats(temporal):
            raise ValueError(
                f"{type(temporal).__name__} reads every node: its describer needs a NodeFeatureCache, not per-frame "
                "statistics"
            )
        self.frame_cache = frame_cache
        self.frame_model = frame_model
        self.frame_name = frame_name
        self.temporal = temporal
        self.temporal_name = temporal_name
        self.mean_name = mean_name
        self.bf16 = bf16
        self.floor_name = floor_name

    @property
    def names(self) -> tuple[str, ...]:
        """The results names of every method `__call__` reports, in its order (the crop floors, `CROP_FLOOR_NAMES`,
        only for batches that carry crop embeddings)."""
        floors = (self.floor_name, *CROP_FLOOR_NAMES.values()) if self.floor_name else ()
        return tuple(n for n in (self.frame_name, self.mean_name, *floors, self.temporal_name) if n)

    def for_inference(self, bf16: bool | None = None) -> Describer:
        """The same describer over the frame model's fast inference copy, when it has one (`AirCode`), under bf16
        autocast where ``bf16`` (None: as this one)."""
        fast = getattr(self.frame_model, "for_inference", None)
        frame_model = fast() if fast is not None else self.frame_model
        bf16 = self.bf16 if bf16 is None else bool(bf16)
        return Describer(
            frame_model, self.frame_name, self.temporal, self.temporal_name, self.mean_name, bf16, self.floor_name
        )

    def with_frame_cache(self, frame_cache) -> Describer:
        """This describer reading the frame model's outputs from ``frame_cache`` (see the class)."""
        names = (self.temporal_name, self.mean_name, self.bf16, self.floor_name)
        return Describer(self.frame_model, self.frame_name, self.temporal, *names, frame_cache=frame_cache)

    def frame_outputs(self, batch: Batch) -> tuple[Tensor, Tensor | None]:
        """The frame descriptors ``[F, D]`` (float32) of a batch of items and their sequence descriptors (None
        without a temporal encoder): from the frame cache where it has one, else from the frame model."""
        if self.frame_cache is not None:
            if "frame_key" not in batch:
                raise ValueError("a describer with a frame cache needs items with frame_key (evaluation_items)")
            if hasattr(self.frame_cache, "stats"):  # per-frame statistics
                stats = self.frame_cache.stats(batch.frame_key.to(self.frame_cache.counts.device))
                seq_desc = None
                if self.temporal is not None:
                    seq_desc = self.temporal.from_frame_stats(stats, frame_to_sequence(batch), batch.num_graphs)
                return stats.descriptors.float(), seq_desc
            nodes, descriptors = self.frame_cache.outputs(batch.frame_key)
        else:
            with inference_autocast(self.bf16, batch.x.device.type):
                out = self.frame_model(batch)
            nodes, descriptors = out.nodes, out.descriptors
        seq_desc = None
        if self.temporal is not None:
            with inference_autocast(self.bf16, batch.x.device.type):
                seq_desc = encode_sequences(self.temporal, nodes, descriptors, batch)
        return descriptors.float(), seq_desc

    @torch.no_grad()
    def __call__(self, batch: Batch) -> dict[str, Descriptors]:
        frame_desc, seq_desc = self.frame_outputs(batch)
        obj, video, side = frame_labels(batch)
        result = {self.frame_name: Descriptors(frame_desc, obj, video, side)}
        if self.mean_name:
            mean = MeanOfFrames(frame_desc.size(1))(None, batch, frame_desc)
            result[self.mean_name] = Descriptors(mean, batch.obj, batch.video, batch.side)
        if self.floor_name:
            result[self.floor_name] = Descriptors(mean_descriptor(batch), batch.obj, batch.video, batch.side)
            for key, name in CROP_FLOOR_NAMES.items():
                if key in batch:
                    result[name] = Descriptors(
                        mean_of_frame_rows(batch[key], batch), batch.obj, batch.video, batch.side
                    )
        if seq_desc is not None:
            result[self.temporal_name] = Descriptors(seq_desc.float(), batch.obj, batch.video, batch.side)
        return result

    def run(self, loader: Iterable[Batch], device: torch.device | str = "cpu") -> dict[str, Descriptors]:
        """Descriptors of every item of a loader, per method."""
        parts: dict[str, list[Descriptors]] = {}
        for batch in loader:
            for name, d in self(batch.to(device)).items():
                parts.setdefault(name, []).append(d)
        return {name: Descriptors.cat(p) for name, p in parts.items()}


def local_matching(loader: Iterable[Batch], negatives: str = "within_video") -> dict:
    """The local feature matching baseline: each query frame against each reference frame (mutual nearest
    neighbours of their keypoint descriptors, the inlier ratio as the score); single-frame ground truth.

    Within-video only the pairs of the same video are scored (the protocol never reads the others).
    """
    descs, obj, video, side = [], [], [], []
    for batch in loader:
        counts = torch.bincount(batch.frame, minlength=total_frames(batch)).tolist()
        descs.extend(torch.split(batch.x, counts))
        for store, labels in zip((obj, video, side), frame_labels(batch)):
            store.append(labels)
    obj, video, side = torch.cat(obj), torch.cat(video), torch.cat(side)
    q, r = (side == QUERY).nonzero().flatten(), (side == REFERENCE).nonzero().flatten()
    scores = torch.full((len(q), len(r)), float("nan"))
    groups = [None] if negatives == "cross_video" else video.unique().tolist()
    for v in groups:
        qi = torch.arange(len(q)) if v is None else (video[q] == v).nonzero().flatten()
        ri = torch.arange(len(r)) if v is None else (video[r] == v).nonzero().flatten()
        if len(qi) and len(ri):
            block = local_matching_scores([descs[i] for i in q[qi]], [descs[i] for i in r[ri]])
            scores[qi[:, None], ri[None, :]] = block.float()
    return evaluate_scores(scores, obj[q], video[q], obj[r], video[r], negatives=negatives)

"""The evaluation protocol of the paper (section 4.3) as the authors' code computes it (docs/METHOD.md 3).

Per video, per object, the object's valid frames (enough keypoints inside its mask, see below) in time
order; ``split = n // 2``; objects with ``split < 2`` are skipped; the first ``split`` frames are the query, the
remaining ``n - split`` the reference (so with an odd ``n`` the reference has one frame more, as in the authors'
``range(split)`` / ``range(split, n)``). Each half gives one descriptor (sequence methods), one per chunk of
``seq_len`` consecutive frames (the sequence-length ablation, the last chunk may be shorter) or one per frame
(single-frame methods, ``seq_len = 1``). Every query x reference pair of the same object is a ground-truth pair;
the negatives are the other objects of the same video (the paper) or of the whole set (``cross_video``).

Difference from the authors: they built the evaluation set from 4-frame windows of each video, which drops a
video's trailing frames; this protocol uses every frame it is given, i.e. all frames of the video.

The functions here are model-agnostic: an object's number of valid frames in, its items' sides and frame positions
out (`evaluation_positions`, which `airobject_pyg.lightning.datamodule.evaluation_items` uses); descriptors (or pairwise
scores) and their labels in, `PRCounts` out (`descriptor_counts`, `score_counts`) or straight
to the `pr_summary` (`evaluate_descriptors`, `evaluate_scores`); `ProtocolMetric` gathers the items of a validation
epoch over batches and processes. A frame is valid with at least
`airobject_pyg.data.tracks.MIN_KEYPOINTS` keypoints inside the object's mask.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import Any, Literal

import torch
import torch.nn.functional as F
from torch import Tensor
from torchmetrics import Metric
from torchmetrics.utilities import dim_zero_cat

from airobject_pyg.eval.metrics import DECIMALS, THRESHOLDS, PRCounts, pr_counts, pr_summary

#: The two sides of the protocol, as the ``side`` label of an evaluation item.
QUERY, REFERENCE = 0, 1

Negatives = Literal["within_video", "cross_video"]
NEGATIVES: tuple[str, ...] = ("within_video", "cross_video")

#: Score-matrix elements computed at once; rows are processed in blocks of ``_BLOCK_ELEMENTS // R``.
_BLOCK_ELEMENTS: int = 1 << 22


def split_halves(frames: Sequence[Any]) -> tuple[list, list] | None:
    """Query and reference halves of an object's valid frames, or None when the object is skipped.

    ``split = n // 2``; None when ``split < 2`` (fewer than 4 valid frames); query ``frames[:split]``, reference
    ``frames[split:]`` (the longer half when ``n`` is odd).

    Args:
        frames: The object's valid frames in time order.

    Returns:
        ``(query_frames, reference_frames)`` or None.
    """
    frames = list(frames)
    split = len(frames) // 2
    if split < 2:
        return None
    return frames[:split], frames[split:]


def _check_seq_len(seq_len: int | None) -> None:
    if seq_len is not None and (isinstance(seq_len, bool) or not isinstance(seq_len, int) or seq_len < 1):
        raise ValueError(f"seq_len must be a positive int or None (the whole half), got {seq_len!r}")


def chunk(frames: Sequence[Any], seq_len: int | None) -> list[list]:
    """Consecutive chunks of ``seq_len`` frames (the last may be shorter); None keeps the frames as one chunk.

    Args:
        frames: Frames in time order.
        seq_len: Chunk length, or None for one chunk of all frames.

    Returns:
        The chunks, in order; empty for no frames.
    """
    _check_seq_len(seq_len)
    frames = list(frames)
    if not frames:
        return []
    if seq_len is None:
        return [frames]
    return [frames[start : start + seq_len] for start in range(0, len(frames), seq_len)]


def evaluation_positions(num_frames: int, seq_len: int | None = None) -> list[tuple[int, list[int]]]:
    """The evaluation items of one object with ``num_frames`` valid frames: ``(side, positions)`` per item.

    The query half then the reference half (`split_halves`), each cut into chunks of ``seq_len`` (`chunk`); empty
    for an object with fewer than 4 valid frames. This is what `airobject_pyg.lightning.datamodule.evaluation_items`
    turns into the graphs that every reported number is computed from.
    """
    halves = split_halves(range(num_frames))
    if halves is None:
        return []
    return [(side, part) for side, half in zip((QUERY, REFERENCE), halves) for part in chunk(half, seq_len)]


def check_negatives(negatives: str) -> None:
    """Raise a `ValueError` unless ``negatives`` is one of `NEGATIVES`."""
    if negatives not in NEGATIVES:
        raise ValueError(f"negatives must be one of {NEGATIVES}, got {negatives!r}")


def _check_labels(name: str, labels: Tensor, length: int) -> None:
    if not isinstance(labels, Tensor) or labels.dim() != 1 or labels.numel() != length:
        shape = tuple(labels.shape) if isinstance(labels, Tensor) else type(labels).__name__
        raise ValueError(f"{name} must be a 1-D tensor of {length} labels, got {shape}")
    if labels.is_floating_point() or labels.is_complex():
        raise ValueError(f"{name} must hold integer labels, got {labels.dtype}")


def pair_masks(
    query_obj: Tensor, query_video: Tensor, ref_obj: Tensor, ref_video: Tensor, negatives: Negatives = "within_video"
) -> tuple[Tensor, Tensor | None]:
    """Ground-truth and participating pairs of a query x reference block.

    Args:
        query_obj: Object label of each query ``[Q]``.
        query_video: Video label of each query ``[Q]``.
        ref_obj: Object label of each reference ``[R]``.
        ref_video: Video label of each reference ``[R]``.
        negatives: ``"within_video"``: only pairs of the same video take part; ``"cross_video"``: all pairs.

    Returns:
        ``(positive [Q, R], valid [Q, R] or None for all pairs)``, bool; positive is same object and same video.
    """
    check_negatives(negatives)
    same_video = query_video[:, None] == ref_video[None, :]
    positive = (query_obj[:, None] == ref_obj[None, :]) & same_video
    return positive, (same_video if negatives == "within_video" else None)


def _sum_counts(counts: Iterable[PRCounts], num_thresholds: int, device: torch.device) -> PRCounts:
    tp = torch.zeros(num_thresholds, dtype=torch.long, device=device)
    matches = torch.zeros(num_thresholds, dtype=torch.long, device=device)
    gt = torch.zeros((), dtype=torch.long, device=device)
    for part in counts:
        tp += part.tp
        matches += part.matches
        gt += part.gt
    return PRCounts(tp=tp, matches=matches, gt=gt)


def _check_desc(name: str, desc: Tensor) -> None:
    if not isinstance(desc, Tensor) or desc.dim() != 2 or not desc.is_floating_point():
        shape = tuple(desc.shape) if isinstance(desc, Tensor) else type(desc).__name__
        raise ValueError(f"{name} must be a float tensor [N, D], got {shape}")
    if not torch.isfinite(desc).all():
        raise ValueError(f"{name} contains NaN or infinite values")


def _blocks(num_rows: int, num_cols: int) -> Iterable[slice]:
    step = max(1, _BLOCK_ELEMENTS // max(1, num_cols))
    for start in range(0, num_rows, step):
        yield slice(start, min(start + step, num_rows))


def descriptor_counts(
    query_desc: Tensor,
    query_obj: Tensor,
    query_video: Tensor,
    ref_desc: Tensor,
    ref_obj: Tensor,
    ref_video: Tensor,
    negatives: Negatives = "within_video",
    thresholds: Tensor = THRESHOLDS,
    decimals: int | None = DECIMALS,
) -> PRCounts:
    """PR counts of query against reference descriptors under the cosine similarity.

    Descriptors are L2-normalised here (a zero descriptor scores 0 against everything). Within-video, each video's
    query x reference block is scored on its own and the counts are summed (the same counts as masking the full
    matrix, without building it); cross-video, the full matrix is scored in row blocks.

    Args:
        query_desc: Query descriptors ``[Q, D]``.
        query_obj: Object label per query ``[Q]``, integer; positives share ``(video, obj)``.
        query_video: Video label per query ``[Q]``, integer.
        ref_desc: Reference descriptors ``[R, D]``.
        ref_obj: Object label per reference ``[R]``.
        ref_video: Video label per reference ``[R]``.
        negatives: ``"within_video"`` (the paper) or ``"cross_video"``.
        thresholds: Strictly increasing thresholds ``[T]``.
        decimals: Rounding of the similarities before comparison (see `pr_counts`).

    Returns:
        `PRCounts` summed over all blocks.
    """
    check_negatives(negatives)
    _check_desc("query_desc", query_desc)
    _check_desc("ref_desc", ref_desc)
    # Unit vectors in at least float32, both sides in one dtype on the queries' device.
    dtype = torch.promote_types(torch.promote_types(query_desc.dtype, ref_desc.dtype), torch.float32)
    query = F.normalize(query_desc.detach().to(dtype), dim=1)
    ref = F.normalize(ref_desc.detach().to(device=query.device, dtype=dtype), dim=1)
    if query.shape[1] != ref.shape[1]:
        raise ValueError(
            f"query_desc and ref_desc must have the same dimension, got {query.shape[1]} and {ref.shape[1]}"
        )
    _check_labels("query_obj", query_obj, query.shape[0])
    _check_labels("query_video", query_video, query.shape[0])
    _check_labels("ref_obj", ref_obj, ref.shape[0])
    _check_labels("ref_video", ref_video, ref.shape[0])
    query_obj, query_video = query_obj.to(query.device), query_video.to(query.device)
    ref_obj, ref_video = ref_obj.to(query.device), ref_video.to(query.device)

    def block_counts(q_rows: Tensor, r_rows: Tensor) -> Iterable[PRCounts]:
        # Every pair of a block takes part: a within-video block holds one video, a cross-video block all of them.
        for rows in _blocks(q_rows.numel(), r_rows.numel()):
            q = q_rows[rows]
            positive, _ = pair_masks(query_obj[q], query_video[q], ref_obj[r_rows], ref_video[r_rows], "cross_video")
            yield pr_counts(query[q] @ ref[r_rows].T, positive, None, thresholds, decimals)

    def all_counts() -> Iterable[PRCounts]:
        if negatives == "cross_video":
            device = query.device
            yield from block_counts(
                torch.arange(query.shape[0], device=device), torch.arange(ref.shape[0], device=device)
            )
            return
        videos = torch.unique(torch.cat([query_video, ref_video]))
        q_group = torch.searchsorted(videos, query_video)
        r_group = torch.searchsorted(videos, ref_video)
        q_order = torch.argsort(q_group, stable=True).split(torch.bincount(q_group, minlength=videos.numel()).tolist())
        r_order = torch.argsort(r_group, stable=True).split(torch.bincount(r_group, minlength=videos.numel()).tolist())
        for q_rows, r_rows in zip(q_order, r_order):
            if q_rows.numel() and r_rows.numel():
                yield from block_counts(q_rows, r_rows)

    return _sum_counts(all_counts(), _num_thresholds(thresholds), query.device)


def _num_thresholds(thresholds: Tensor) -> int:
    if not isinstance(thresholds, Tensor) or thresholds.dim() != 1:
        raise ValueError(f"thresholds must be a 1-D tensor, got {getattr(thresholds, 'shape', type(thresholds))}")
    return thresholds.numel()


def score_counts(
    scores: Tensor,
    query_obj: Tensor,
    query_video: Tensor,
    ref_obj: Tensor,
    ref_video: Tensor,
    negatives: Negatives = "within_video",
    thresholds: Tensor = THRESHOLDS,
    decimals: int | None = DECIMALS,
) -> PRCounts:
    """PR counts of a pairwise score matrix (methods that score pairs, e.g. local feature matching).

    Within-video, pairs of different videos do not take part and their scores are not read (they may be NaN, so a
    caller can leave pairs it need not score unfilled).

    Args:
        scores: Score of each query x reference pair ``[Q, R]``, float.
        query_obj: Object label per query ``[Q]``, integer; positives share ``(video, obj)``.
        query_video: Video label per query ``[Q]``, integer.
        ref_obj: Object label per reference ``[R]``.
        ref_video: Video label per reference ``[R]``.
        negatives: ``"within_video"`` (the paper) or ``"cross_video"``.
        thresholds: Strictly increasing thresholds ``[T]``.
        decimals: Rounding of the scores before comparison (see `pr_counts`).

    Returns:
        `PRCounts` of the pairs that take part.
    """
    check_negatives(negatives)
    if not isinstance(scores, Tensor) or scores.dim() != 2 or not scores.is_floating_point():
        shape = tuple(scores.shape) if isinstance(scores, Tensor) else type(scores).__name__
        raise ValueError(f"scores must be a float tensor [Q, R], got {shape}")
    num_query, num_ref = scores.shape
    _check_labels("query_obj", query_obj, num_query)
    _check_labels("query_video", query_video, num_query)
    _check_labels("ref_obj", ref_obj, num_ref)
    _check_labels("ref_video", ref_video, num_ref)
    device = scores.device
    positive, valid = pair_masks(
        query_obj.to(device), query_video.to(device), ref_obj.to(device), ref_video.to(device), negatives
    )
    return pr_counts(scores, positive, valid, thresholds, decimals)


def evaluate_descriptors(
    query_desc: Tensor,
    query_obj: Tensor,
    query_video: Tensor,
    ref_desc: Tensor,
    ref_obj: Tensor,
    ref_video: Tensor,
    negatives: Negatives = "within_video",
    thresholds: Tensor = THRESHOLDS,
    decimals: int | None = DECIMALS,
) -> dict:
    """The `pr_summary` of `descriptor_counts` (same arguments): PR-AUC, best-F1 point and curve of one set."""
    counts = descriptor_counts(
        query_desc, query_obj, query_video, ref_desc, ref_obj, ref_video, negatives, thresholds, decimals
    )
    return pr_summary(*counts, thresholds=thresholds)


def evaluate_scores(
    scores: Tensor,
    query_obj: Tensor,
    query_video: Tensor,
    ref_obj: Tensor,
    ref_video: Tensor,
    negatives: Negatives = "within_video",
    thresholds: Tensor = THRESHOLDS,
    decimals: int | None = DECIMALS,
) -> dict:
    """The `pr_summary` of `score_counts` (same arguments) for methods that score pairs."""
    counts = score_counts(scores, query_obj, query_video, ref_obj, ref_video, negatives, thresholds, decimals)
    return pr_summary(*counts, thresholds=thresholds)


class ProtocolMetric(Metric):
    """The protocol's PR summary of evaluation items' descriptors, gathered over updates and processes.

    Every query is scored against every reference, and the two of a pair may come from different batches or
    processes, so the states are the descriptors and labels themselves (concatenated across processes by
    torchmetrics), and ``compute`` scores them all at once with `evaluate_descriptors`: ``val/pr_auc`` is then the
    same number on 1 process and on N, provided the processes evaluate disjoint shares of the items (the
    DataModule's validation loader splits them by rank).

    Args:
        negatives: ``"within_video"`` or ``"cross_video"``.
        **kwargs: Passed to `torchmetrics.Metric`.
    """

    is_differentiable = False
    higher_is_better = True
    full_state_update = False

    def __init__(self, negatives: Negatives = "within_video", **kwargs) -> None:
        super().__init__(**kwargs)
        check_negatives(negatives)
        self.negatives = negatives
        for name in ("desc", "obj", "video", "side"):
            self.add_state(name, default=[], dist_reduce_fx="cat")

    def update(self, desc: Tensor, obj: Tensor, video: Tensor, side: Tensor) -> None:
        """Add items: descriptors ``[M, D]``, object, video and side (`QUERY` / `REFERENCE`) labels ``[M]``."""
        self.desc.append(desc.detach().float())
        for name, labels in (("obj", obj), ("video", video), ("side", side)):
            getattr(self, name).append(labels.detach().long().reshape(-1))

    def compute(self) -> dict:
        """`evaluate_descriptors` of the query against the reference items seen."""
        if isinstance(self.desc, list) and not self.desc:  # after a process sync the states are tensors
            raise ValueError("ProtocolMetric.compute: no items were given (an empty validation set?)")
        desc, obj, video, side = (dim_zero_cat(getattr(self, k)) for k in ("desc", "obj", "video", "side"))
        q, r = side == QUERY, side == REFERENCE
        return evaluate_descriptors(desc[q], obj[q], video[q], desc[r], obj[r], video[r], self.negatives)

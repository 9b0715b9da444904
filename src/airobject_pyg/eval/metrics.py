"""Precision-recall over 51 similarity thresholds, as the AirObject authors compute it (docs/METHOD.md 3).

A query-reference pair is a *match* at threshold ``rho`` when its score, rounded to 4 decimals, is strictly greater
than ``rho``; it is a *true positive* when it matches and is a ground-truth pair. Counts are summed over all videos
(and batches) before precision and recall are taken, so the metric is a sum of integer counts per threshold: the
functional `pr_counts` gives them for one block of pairs, `pr_summary` turns them into the curve, its area and the
best F1. (Validation gathers descriptors, not counts, across batches and processes, because a query and its
references may sit in different batches: `airobject_pyg.eval.protocol.ProtocolMetric`.)

This is not torchmetrics' ``AveragePrecision``/``BinaryPrecisionRecallCurve``: those step-integrate precision over
every distinct score with ``score >= threshold``, and squash scores outside [0, 1] with a sigmoid; the paper's
number is the trapezoid over 51 fixed thresholds with ``score > rho`` on scores rounded to 4 decimals, a different
value (docs/METHOD.md 3), so it is computed here.
"""

from __future__ import annotations

from typing import NamedTuple

import torch
from torch import Tensor

#: The authors' thresholds ``rho = i / 50`` for ``i = 0..50``, in float64 so that they equal the scores rounded to
#: 4 decimals exactly where they should (``torch.linspace(0, 1, 51)`` in float32 is off by an ulp at some steps).
THRESHOLDS: Tensor = torch.arange(51, dtype=torch.float64) / 50

#: Scores are rounded to this many decimals before the comparison, as in the authors' code (``np.around(sim, 4)``).
#: Besides matching their numbers, it keeps float32 round-off from making a self-similarity of ``1.0000001`` a match
#: at ``rho = 1``.
DECIMALS: int = 4


class PRCounts(NamedTuple):
    """Summed counts per threshold.

    Attributes:
        tp: True positives per threshold ``[T]`` (int64).
        matches: Matched pairs per threshold ``[T]`` (int64).
        gt: Ground-truth (positive) pairs, a 0-dim int64 tensor.
    """

    tp: Tensor
    matches: Tensor
    gt: Tensor


def _check_thresholds(thresholds: Tensor) -> Tensor:
    if not isinstance(thresholds, Tensor) or thresholds.dim() != 1 or thresholds.numel() < 2:
        shape = tuple(thresholds.shape) if isinstance(thresholds, Tensor) else type(thresholds).__name__
        raise ValueError(f"thresholds must be a 1-D tensor of at least 2 values, got {shape}")
    thresholds = thresholds.to(torch.float64)
    if not torch.isfinite(thresholds).all():
        raise ValueError("thresholds must be finite")
    if (thresholds[1:] <= thresholds[:-1]).any():
        raise ValueError(f"thresholds must be strictly increasing, got {thresholds.tolist()}")
    return thresholds


def pr_counts(
    scores: Tensor,
    positive: Tensor,
    valid: Tensor | None = None,
    thresholds: Tensor = THRESHOLDS,
    decimals: int | None = DECIMALS,
) -> PRCounts:
    """Count true positives, matches and ground-truth pairs at every threshold in one pass.

    Only pairs where ``valid`` is true count (all pairs when it is None). ``tp[t] = #(score > rho_t & positive)``,
    ``matches[t] = #(score > rho_t)``, ``gt = #positive``.

    The thresholds are visited in one pass: each score is placed among the sorted thresholds with
    ``torch.searchsorted`` (the number of thresholds strictly below it), the placements are histogrammed with
    ``bincount`` and a suffix sum gives the counts for every threshold. For 1e6 pairs and 51 thresholds this
    measured 0.03 s on one CPU thread against 0.41 s for a broadcast ``[T, P]`` comparison, and needs no ``[T, P]``
    buffer.

    Args:
        scores: Pairwise scores (cosine similarities or any score in the thresholds' range), float.
        positive: Whether each pair is a ground-truth pair (same object), bool, same shape as ``scores``.
        valid: Which pairs take part (e.g. same video), bool, same shape as ``scores``; None for all.
        thresholds: Strictly increasing thresholds ``[T]``; defaults to `THRESHOLDS`.
        decimals: Round the scores to this many decimals before comparing (the authors' 4); None to compare the
            raw scores.

    Returns:
        `PRCounts` with ``tp [T]``, ``matches [T]`` and ``gt`` (0-dim), int64 on the scores' device.

    Shapes:
        scores, positive, valid: any shape, all the same (typically ``[Q, R]``).
    """
    if not isinstance(scores, Tensor) or not scores.is_floating_point():
        raise ValueError(f"scores must be a floating-point tensor, got {getattr(scores, 'dtype', type(scores))}")
    if not isinstance(positive, Tensor) or positive.dtype != torch.bool or positive.shape != scores.shape:
        raise ValueError(
            f"positive must be a bool tensor of the scores' shape {tuple(scores.shape)}, got "
            f"{getattr(positive, 'dtype', type(positive))} {tuple(getattr(positive, 'shape', ()))}"
        )
    if valid is not None and (
        not isinstance(valid, Tensor) or valid.dtype != torch.bool or valid.shape != scores.shape
    ):
        raise ValueError(
            f"valid must be None or a bool tensor of the scores' shape {tuple(scores.shape)}, got "
            f"{getattr(valid, 'dtype', type(valid))} {tuple(getattr(valid, 'shape', ()))}"
        )
    thresholds = _check_thresholds(thresholds).to(scores.device)
    flat = scores.detach().reshape(-1).to(torch.float64)
    pos = positive.reshape(-1)
    if valid is not None:
        keep = valid.reshape(-1)
        flat, pos = flat[keep], pos[keep]
    if torch.isnan(flat).any():
        raise ValueError("scores contain NaN (for the pairs that count)")
    if decimals is not None:
        flat = torch.round(flat, decimals=decimals)
    num = thresholds.numel()
    below = torch.searchsorted(thresholds, flat)  # number of thresholds strictly below each score
    hist_all = torch.bincount(below, minlength=num + 1)
    hist_pos = torch.bincount(below[pos], minlength=num + 1)
    matches = hist_all.flip(0).cumsum(0).flip(0)[1:]
    tp = hist_pos.flip(0).cumsum(0).flip(0)[1:]
    return PRCounts(tp=tp, matches=matches, gt=pos.sum())


def pr_summary(tp: Tensor, matches: Tensor, gt: Tensor | int, thresholds: Tensor = THRESHOLDS) -> dict:
    """Precision, recall and F1 per threshold, the area under the PR curve and the best-F1 operating point.

    ``P_t = tp_t / matches_t`` (1 where nothing matches, as the authors), ``R_t = tp_t / gt`` (0 for every threshold
    when there are no ground-truth pairs; the authors used 1, the area is 0 either way). The area is the trapezoid
    rule over the points in threshold order, ``sum_t (R_t - R_{t+1}) (P_t + P_{t+1}) / 2``: recall falls as the
    threshold rises, so this equals ``np.trapezoid(P, R)`` with recall ascending and lies in [0, 1]. No point is
    added at recall 0 or 1 beyond the thresholds' own (the authors' rule); a curve that ends above recall 0 at the
    top threshold thus leaves that strip out. ``F1_t = 2 P_t R_t / (P_t + R_t)`` (0 where ``P_t + R_t = 0``); the
    best threshold is the lowest one with the highest F1.

    Args:
        tp: True positives per threshold ``[T]``.
        matches: Matches per threshold ``[T]``.
        gt: Number of ground-truth pairs.
        thresholds: The thresholds ``[T]`` the counts were taken at.

    Returns:
        ``{pr_auc, precision, recall, f1, threshold, curve: {thresholds, precision, recall, f1}}`` with plain
        Python floats and lists (JSON-able); ``pr_auc`` is a fraction in [0, 1], the others are taken at the
        best-F1 threshold.
    """
    thresholds = _check_thresholds(thresholds).cpu()
    num = thresholds.numel()
    tp = torch.as_tensor(tp).detach().cpu().to(torch.float64)
    matches = torch.as_tensor(matches).detach().cpu().to(torch.float64)
    gt = float(torch.as_tensor(gt).detach().cpu().to(torch.float64).reshape(()))
    if tp.shape != (num,) or matches.shape != (num,):
        raise ValueError(
            f"tp and matches must have shape ({num},) like the thresholds, got {tuple(tp.shape)} and "
            f"{tuple(matches.shape)}"
        )
    if (tp < 0).any() or (tp > matches).any() or (tp > gt).any():
        raise ValueError("counts are inconsistent: need 0 <= tp <= matches and tp <= gt at every threshold")
    precision = torch.where(matches > 0, tp / matches.clamp(min=1), torch.ones_like(tp))
    recall = tp / gt if gt > 0 else torch.zeros_like(tp)
    total = precision + recall
    f1 = torch.where(total > 0, 2 * precision * recall / total.clamp(min=torch.finfo(torch.float64).tiny), 0.0)
    pr_auc = float(((recall[:-1] - recall[1:]) * (precision[:-1] + precision[1:]) / 2).sum())
    best = int(torch.argmax(f1))  # first maximum: the lowest threshold among ties
    return {
        "pr_auc": pr_auc,
        "precision": float(precision[best]),
        "recall": float(recall[best]),
        "f1": float(f1[best]),
        "threshold": float(thresholds[best]),
        "curve": {
            "thresholds": thresholds.tolist(),
            "precision": precision.tolist(),
            "recall": recall.tolist(),
            "f1": f1.tolist(),
        },
    }

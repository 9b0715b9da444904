"""Gated assignment: the one-to-one matching of a frame's objects to tracks among the pairs that passed every gate.

A pair beyond a gate (too little overlap, too low a cosine) is not a candidate and never enters the solve, so it
cannot displace a confident pair: solving over every pair and dropping the weak ones afterwards can (two known
objects, mask A at cosine 0.86 / 0.51, mask B at 0.60 / -0.30, threshold 0.55: the full solve pairs A with object 2
and B with object 1, the first is dropped, and A, the better match for object 1, starts a new identity).

`gated_assignment` maximises the summed gain of the chosen candidate pairs (as ``lap.lapjv(..., cost_limit)`` does
for ByteTrack): each row and column may stay unmatched at no cost, so a candidate is used only where it adds gain.
Rows and columns without any candidate are left out of the solve, and each row keeps only its ``N`` best candidate
columns (``N`` rows: at most ``N - 1`` of them can be taken by the other rows, so an optimal matching exists among
them), so the solve is at most ``N x N^2`` however many stored objects pass the gate.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import linear_sum_assignment


def gated_assignment(gain: np.ndarray, candidates: np.ndarray) -> list[tuple[int, int]]:
    """The candidate pairs of largest total gain, one per row and column at most.

    Args:
        gain: What each pair is worth (larger is better); only candidate entries are read.
        candidates: Which pairs passed every gate.

    Returns:
        ``(row, column)`` pairs, rows in increasing order; pairs of non-positive gain may be left out.

    Shapes:
        gain, candidates ``[N, M]``.
    """
    gain, candidates = np.asarray(gain, dtype=float), np.asarray(candidates, dtype=bool)
    if gain.shape != candidates.shape or gain.ndim != 2:
        raise ValueError(f"gain and candidates must be one [N, M] shape, got {gain.shape} and {candidates.shape}")
    candidates = candidates & np.isfinite(gain)
    rows = np.flatnonzero(candidates.any(1))
    if rows.size == 0:
        return []
    if candidates.shape[1] > rows.size:  # each row's best len(rows) candidates hold an optimal matching
        ranked = np.where(candidates[rows], gain[rows], -np.inf)
        best = np.argsort(-ranked, axis=1, kind="stable")[:, : rows.size]
        keep = np.zeros(candidates.shape, bool)
        keep[rows[:, None], best] = True
        candidates = candidates & keep
    cols = np.flatnonzero(candidates.any(0))
    g, c = gain[np.ix_(rows, cols)], candidates[np.ix_(rows, cols)]
    n, m = g.shape
    # Rows 0..n-1 are the objects, n.. a dummy per column; columns 0..m-1 the tracks, m.. a dummy per row: pairing
    # a row with its dummy leaves it unmatched at cost 0, and a non-candidate pair costs more than any other choice.
    forbidden = 1.0 + n * m * (1.0 + np.abs(np.where(c, g, 0.0)).max())
    cost = np.zeros((n + m, m + n))
    cost[:n, :m] = np.where(c, -g, forbidden)
    cost[:n, m:] = np.where(np.eye(n, dtype=bool), 0.0, forbidden)
    cost[n:, :m] = np.where(np.eye(m, dtype=bool), 0.0, forbidden)
    chosen_rows, chosen_cols = linear_sum_assignment(cost)
    pairs = [(int(rows[r]), int(cols[k])) for r, k in zip(chosen_rows, chosen_cols) if r < n and k < m and c[r, k]]
    return sorted(pairs)

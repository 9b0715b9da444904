"""The evaluation protocol (docs/METHOD.md 3), its PR metric, results files and PR-curve plots."""

from airobject_pyg.eval.metrics import DECIMALS, THRESHOLDS, PRCounts, pr_counts, pr_summary
from airobject_pyg.eval.plots import plot_pr_curves, plot_pr_panels
from airobject_pyg.eval.protocol import (
    NEGATIVES,
    QUERY,
    REFERENCE,
    chunk,
    descriptor_counts,
    evaluate_descriptors,
    evaluate_scores,
    evaluation_positions,
    pair_masks,
    score_counts,
    split_halves,
)
from airobject_pyg.eval.results import META_KEY, ResultsError, read_results, write_results

__all__ = [
    "DECIMALS",
    "META_KEY",
    "NEGATIVES",
    "QUERY",
    "REFERENCE",
    "THRESHOLDS",
    "PRCounts",
    "ResultsError",
    "chunk",
    "descriptor_counts",
    "evaluate_descriptors",
    "evaluate_scores",
    "evaluation_positions",
    "pair_masks",
    "plot_pr_curves",
    "plot_pr_panels",
    "pr_counts",
    "pr_summary",
    "read_results",
    "score_counts",
    "split_halves",
    "write_results",
]

"""Precision-recall curves of several methods, as the paper's Figure 4 (the PR-AUC in [brackets]), and PR-AUC by
evaluation sequence length (paper Table 3) with the spread over seeds as a band.

The ``results.json`` reader and writer of `airobject_pyg.eval.results` are re-exported here, beside the plots of
the same summaries.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping
from pathlib import Path

from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from airobject_pyg.eval.results import ResultsError, atomic_write, check_summary, methods, read_results, write_results

__all__ = ["plot_pr_curves", "plot_pr_panels", "plot_seq_len_panels", "read_results", "write_results"]


def plot_pr_panels(
    panels: Mapping[str, Mapping[str, Mapping]], path: str | os.PathLike, columns: int = 4, dpi: int = 120
) -> Path:
    """One PNG with a panel of PR curves per group (e.g. per dataset), written atomically.

    Uses matplotlib's Agg canvas directly (no pyplot, no global backend state), so it works headless.

    Args:
        panels: Panel title -> (method name -> `pr_summary` dict). Keys starting with ``_`` are skipped.
        path: The PNG to write.
        columns: Panels per row.
        dpi: Resolution.

    Returns:
        The path written.
    """
    if not panels:
        raise ResultsError("nothing to plot: no panels")
    count = len(panels)
    ncols = min(columns, count)
    nrows = math.ceil(count / ncols)
    figure = Figure(figsize=(5.0 * ncols, 4.5 * nrows), dpi=dpi)
    FigureCanvasAgg(figure)
    for index, (title, results) in enumerate(panels.items()):
        entries = methods(results)
        if not entries:
            raise ResultsError(f"nothing to plot in panel {title!r}: no methods")
        axes = figure.add_subplot(nrows, ncols, index + 1)
        for name, summary in entries.items():
            check_summary(summary, f"results[{name!r}]")
            curve = summary["curve"]
            axes.plot(
                curve["recall"],
                curve["precision"],
                marker=".",
                markersize=3,
                label=f"{name} [{100 * summary['pr_auc']:.2f}]",
            )
        axes.set_xlim(0.0, 1.02)
        axes.set_ylim(0.0, 1.02)
        axes.set_xlabel("Recall")
        axes.set_ylabel("Precision")
        if title:
            axes.set_title(title)
        axes.grid(True, alpha=0.3)
        axes.legend(loc="lower left", fontsize="small")
    figure.tight_layout()
    return atomic_write(path, lambda handle: figure.savefig(handle, format="png"))


def plot_pr_curves(results: Mapping[str, Mapping], path: str | os.PathLike, title: str = "") -> Path:
    """All methods' PR curves on one axes, the legend giving each PR-AUC (%) in brackets; PNG written atomically.

    Args:
        results: Method name -> `pr_summary` dict (a ``results.json`` mapping; ``_`` keys are skipped).
        path: The PNG to write.
        title: Axes title.

    Returns:
        The path written.
    """
    return plot_pr_panels({title: results}, path, columns=1)


def plot_seq_len_panels(
    panels: Mapping[str, Mapping[str, Mapping]], path: str | os.PathLike, columns: int = 2, dpi: int = 120
) -> Path:
    """One PNG with a panel per group (e.g. per dataset) of each method's PR-AUC by sequence length: the mean as a
    line, mean ± std as a band; written atomically (Agg canvas, no pyplot).

    Args:
        panels: Panel title -> method name -> ``{"lengths": [...], "mean": [...], "std": [...]}``, the lengths as
            tick labels (e.g. ``1, 2, 4, 8, 16, "all"``) in plotting order, the PR-AUC and its std as fractions.
        path: The PNG to write.
        columns: Panels per row.
        dpi: Resolution.

    Returns:
        The path written.
    """
    if not panels:
        raise ResultsError("nothing to plot: no panels")
    ncols = min(columns, len(panels))
    nrows = math.ceil(len(panels) / ncols)
    figure = Figure(figsize=(6.0 * ncols, 4.5 * nrows), dpi=dpi)
    FigureCanvasAgg(figure)
    for index, (title, series) in enumerate(panels.items()):
        if not series:
            raise ResultsError(f"nothing to plot in panel {title!r}: no methods")
        axes = figure.add_subplot(nrows, ncols, index + 1)
        labels = list(dict.fromkeys(str(n) for line in series.values() for n in line["lengths"]))
        for name, line in series.items():
            x = [labels.index(str(n)) for n in line["lengths"]]
            mean = [100 * v for v in line["mean"]]
            std = [100 * v for v in line["std"]]
            (drawn,) = axes.plot(x, mean, marker="o", markersize=3, label=name)
            low = [m - s for m, s in zip(mean, std)]
            high = [m + s for m, s in zip(mean, std)]
            axes.fill_between(x, low, high, color=drawn.get_color(), alpha=0.2, linewidth=0)
        axes.set_xticks(range(len(labels)))
        axes.set_xticklabels(labels)
        axes.set_xlabel("Sequence length s_l (frames per descriptor)")
        axes.set_ylabel("PR-AUC (%)")
        if title:
            axes.set_title(title)
        axes.grid(True, alpha=0.3)
        axes.legend(loc="lower right", fontsize="x-small")
    figure.tight_layout()
    return atomic_write(path, lambda handle: figure.savefig(handle, format="png"))

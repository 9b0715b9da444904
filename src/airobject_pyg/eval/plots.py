"""Precision-recall curves of several methods, as the paper's Figure 4 (the PR-AUC in [brackets]), and PR-AUC by
evaluation sequence length (paper Table 3) with the spread over seeds as a band.

The ``results.json`` reader and writer of `airobject_pyg.eval.results` are re-exported here, beside the plots of
the same summaries.
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterator, Mapping
from pathlib import Path

from matplotlib import colormaps
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from airobject_pyg.eval.results import ResultsError, atomic_write, check_summary, methods, read_results, write_results

__all__ = ["plot_pr_curves", "plot_pr_panels", "plot_seq_len_panels", "read_results", "write_results"]


def _panel_axes(
    panels: Mapping[str, Mapping], columns: int, width: float, dpi: int, extra_width: float = 0.0
) -> tuple[Figure, Iterator]:
    """A figure with one axes per panel on a grid of ``columns``, and (title, content, axes) for each panel in turn
    (the axes titled, gridded; a panel with nothing to plot raises `ResultsError`). ``extra_width`` inches are
    added for a figure legend beside the panels (the layout is then matplotlib's constrained one, which makes room
    for it)."""
    if not panels:
        raise ResultsError("nothing to plot: no panels")
    ncols = min(columns, len(panels))
    nrows = math.ceil(len(panels) / ncols)
    layout = "constrained" if extra_width else None
    figure = Figure(figsize=(width * ncols + extra_width, 4.5 * nrows), dpi=dpi, layout=layout)
    FigureCanvasAgg(figure)

    def each() -> Iterator:
        for index, (title, content) in enumerate(panels.items()):
            if not content:
                raise ResultsError(f"nothing to plot in panel {title!r}: no methods")
            axes = figure.add_subplot(nrows, ncols, index + 1)
            if title:
                axes.set_title(title)
            axes.grid(True, alpha=0.3)
            yield title, content, axes

    return figure, each()


def method_styles(names: Iterator[str] | list[str]) -> dict[str, dict]:
    """A line style for each method, the same in every panel: 20 colours (``tab20``), then the markers change, so an
    ablation's 15 and more methods stay apart (the default cycle repeats after 10)."""
    colours = colormaps["tab20"].colors
    markers = "osD^v"
    return {
        name: {"color": colours[i % len(colours)], "marker": markers[i // len(colours) % len(markers)]}
        for i, name in enumerate(dict.fromkeys(names))
    }


def _save(figure: Figure, path: str | os.PathLike) -> Path:
    if figure.get_layout_engine() is None:
        figure.tight_layout()
    return atomic_write(path, lambda handle: figure.savefig(handle, format="png"))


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
    figure, each = _panel_axes({title: methods(results) for title, results in panels.items()}, columns, 5.0, dpi)
    for _, entries, axes in each:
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
        axes.legend(loc="lower left", fontsize="small")
    return _save(figure, path)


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
    styles = method_styles([name for series in panels.values() for name in series])
    figure, each = _panel_axes(panels, columns, 6.0, dpi, extra_width=3.0)
    for _, series, axes in each:
        labels = list(dict.fromkeys(str(n) for line in series.values() for n in line["lengths"]))
        for name, line in series.items():
            x = [labels.index(str(n)) for n in line["lengths"]]
            mean = [100 * v for v in line["mean"]]
            std = [100 * v for v in line["std"]]
            axes.plot(x, mean, markersize=4, label=name, **styles[name])
            low = [m - s for m, s in zip(mean, std)]
            high = [m + s for m, s in zip(mean, std)]
            axes.fill_between(x, low, high, color=styles[name]["color"], alpha=0.2, linewidth=0)
        axes.set_xticks(range(len(labels)))
        axes.set_xticklabels(labels)
        axes.set_xlabel("Sequence length s_l (frames per descriptor)")
        axes.set_ylabel("PR-AUC (%)")
    # One legend for every panel, beside them: inside a panel it hid the curves it named.
    handles = {}
    for axes in figure.axes:
        for handle, label in zip(*axes.get_legend_handles_labels()):
            handles.setdefault(label, handle)
    figure.legend(handles.values(), handles.keys(), loc="outside right center", fontsize="small")
    return _save(figure, path)

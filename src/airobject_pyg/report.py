"""The results table: ``python -m airobject_pyg.report <run dirs...> [--out DIR]``.

Reads ``<run dir>/results.json`` of each run (layout: `airobject_pyg.eval.results`), prints a markdown table in the
shape of the paper's Table 1 (a row per method; Precision, Recall and F1 at the best-F1 threshold and the PR-AUC,
in %, a group of columns per dataset when the runs name their dataset in ``_meta``) and writes all PR curves into
one PNG, ``<DIR>/pr_curves.png`` (a panel per dataset). A method that more than one run reports for the same
dataset is shown as ``<run>/<method>`` for every such run; with ``--spread`` (runs that differ only by seed, e.g. a
Hydra multirun ``-m seed=0,1,2``) such a method is one row of ``mean ± std (n runs)`` instead. The table goes to
stdout, messages to stderr; a missing or malformed file stops it with exit status 2 and a message naming the file.
"""

from __future__ import annotations

import argparse
import statistics
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from airobject_pyg.eval.plots import plot_pr_panels
from airobject_pyg.eval.results import ResultsError, read_results

RESULTS_FILE = "results.json"
PLOT_FILE = "pr_curves.png"
#: Table columns: summary key -> header.
COLUMNS: tuple[tuple[str, str], ...] = (
    ("precision", "Precision"),
    ("recall", "Recall"),
    ("f1", "F1"),
    ("pr_auc", "PR-AUC"),
)
SHORT_HEADERS = {"precision": "P", "recall": "R", "f1": "F1", "pr_auc": "PR-AUC"}


@dataclass(frozen=True)
class Entry:
    """One method's summary from one run."""

    run: str
    group: str | None
    method: str
    summary: dict


def group_label(meta: dict) -> str | None:
    """Column-group label of a run: its ``_meta.dataset``, with the negatives mode when given; None without one."""
    dataset = meta.get("dataset")
    if dataset is None:
        return None
    negatives = meta.get("negatives")
    return f"{dataset} ({negatives})" if negatives else str(dataset)


def run_names(run_dirs: Sequence[Path]) -> list[str]:
    """Short names of the runs: the directory names, or the paths as given where names repeat."""
    names = [path.resolve().name or str(path) for path in run_dirs]
    return [name if names.count(name) == 1 else str(path) for name, path in zip(names, run_dirs)]


def load_entries(run_dirs: Sequence[Path]) -> list[Entry]:
    """Every method summary of every run, in run order then file order."""
    entries = []
    for name, run_dir in zip(run_names(run_dirs), run_dirs):
        if not run_dir.is_dir():
            raise ResultsError(f"{run_dir}: run directory not found")
        found, meta = read_results(run_dir / RESULTS_FILE)
        group = group_label(meta)
        entries.extend(Entry(name, group, method, summary) for method, summary in found.items())
    return entries


def row_names(entries: Sequence[Entry]) -> list[str]:
    """Row name of each entry: the method, or ``run/method`` where several runs give it for the same group."""
    runs_per_key: dict[tuple, set] = {}
    for entry in entries:
        runs_per_key.setdefault((entry.group, entry.method), set()).add(entry.run)
    names = []
    for entry in entries:
        clash = len(runs_per_key[(entry.group, entry.method)]) > 1
        names.append(f"{entry.run}/{entry.method}" if clash else entry.method)
    return names


def markdown_table(entries: Sequence[Entry]) -> str:
    """The markdown table (values in %, two decimals; ``-`` where a method has no result for a group)."""
    names = row_names(entries)
    groups = list(dict.fromkeys(entry.group for entry in entries))
    rows = list(dict.fromkeys(names))
    cells = {(name, entry.group): entry.summary for name, entry in zip(names, entries)}
    lines = []
    if groups == [None]:
        header = ["Method", *(title for _, title in COLUMNS)]
    elif len(groups) == 1:
        lines += [f"Dataset: {groups[0]}", ""]
        header = ["Method", *(title for _, title in COLUMNS)]
    else:
        header = ["Method"]
        for group in groups:
            label = group if group is not None else "(no dataset)"
            header += [f"{label} {SHORT_HEADERS[key]}" for key, _ in COLUMNS]
    lines.append("| " + " | ".join(header) + " |")
    lines.append("|" + "|".join(["---"] + ["---:"] * (len(header) - 1)) + "|")
    for row in rows:
        values = [row]
        for group in groups:
            summary = cells.get((row, group))
            values += [f"{100 * summary[key]:.2f}" if summary else "-" for key, _ in COLUMNS]
        lines.append("| " + " | ".join(values) + " |")
    return "\n".join(lines)


def spread_table(entries: Sequence[Entry]) -> str:
    """The markdown table with one row per method: ``mean ± std`` (sample std, in %) over the runs that give it,
    and the number of runs."""
    groups = list(dict.fromkeys(entry.group for entry in entries))
    methods = list(dict.fromkeys(entry.method for entry in entries))
    values: dict[tuple, list[dict]] = {}
    for entry in entries:
        values.setdefault((entry.method, entry.group), []).append(entry.summary)
    header = ["Method"]
    for group in groups:
        label = "" if group is None else f"{group} "
        header += [f"{label}{SHORT_HEADERS[key]}" for key, _ in COLUMNS] + [f"{label}runs"]
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join(["---"] + ["---:"] * (len(header) - 1)) + "|"]
    for method in methods:
        row = [method]
        for group in groups:
            summaries = values.get((method, group), [])
            for key, _ in COLUMNS:
                numbers = [100 * s[key] for s in summaries]
                if not numbers:
                    row.append("-")
                elif len(numbers) == 1:
                    row.append(f"{numbers[0]:.2f}")
                else:
                    row.append(f"{statistics.mean(numbers):.2f} ± {statistics.stdev(numbers):.2f}")
            row.append(str(len(summaries)))
        lines.append("| " + " | ".join(row) + " |")
    return "\n".join(lines)


def plot_entries(entries: Sequence[Entry], path: Path) -> Path:
    """All PR curves in one PNG, a panel per group."""
    names = row_names(entries)
    panels: dict[str, dict] = {}
    for name, entry in zip(names, entries):
        panels.setdefault(entry.group or "", {})[name] = entry.summary
    return plot_pr_panels(panels, path)


def build_parser() -> argparse.ArgumentParser:
    """The command line."""
    parser = argparse.ArgumentParser(
        prog="python -m airobject_pyg.report",
        description="Print the results table (paper Table 1 shape) of run directories and plot their PR curves.",
    )
    parser.add_argument("runs", nargs="+", type=Path, help=f"run directories, each with a {RESULTS_FILE}")
    parser.add_argument(
        "--spread", action="store_true", help="one row per method: mean ± std over the runs (e.g. seeds)"
    )
    parser.add_argument(
        "--out", type=Path, default=Path("."), help=f"directory for {PLOT_FILE} (default: the current directory)"
    )
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the report; returns the exit status."""
    args = build_parser().parse_args(argv)
    try:
        entries = load_entries(args.runs)
        table = spread_table(entries) if args.spread else markdown_table(entries)
        plot = plot_entries(entries, args.out / PLOT_FILE)
    except ResultsError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    print(table)
    print(f"wrote {plot}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""The results tables: ``python -m airobject_pyg.report <run dirs...> [--spread] [--metrics KEYS] [--out DIR]``.

Reads ``<run dir>/results.json`` of each run (layout: `airobject_pyg.eval.results`), prints a markdown table in the
shape of the paper's Table 1 (a row per method; Precision, Recall and F1 at the best-F1 threshold and the PR-AUC,
in %, a group of columns per dataset when the runs name their dataset in ``_meta``, with its role when that is not
``test`` and its negatives) and writes all PR curves into one PNG, ``<DIR>/pr_curves.png`` (a panel per dataset). A
method that more than one run reports for the same dataset is shown as ``<run>/<method>`` for every such run.

With ``--spread`` (runs that differ only by seed, e.g. a Hydra multirun ``-m seed=0,1,2``, or the ablation sweep's
evaluation folders) such a method is one row of ``mean ± std`` (sample std) over the runs, with their count, and
the PNG holds each method's mean PR curve. Runs whose ``_meta`` names their ``seed`` count once per seed: the
methods that several runs of one seed share (the ablation sweep's 2D and 3D baselines and floors, reported by
every variant over the same frozen frame model) are one value per seed, and two different values for one seed
stop the report. Results at several sequence lengths (``<method>[s_l=<n>|half]``, from ``eval.seq_len=[...]``)
give the main table at whole halves and, per dataset, a table of PR-AUC by sequence length (paper Table 3), whose
curves, with the spread as a band, go into ``<DIR>/seq_len.png``.

The tables go to stdout, messages to stderr; a missing or malformed file stops it with exit status 2 and a message
naming the file.
"""

from __future__ import annotations

import argparse
import re
import statistics
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from airobject_pyg.eval.plots import plot_pr_panels, plot_seq_len_panels
from airobject_pyg.eval.results import CURVE_KEYS, SUMMARY_KEYS, ResultsError, read_results

RESULTS_FILE = "results.json"
PLOT_FILE = "pr_curves.png"
SEQ_LEN_PLOT_FILE = "seq_len.png"
#: Table columns: summary key -> header.
COLUMNS: tuple[tuple[str, str], ...] = (
    ("precision", "Precision"),
    ("recall", "Recall"),
    ("f1", "F1"),
    ("pr_auc", "PR-AUC"),
)
SHORT_HEADERS = {"precision": "P", "recall": "R", "f1": "F1", "pr_auc": "PR-AUC"}
#: A method's result at one evaluation sequence length: ``<method>[s_l=<n>]``, ``[s_l=half]`` for whole halves.
SEQ_LEN = re.compile(r"^(?P<method>.+)\[s_l=(?P<length>[^\]]+)\]$")
HALF = "half"
#: Two results of one method, dataset and seed that differ by more than this are not the same model's.
SAME = 1e-9


@dataclass(frozen=True)
class Entry:
    """One method's summary from one run.

    Attributes:
        run: The run's short name (`run_names`).
        group: Its column group (`group_label`), None without a dataset.
        method: The method's name in the results file (with its ``[s_l=...]`` suffix, if any).
        summary: Its `pr_summary`.
        seed: The run's ``_meta.seed``, None when it names none.
    """

    run: str
    group: str | None
    method: str
    summary: dict
    seed: int | None = None

    @property
    def base(self) -> str:
        """The method without its sequence-length suffix."""
        match = SEQ_LEN.match(self.method)
        return match["method"] if match else self.method

    @property
    def length(self) -> str | None:
        """The evaluation sequence length (``"1"``, ..., ``"half"``), None without a suffix."""
        match = SEQ_LEN.match(self.method)
        return match["length"] if match else None


def group_label(meta: dict) -> str | None:
    """Column-group label of a run: its ``_meta.dataset``, with the split's role when it is not ``test`` and the
    negatives mode when given; None without a dataset."""
    dataset = meta.get("dataset")
    if dataset is None:
        return None
    role = meta.get("split")
    label = f"{dataset} {role}" if role and role != "test" else str(dataset)
    negatives = meta.get("negatives")
    return f"{label} ({negatives})" if negatives else label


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
        group, seed = group_label(meta), meta.get("seed")
        entries.extend(Entry(name, group, method, summary, seed) for method, summary in found.items())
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


def markdown_table(entries: Sequence[Entry], metrics: Sequence[str] = tuple(k for k, _ in COLUMNS)) -> str:
    """The markdown table (values in %, two decimals; ``-`` where a method has no result for a group)."""
    columns = [(key, title) for key, title in COLUMNS if key in metrics]
    names = row_names(entries)
    groups = list(dict.fromkeys(entry.group for entry in entries))
    rows = list(dict.fromkeys(names))
    cells = {(name, entry.group): entry.summary for name, entry in zip(names, entries)}
    lines = []
    if groups == [None]:
        header = ["Method", *(title for _, title in columns)]
    elif len(groups) == 1:
        lines += [f"Dataset: {groups[0]}", ""]
        header = ["Method", *(title for _, title in columns)]
    else:
        header = ["Method"]
        for group in groups:
            label = group if group is not None else "(no dataset)"
            header += [f"{label} {SHORT_HEADERS[key]}" for key, _ in columns]
    lines.append("| " + " | ".join(header) + " |")
    lines.append("|" + "|".join(["---"] + ["---:"] * (len(header) - 1)) + "|")
    for row in rows:
        values = [row]
        for group in groups:
            summary = cells.get((row, group))
            values += [f"{100 * summary[key]:.2f}" if summary else "-" for key, _ in columns]
        lines.append("| " + " | ".join(values) + " |")
    return "\n".join(lines)


def per_run(entries: Sequence[Entry]) -> dict[tuple[str, str | None, str | None], list[Entry]]:
    """(method, group, sequence length) -> its entries, one per run, or one per seed for runs that name one.

    Raises:
        ResultsError: Two runs of one seed give one method different numbers on one dataset.
    """
    found: dict[tuple, dict] = {}
    for entry in entries:
        runs = found.setdefault((entry.base, entry.group, entry.length), {})
        key = ("run", entry.run) if entry.seed is None else ("seed", entry.seed)
        first = runs.setdefault(key, entry)
        if abs(first.summary["pr_auc"] - entry.summary["pr_auc"]) > SAME:
            raise ResultsError(
                f"{entry.method} on {entry.group} for seed {entry.seed} differs between runs {first.run} "
                f"({100 * first.summary['pr_auc']:.4f}) and {entry.run} ({100 * entry.summary['pr_auc']:.4f}): "
                "runs of one seed must share that method's model"
            )
    return {key: list(runs.values()) for key, runs in found.items()}


def spread_cell(values: Sequence[float]) -> str:
    """``mean ± std`` (sample std) of values in %, one value as it is, ``-`` for none."""
    if not values:
        return "-"
    if len(values) == 1:
        return f"{100 * values[0]:.2f}"
    return f"{100 * statistics.mean(values):.2f} ± {100 * statistics.stdev(values):.2f}"


def spread_table(entries: Sequence[Entry], metrics: Sequence[str] = tuple(k for k, _ in COLUMNS)) -> str:
    """The markdown table with one row per method: ``mean ± std`` (in %) over the runs that give it (`per_run`), and
    the number of runs; results at several sequence lengths are shown at whole halves."""
    columns = [key for key, _ in COLUMNS if key in metrics]
    runs = {(m, g): found for (m, g, length), found in per_run(entries).items() if length in (None, HALF)}
    groups = list(dict.fromkeys(g for _, g in runs))
    methods = list(dict.fromkeys(m for m, _ in runs))
    header = ["Method"]
    for group in groups:
        label = "" if group is None else f"{group} "
        header += [f"{label}{SHORT_HEADERS[key]}" for key in columns] + [f"{label}runs"]
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join(["---"] + ["---:"] * (len(header) - 1)) + "|"]
    for method in methods:
        row = [method]
        for group in groups:
            found = runs.get((method, group), [])
            row += [spread_cell([e.summary[key] for e in found]) for key in columns] + [str(len(found))]
        lines.append("| " + " | ".join(row) + " |")
    return "\n".join(lines)


def length_order(length: str) -> tuple[int, int]:
    """Sort key of sequence lengths: 1, 2, 4, ..., then whole halves."""
    return (1, 0) if length == HALF else (0, int(length))


def seq_len_series(entries: Sequence[Entry]) -> dict[str | None, dict[str, dict[str, list[float]]]]:
    """Group -> method -> sequence length (in order) -> PR-AUC of each run (`per_run`), for the entries with one."""
    series: dict = {}
    found = {key: runs for key, runs in per_run(entries).items() if key[2] is not None}
    for method, group, length in sorted(found, key=lambda key: length_order(key[2])):
        series.setdefault(group, {}).setdefault(method, {})[length] = [
            e.summary["pr_auc"] for e in found[method, group, length]
        ]
    order = {method: i for i, method in enumerate(dict.fromkeys(e.base for e in entries))}
    return {g: dict(sorted(methods.items(), key=lambda kv: order[kv[0]])) for g, methods in series.items()}


def seq_len_tables(entries: Sequence[Entry]) -> str:
    """Per group, the markdown table of PR-AUC (``mean ± std`` in %) by evaluation sequence length (paper Table 3:
    one descriptor per chunk of at most ``s_l`` frames; ``all``: one per half); empty without such results."""
    blocks = []
    for group, methods in seq_len_series(entries).items():
        lengths = sorted({length for by_length in methods.values() for length in by_length}, key=length_order)
        header = ["Method", *(f"s_l={n}" if n != HALF else "all" for n in lengths), "runs"]
        lines = [f"PR-AUC by sequence length: {group if group is not None else '(no dataset)'}", ""]
        lines += ["| " + " | ".join(header) + " |", "|" + "|".join(["---"] + ["---:"] * (len(header) - 1)) + "|"]
        for method, by_length in methods.items():
            runs = max(len(values) for values in by_length.values())
            lines.append(
                f"| {method} | " + " | ".join(spread_cell(by_length.get(n, [])) for n in lengths) + f" | {runs} |"
            )
        blocks.append("\n".join(lines))
    return "\n\n".join(blocks)


def mean_summary(summaries: Sequence[dict]) -> dict:
    """The mean of summaries, key by key and point by point of their curves (a mean PR curve)."""
    mean = {key: statistics.mean(s[key] for s in summaries) for key in SUMMARY_KEYS if key != "curve"}
    curves = [s["curve"] for s in summaries]
    mean["curve"] = {key: [statistics.mean(values) for values in zip(*(c[key] for c in curves))] for key in CURVE_KEYS}
    return mean


def plot_entries(entries: Sequence[Entry], path: Path, spread: bool = False) -> Path:
    """All PR curves in one PNG, a panel per group (with ``spread``: each method's mean curve over its runs, at
    whole halves)."""
    panels: dict[str, dict] = {}
    if spread:
        for (method, group, length), found in per_run(entries).items():
            if length in (None, HALF):
                panels.setdefault(group or "", {})[method] = mean_summary([e.summary for e in found])
    else:
        for name, entry in zip(row_names(entries), entries):
            panels.setdefault(entry.group or "", {})[name] = entry.summary
    return plot_pr_panels(panels, path)


def plot_seq_len(entries: Sequence[Entry], path: Path) -> Path | None:
    """PR-AUC by sequence length, a panel per group, a line per method with its spread as a band; None (no file)
    without such results."""
    series = seq_len_series(entries)
    if not series:
        return None
    panels = {
        group or "": {
            method: {
                "lengths": ["all" if n == HALF else n for n in by_length],
                "mean": [statistics.mean(v) for v in by_length.values()],
                "std": [statistics.stdev(v) if len(v) > 1 else 0.0 for v in by_length.values()],
            }
            for method, by_length in methods.items()
        }
        for group, methods in series.items()
    }
    return plot_seq_len_panels(panels, path)


def build_parser() -> argparse.ArgumentParser:
    """The command line."""
    parser = argparse.ArgumentParser(
        prog="python -m airobject_pyg.report",
        description="Print the results tables (paper Table 1 shape; Table 3 by sequence length) of run directories "
        "and plot their PR curves.",
    )
    parser.add_argument("runs", nargs="+", type=Path, help=f"run directories, each with a {RESULTS_FILE}")
    parser.add_argument(
        "--spread", action="store_true", help="one row per method: mean ± std over the runs (e.g. seeds)"
    )
    parser.add_argument(
        "--metrics",
        default=",".join(key for key, _ in COLUMNS),
        help="comma-separated columns of the main table, of " + ", ".join(key for key, _ in COLUMNS),
    )
    parser.add_argument(
        "--out", type=Path, default=Path("."), help=f"directory for {PLOT_FILE} (default: the current directory)"
    )
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the report; returns the exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    metrics = [key.strip() for key in args.metrics.split(",") if key.strip()]
    unknown = sorted(set(metrics) - {key for key, _ in COLUMNS})
    if unknown or not metrics:
        parser.error(f"--metrics: unknown {unknown or 'empty'}; choose from {[key for key, _ in COLUMNS]}")
    try:
        entries = load_entries(args.runs)
        table = spread_table(entries, metrics) if args.spread else markdown_table(entries, metrics)
        by_length = seq_len_tables(entries) if args.spread else ""
        plots = [plot_entries(entries, args.out / PLOT_FILE, spread=args.spread)]
        plots += [plot_seq_len(entries, args.out / SEQ_LEN_PLOT_FILE)] if args.spread else []
    except ResultsError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    print(table)
    if by_length:
        print(f"\n{by_length}")
    for plot in plots:
        if plot is not None:
            print(f"wrote {plot}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""results.json I/O, the PR-curve plot and the `report` command."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest
import torch

from airobject_pyg import report
from airobject_pyg.eval.metrics import pr_summary
from airobject_pyg.eval.plots import method_styles, plot_pr_curves
from airobject_pyg.eval.results import ResultsError, read_results, write_results

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
THRESHOLDS = torch.tensor([0.0, 0.5, 1.0], dtype=torch.float64)


def summary(tp, matches, gt):
    return pr_summary(torch.tensor(tp), torch.tensor(matches), gt, THRESHOLDS)


# P = [0.5, 1, 1], R = [0.75, 0.5, 0]: best F1 2/3 at 0.5 (P 100, R 50), PR-AUC 68.75 %
TOY = summary([3, 2, 0], [6, 2, 0], 4)
# P = [0.8, 0.75, 1], R = [1, 0.75, 0]: F1 [0.889, 0.75, 0] -> best at 0 (P 80, R 100, F1 88.89);
# PR-AUC = 0.25 (0.8 + 0.75) / 2 + 0.75 (0.75 + 1) / 2 = 85.00 %
BETTER = summary([4, 3, 0], [5, 4, 0], 4)


def write_run(path, results, meta=None):
    write_results(results, path / "results.json", meta)
    return path


def test_results_round_trip_and_meta(tmp_path):
    path = write_results({"airobject": TOY, "2d": BETTER}, tmp_path / "run" / "results.json", {"dataset": "ytvis"})
    found, meta = read_results(path)
    assert list(found) == ["airobject", "2d"] and found["airobject"] == TOY
    assert meta == {"dataset": "ytvis"}
    assert json.loads(path.read_text())["_meta"] == {"dataset": "ytvis"}
    assert [p.name for p in path.parent.iterdir()] == ["results.json"]  # no temporary file left behind
    raw = json.loads(path.read_text())
    raw["_note"] = "ignored by readers"
    path.write_text(json.dumps(raw))
    assert list(read_results(path)[0]) == ["airobject", "2d"]


def test_bad_results_are_named(tmp_path):
    path = tmp_path / "results.json"
    with pytest.raises(ResultsError, match="results file not found"):
        read_results(path)
    path.write_text('{"airobject": {"pr_auc": 0.5')
    with pytest.raises(ResultsError, match=r"results\.json: not valid JSON"):
        read_results(path)
    broken = dict(TOY)
    del broken["f1"]
    path.write_text(json.dumps({"airobject": broken}))
    with pytest.raises(ResultsError, match=r"results\.json: 'airobject': missing keys \['f1'\]"):
        read_results(path)
    path.write_text(json.dumps({"airobject": {**TOY, "curve": {**TOY["curve"], "recall": [0.1]}}}))
    with pytest.raises(ResultsError, match="one equal length"):
        read_results(path)
    path.write_text(json.dumps({"_meta": {}}))
    with pytest.raises(ResultsError, match="no method results"):
        read_results(path)
    path.write_text("[1, 2]")
    with pytest.raises(ResultsError, match="expected a JSON object"):
        read_results(path)
    with pytest.raises(ResultsError, match="not starting with '_'"):
        write_results({"_x": TOY}, tmp_path / "out.json")
    with pytest.raises(ResultsError, match="pr_auc: expected a finite number"):
        write_results({"x": {**TOY, "pr_auc": float("nan")}}, tmp_path / "out.json")
    assert not (tmp_path / "out.json").exists()


def test_plot_writes_a_png(tmp_path):
    path = plot_pr_curves({"_meta": {}, "AirObject": BETTER, "2D baseline": TOY}, tmp_path / "pr.png", "toy")
    data = path.read_bytes()
    assert data[:8] == PNG_MAGIC and len(data) > 1000
    assert [p.name for p in tmp_path.iterdir()] == ["pr.png"]
    with pytest.raises(ResultsError, match="no methods"):
        plot_pr_curves({"_meta": {}}, tmp_path / "empty.png")


YTVIS = "ytvis (within_video)"
DAVIS = "davis (cross_video)"
HEADER = " | ".join(["| Method"] + [f"{g} {c}" for g in (YTVIS, DAVIS) for c in ("P", "R", "F1", "PR-AUC")]) + " |"
EXPECTED_TWO_DATASETS = (
    HEADER
    + """
|---|---:|---:|---:|---:|---:|---:|---:|---:|
| AirObject | 80.00 | 100.00 | 88.89 | 85.00 | 100.00 | 50.00 | 66.67 | 68.75 |
| 2D baseline | 100.00 | 50.00 | 66.67 | 68.75 | - | - | - | - |"""
)


def test_report_table_two_datasets(tmp_path, capsys):
    run_a = write_run(
        tmp_path / "run_a", {"AirObject": BETTER, "2D baseline": TOY}, {"dataset": "ytvis", "negatives": "within_video"}
    )
    run_b = write_run(tmp_path / "run_b", {"AirObject": TOY}, {"dataset": "davis", "negatives": "cross_video"})
    out = tmp_path / "out"
    assert report.main([str(run_a), str(run_b), "--out", str(out)]) == 0
    captured = capsys.readouterr()
    assert captured.out.strip() == EXPECTED_TWO_DATASETS
    assert (out / "pr_curves.png").read_bytes()[:8] == PNG_MAGIC
    assert "pr_curves.png" in captured.err


EXPECTED_COLLISION = """\
| Method | Precision | Recall | F1 | PR-AUC |
|---|---:|---:|---:|---:|
| run_a/AirObject | 80.00 | 100.00 | 88.89 | 85.00 |
| 2D baseline | 100.00 | 50.00 | 66.67 | 68.75 |
| run_b/AirObject | 100.00 | 50.00 | 66.67 | 68.75 |"""


def test_report_prefixes_colliding_methods(tmp_path, capsys):
    run_a = write_run(tmp_path / "run_a", {"AirObject": BETTER, "2D baseline": TOY})
    run_b = write_run(tmp_path / "run_b", {"AirObject": TOY})
    assert report.main([str(run_a), str(run_b), "--out", str(tmp_path)]) == 0
    assert capsys.readouterr().out.strip() == EXPECTED_COLLISION


def test_report_one_dataset_names_it(tmp_path, capsys):
    run = write_run(tmp_path / "run", {"AirObject": BETTER}, {"dataset": "davis2017_multi"})
    assert report.main([str(run), "--out", str(tmp_path)]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert lines[0] == "Dataset: davis2017_multi"
    assert lines[2] == "| Method | Precision | Recall | F1 | PR-AUC |"
    assert lines[4] == "| AirObject | 80.00 | 100.00 | 88.89 | 85.00 |"


def test_report_errors_name_the_file(tmp_path, capsys):
    good = write_run(tmp_path / "good", {"AirObject": TOY})
    missing = tmp_path / "missing"
    missing.mkdir()
    assert report.main([str(good), str(missing), "--out", str(tmp_path)]) == 2
    assert f"{missing / 'results.json'}: results file not found" in capsys.readouterr().err
    corrupt = tmp_path / "corrupt"
    corrupt.mkdir()
    (corrupt / "results.json").write_text("{not json")
    assert report.main([str(corrupt), "--out", str(tmp_path)]) == 2
    assert f"{corrupt / 'results.json'}: not valid JSON" in capsys.readouterr().err
    assert report.main([str(tmp_path / "nowhere")]) == 2
    assert "run directory not found" in capsys.readouterr().err
    assert not (tmp_path / "pr_curves.png").exists()


def test_report_runs_as_a_module(tmp_path):
    run = write_run(tmp_path / "run", {"AirObject": BETTER})
    done = subprocess.run(
        [sys.executable, "-m", "airobject_pyg.report", str(run), "--out", str(tmp_path)],
        capture_output=True,
        text=True,
        check=False,
        cwd=tmp_path,
    )
    assert done.returncode == 0, done.stderr
    assert "| AirObject | 80.00 | 100.00 | 88.89 | 85.00 |" in done.stdout
    assert (tmp_path / "pr_curves.png").is_file()


def test_report_spread_gives_mean_and_std_over_seed_runs(tmp_path, capsys):
    meta = {"dataset": "davis2016_split", "negatives": "cross_video"}
    runs = [
        write_run(tmp_path / str(seed), {"airobject": r, "floor": TOY}, meta) for seed, r in enumerate([TOY, BETTER])
    ]
    assert report.main([*map(str, runs), "--spread", "--out", str(tmp_path)]) == 0
    table = capsys.readouterr().out
    # PR-AUC 68.75 and 85.00: mean 76.88, sample std 11.49; the floor is the same in both runs (std 0).
    assert "| airobject | " in table and "76.88 ± 11.49" in table
    rows = [line for line in table.splitlines() if line.startswith(("| airobject", "| floor"))]
    assert "68.75 ± 0.00" in rows[1] and all(row.endswith("| 2 |") for row in rows)


def seed_runs(tmp_path, shared_2d_seed0=TOY):
    """Two variants (a, b) over two seeds, each at s_l=1 and whole halves, both reporting the 2D baseline of their
    seed's shared frame model (``shared_2d_seed0``: what variant b's seed-0 run says it is)."""
    values = {  # (variant, seed) -> (own s_l=1, own half, 2d)
        ("a", 0): (TOY, BETTER, TOY),
        ("b", 0): (TOY, TOY, shared_2d_seed0),
        ("a", 1): (BETTER, BETTER, BETTER),
        ("b", 1): (TOY, BETTER, BETTER),
    }
    runs = []
    for (variant, seed), (one, half, frame) in values.items():
        found = {f"{variant}[s_l=1]": one, f"{variant}[s_l=half]": half, "2d[s_l=1]": frame, "2d[s_l=half]": frame}
        meta = {"dataset": "davis", "negatives": "cross_video", "seed": seed}
        runs.append(write_run(tmp_path / f"{variant}{seed}", found, meta))
    return runs


# 68.75 and 85.00: mean 76.88, sample std 11.49. The 2D baseline's seed 0 comes from two runs: counted once.
EXPECTED_SPREAD = """\
| Method | davis (cross_video) PR-AUC | davis (cross_video) runs |
|---|---:|---:|
| a | 85.00 ± 0.00 | 2 |
| 2d | 76.88 ± 11.49 | 2 |
| b | 76.88 ± 11.49 | 2 |

PR-AUC by sequence length: davis (cross_video)

| Method | s_l=1 | all | runs |
|---|---:|---:|---:|
| a | 76.88 ± 11.49 | 85.00 ± 0.00 | 2 |
| 2d | 76.88 ± 11.49 | 76.88 ± 11.49 | 2 |
| b | 68.75 ± 0.00 | 76.88 ± 11.49 | 2 |"""


def test_report_spread_counts_shared_methods_once_per_seed_and_tables_sequence_lengths(tmp_path, capsys):
    runs = seed_runs(tmp_path)
    out = tmp_path / "out"
    assert report.main([*map(str, runs), "--spread", "--metrics", "pr_auc", "--out", str(out)]) == 0
    captured = capsys.readouterr()
    assert captured.out.strip() == EXPECTED_SPREAD
    for name in ("pr_curves.png", "seq_len.png"):
        assert (out / name).read_bytes()[:8] == PNG_MAGIC and name in captured.err


def test_each_method_keeps_one_style_apart_from_the_others():
    """An ablation's 15 and more methods: no two of them share a colour and marker (the default cycle repeats
    after 10), and a method named again (in another panel) keeps its first style."""
    names = [f"m{i}" for i in range(25)]
    styles = method_styles([*names, "m3"])
    assert list(styles) == names
    assert len({(style["color"], style["marker"]) for style in styles.values()}) == 25
    assert len({style["color"] for style in list(styles.values())[:20]}) == 20


def test_report_spread_stops_where_one_seeds_runs_disagree(tmp_path, capsys):
    runs = seed_runs(tmp_path, shared_2d_seed0=BETTER)
    assert report.main([*map(str, runs), "--spread", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "2d[s_l=1] on davis (cross_video) for seed 0 differs between runs a0 (68.7500) and b0 (85.0000)" in err
    assert not (tmp_path / "pr_curves.png").exists()


def test_report_metrics_choose_the_columns(tmp_path, capsys):
    run = write_run(tmp_path / "run", {"AirObject": BETTER})
    assert report.main([str(run), "--metrics", "f1, pr_auc", "--out", str(tmp_path)]) == 0
    assert capsys.readouterr().out.strip().splitlines() == [
        "| Method | F1 | PR-AUC |",
        "|---|---:|---:|",
        "| AirObject | 88.89 | 85.00 |",
    ]
    with pytest.raises(SystemExit):
        report.main([str(run), "--metrics", "pr_auc,auc"])
    assert "--metrics: unknown ['auc']" in capsys.readouterr().err

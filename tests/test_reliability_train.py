"""Mistakes caught before training, checkpoints that cannot be half-written, resumes that resume (issue 10)."""

from __future__ import annotations

import csv
import errno
import pickle
import time
from pathlib import Path

import pytest
import torch
from conftest import SMALL_MODEL, compose_config

from airobject_pyg import evaluate, train
from airobject_pyg.checks import CheckpointError, ConfigError, read_checkpoint
from airobject_pyg.lightning import resume as resume_module
from airobject_pyg.lightning.resume import AtomicCheckpointIO
from airobject_pyg.pipeline import kept_checkpoint

TINY = ["data=synthetic_tiny", *SMALL_MODEL]


def metrics_rows(run_dir: Path, stage: str) -> list[dict]:
    with (run_dir / "logs" / stage / "metrics.csv").open(newline="") as handle:
        return list(csv.DictReader(handle))


def epochs_logged(run_dir: Path, stage: str) -> list[int]:
    return sorted({int(r["epoch"]) for r in metrics_rows(run_dir, stage) if r.get("val/pr_auc")})


@pytest.fixture(scope="module")
def tcn_run(tmp_path_factory, tiny_home) -> Path:
    """A tiny AirObject run: stage 1 for 3 epochs, stage 2 for 1 (its checkpoints are the tests' inputs).

    The best epoch is made the first (monitor the epoch number, lowest best), so that "last" and "best" differ.
    """
    run_dir = tmp_path_factory.mktemp("tcn_run")
    best_is_first = ["callbacks.model_checkpoint.monitor=epoch", "callbacks.model_checkpoint.mode=min"]
    overrides = ["experiment=ablation_tcn", *TINY, *best_is_first, "stage1.max_epochs=3", "stage2.max_epochs=1"]
    cfg = compose_config("train", overrides, run_dir, tiny_home)
    train.main(cfg)
    return run_dir


def test_last_ckpt_is_the_last_epoch(tcn_run):
    last = torch.load(tcn_run / "checkpoints" / "stage1" / "last.ckpt", map_location="cpu", weights_only=False)
    assert last["epoch"] == 2  # the third of 3 epochs (0-based), whichever epoch was best
    assert epochs_logged(tcn_run, "stage1") == [0, 1, 2]
    folder = tcn_run / "checkpoints" / "stage1"
    best = [p.name for p in folder.glob("epoch*.ckpt")]
    assert len(best) == 1 and best[0].startswith("epoch000") and not list(folder.glob("last-v*.ckpt"))


def test_resuming_stage2_skips_stage1_and_keeps_the_logs(tcn_run, tiny_home, tmp_path):
    stage1_files = {p: p.stat().st_mtime_ns for p in (tcn_run / "checkpoints" / "stage1").iterdir()}
    rows_before = metrics_rows(tcn_run, "stage2")
    overrides = ["experiment=ablation_tcn", *TINY, "stage1.max_epochs=3", "stage2.max_epochs=2"]
    overrides.append(f"stage2.resume={tcn_run / 'checkpoints' / 'stage2' / 'last.ckpt'}")
    train.main(compose_config("train", overrides, tcn_run, tiny_home))
    assert {p: p.stat().st_mtime_ns for p in (tcn_run / "checkpoints" / "stage1").iterdir()} == stage1_files
    last = torch.load(tcn_run / "checkpoints" / "stage2" / "last.ckpt", map_location="cpu", weights_only=False)
    assert last["epoch"] == 1
    rows_after = metrics_rows(tcn_run, "stage2")
    assert rows_after[: len(rows_before)] == rows_before and len(rows_after) > len(rows_before)
    assert epochs_logged(tcn_run, "stage2") == [0, 1]


def test_resuming_stage1_appends_to_its_metrics(tcn_run, tiny_home, tmp_path):
    run_dir = tmp_path / "run"
    base = ["experiment=baseline_2d", *TINY]
    train.main(compose_config("train", [*base, "stage1.max_epochs=1"], run_dir, tiny_home))
    assert epochs_logged(run_dir, "stage1") == [0]
    resume = f"stage1.resume={run_dir / 'checkpoints' / 'stage1' / 'last.ckpt'}"
    train.main(compose_config("train", [*base, "stage1.max_epochs=2", resume], run_dir, tiny_home))
    assert epochs_logged(run_dir, "stage1") == [0, 1]


def write_bad(path: Path, kind: str, good: Path) -> Path:
    if kind == "truncated":
        data = good.read_bytes()
        path.write_bytes(data[: len(data) // 2])
    elif kind == "empty":
        path.write_bytes(b"")
    elif kind == "text":
        path.write_text("epoch=3 val/pr_auc=0.91\n")
    elif kind == "foreign pickle":
        path.write_bytes(pickle.dumps({"weights": [1, 2, 3]}))
    elif kind == "torch list":
        torch.save([1, 2, 3], path)
    elif kind == "other torch file":
        torch.save({"state_dict": {}, "hyper_parameters": {"lr": 1e-3}}, path)
    return path


BAD = {
    "truncated": "is a damaged or truncated PyTorch checkpoint",
    "empty": r"is empty \(0 bytes\)",
    "text": "is not a PyTorch checkpoint",
    "foreign pickle": "is not a PyTorch checkpoint",
    "torch list": "is not a Lightning checkpoint",
    "other torch file": "is not an airobject_pyg checkpoint",
}


@pytest.mark.parametrize("kind", sorted(BAD))
def test_each_bad_checkpoint_is_named_with_its_reason(kind, tcn_run, tmp_path):
    path = write_bad(tmp_path / "model.ckpt", kind, tcn_run / "checkpoints" / "stage2" / "last.ckpt")
    with pytest.raises(CheckpointError, match=rf"model\.ckpt .*{BAD[kind]}"):
        read_checkpoint(path)
    home = tmp_path / "home"
    cfg = compose_config("evaluate", [f"checkpoint={path}", "data=synthetic_tiny"], tmp_path / "out", home)
    with pytest.raises(CheckpointError, match=BAD[kind]):
        evaluate.main(cfg)
    assert not home.exists()  # refused before any data was generated or extracted


def refused_fast(overrides: list[str], tmp_path: Path, error=ConfigError, match: str = "") -> None:
    home = tmp_path / "home"
    cfg = compose_config("train", [*TINY, *overrides], tmp_path / "run", home)
    start = time.perf_counter()
    with pytest.raises(error, match=match):
        train.main(cfg)
    assert time.perf_counter() - start < 30 and not home.exists()  # before data preparation, let alone stage 1


@pytest.mark.parametrize(
    ("override", "match"),
    [
        ("stage1.max_epochs=-1", r"stage1.max_epochs must be an integer >= 1, got -1 \(-1, Lightning's 'train"),
        ("stage2.max_epochs=0", "stage2.max_epochs must be an integer >= 1, got 0"),
        ("datamodule.seq_len=0", "datamodule.seq_len must be an integer >= 1, got 0"),
        ("eval.negatives=bogus", r"eval.negatives must be one of \('within_video', 'cross_video'\), got 'bogus'"),
        ("stage2.module.train_negatives=all", "stage2.module.train_negatives must be one of"),
        ("datamodule.batch_size=1", "datamodule.batch_size must be an integer >= 2"),
        ("eval.seq_len=[1,0]", "eval.seq_len must be null, an integer >= 1"),
        ("stage1.monitor=best", "stage1.monitor must be frame or mean, got 'best'"),
        ("eval.by_part=yes", "eval.by_part must be true or false, got 'yes'"),
    ],
)
def test_bad_values_are_refused_before_any_work(override, match, tmp_path):
    refused_fast(["experiment=ablation_tcn", override], tmp_path, match=match)


def test_a_mean_monitor_without_a_mean_is_refused_before_any_work(tmp_path):
    home = tmp_path / "home"
    netvlad = ["experiment=baseline_seqnet", "data=synthetic_tiny", "stage1.monitor=mean"]
    cfg = compose_config("train", netvlad, tmp_path / "run", home)
    with pytest.raises(ConfigError, match="stage1.monitor=mean .* model=seqnet reports none"):
        train.main(cfg)
    assert not home.exists()  # before data preparation


def test_wrong_stage_and_missing_checkpoints_are_refused_before_any_work(tcn_run, tmp_path):
    stage1 = tcn_run / "checkpoints" / "stage1" / "last.ckpt"
    stage2 = tcn_run / "checkpoints" / "stage2" / "last.ckpt"
    base = ["experiment=ablation_tcn"]
    refused_fast([*base, f"stage1.checkpoint={stage2}"], tmp_path, CheckpointError, "is a stage 2 .* takes a stage 1")
    refused_fast([*base, f"stage2.resume={stage1}"], tmp_path, CheckpointError, "is a stage 1 .* takes a stage 2")
    refused_fast([*base, f"stage2.resume={tmp_path / 'nope.ckpt'}"], tmp_path, CheckpointError, "does not exist")
    refused_fast([*base, f"stage1.resume={stage1}", "model.encoder.hidden=16"], tmp_path, CheckpointError, "another")
    refused_fast([*base, f"stage1.checkpoint={stage1}", "features=orb_teblid"], tmp_path, CheckpointError, "128-D")
    refused_fast(["experiment=baseline_2d", f"stage2.resume={stage2}"], tmp_path, ConfigError, "has no stage 2")


def test_a_failed_checkpoint_write_keeps_the_previous_file(tmp_path, monkeypatch):
    path = tmp_path / "last.ckpt"
    io = AtomicCheckpointIO()
    io.save_checkpoint({"epoch": 1, "state_dict": {"w": torch.ones(3)}}, path)

    def disk_full(obj, handle):
        handle.write(b"PK\x03\x04 half a checkpoint")
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(resume_module.torch, "save", disk_full)
    with pytest.raises(OSError, match="No space left"):
        io.save_checkpoint({"epoch": 2, "state_dict": {"w": torch.zeros(3)}}, path)
    assert torch.load(path, weights_only=False)["epoch"] == 1
    assert [p.name for p in tmp_path.iterdir()] == ["last.ckpt"]


def test_an_empty_evaluation_says_why(tmp_path, tiny_home):
    cfg = compose_config("train", ["experiment=baseline_2d", *TINY, "stage1.max_epochs=1"], tmp_path, tiny_home)
    from airobject_pyg.pipeline import make_datamodule

    datamodule = make_datamodule(cfg)
    for track in datamodule.load_tracks("test"):  # every object down to 3 valid frames
        del track.frames[3:], track.graphs[3:]
    with pytest.raises(ValueError, match="nothing to evaluate. The protocol needs objects with at least 4 valid"):
        datamodule.eval_dataloader("test")


def test_a_mean_monitor_keeps_the_epoch_with_the_best_3d_baseline(tmp_path, tiny_home):
    # stage1.monitor=mean: the epoch kept is the one whose per-sequence mean (the 3D baseline) scores best on
    # validation, named by that score; the frame descriptor's own score does not choose.
    overrides = ["experiment=ablation_tcn", *TINY, "stage1.max_epochs=3", "stage2.max_epochs=1", "stage1.monitor=mean"]
    train.main(compose_config("train", overrides, tmp_path, tiny_home))
    rows = [r for r in metrics_rows(tmp_path, "stage1") if r.get("val/3d_baseline/pr_auc")]
    assert len(rows) == 3
    best = max(rows, key=lambda r: float(r["val/3d_baseline/pr_auc"]))
    kept = kept_checkpoint(tmp_path, "stage1")
    assert kept.name == f"epoch{int(best['epoch']):03d}-pr_auc{float(best['val/3d_baseline/pr_auc']):.4f}.ckpt"

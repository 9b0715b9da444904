"""A stage's start as a candidate of the epoch choice: stage 2 started from the 2D head
(``stage2.start_as_candidate``), stages 0-1 with a frame model that starts at its floor (``stage1.start_as_candidate``).
"""

from __future__ import annotations

import csv

import lightning as L
import pytest
import torch
from conftest import SMALL_MODEL, compose_config

from airobject_pyg import train
from airobject_pyg.lightning.modules import FrameModule
from airobject_pyg.pipeline import fit_stage1, fit_stage2, make_datamodule

TINY = ["experiment=ablation_tcn", "data=synthetic_tiny", *SMALL_MODEL, "stage2.init_from_frame_head=true"]


@pytest.fixture(scope="module")
def stage1_checkpoint(tmp_path_factory, tiny_home):
    run_dir = tmp_path_factory.mktemp("stage1")
    train.main(compose_config("train", [*TINY, "stage1.max_epochs=1", "stage2.max_epochs=1"], run_dir, tiny_home))
    return next((run_dir / "checkpoints" / "stage1").glob("epoch*.ckpt"))


def fit(stage1_checkpoint, run_dir, tiny_home, *overrides):
    cfg = compose_config(
        "train",
        [*TINY, f"stage1.checkpoint={stage1_checkpoint}", "stage2.start_as_candidate=true", *overrides],
        run_dir,
        tiny_home,
    )
    datamodule = make_datamodule(cfg)
    datamodule.prepare_data()
    stage1 = FrameModule.load_from_checkpoint(stage1_checkpoint, map_location="cpu")
    module = fit_stage2(cfg, datamodule, stage1, run_dir)
    trainer = L.Trainer(logger=False, enable_progress_bar=False, enable_model_summary=False)
    score = trainer.validate(module, datamodule=datamodule.sampling("sequences"), verbose=False)[0]["val/pr_auc"]
    with (run_dir / "logs" / "stage2" / "metrics.csv").open(newline="") as handle:
        logged = [float(r["val/pr_auc"]) for r in csv.DictReader(handle) if r.get("val/pr_auc")]
    return module, stage1, score, logged


def test_the_start_is_kept_when_no_epoch_beats_it(stage1_checkpoint, tmp_path, tiny_home):
    # lr 0: every epoch scores the start's PR-AUC; a tie keeps the start.
    module, stage1, score, logged = fit(
        stage1_checkpoint, tmp_path, tiny_home, "stage2.module.lr=0", "stage2.max_epochs=2"
    )
    assert len(logged) == 3  # the start, then 2 epochs
    assert score == pytest.approx(logged[0])
    head = stage1.frame_model.head.lin.weight
    torch.testing.assert_close(module.temporal.conv.weight[:, :, 0], head)
    kept = list((tmp_path / "checkpoints" / "stage2").glob("start-pr_auc*.ckpt"))
    assert len(kept) == 1
    state = torch.load(kept[0], map_location="cpu", weights_only=False)["state_dict"]
    torch.testing.assert_close(state["temporal.conv.weight"][:, :, 0], head)


def test_the_module_returned_scores_the_best_of_start_and_epochs(stage1_checkpoint, tmp_path, tiny_home):
    module, _, score, logged = fit(
        stage1_checkpoint, tmp_path, tiny_home, "stage2.module.lr=1e-3", "stage2.max_epochs=3"
    )
    assert len(logged) == 4
    assert score == pytest.approx(max(logged), abs=1e-6)


def test_a_random_start_is_no_candidate(stage1_checkpoint, tmp_path, tiny_home):
    # lr 0 and no init from the head: the random start ties every epoch, yet an epoch is what stage 2 returns.
    fit(
        stage1_checkpoint,
        tmp_path,
        tiny_home,
        "stage2.module.lr=0",
        "stage2.max_epochs=1",
        "stage2.init_from_frame_head=false",
    )
    folder = tmp_path / "checkpoints" / "stage2"
    assert not list(folder.glob("start-*.ckpt")) and list(folder.glob("epoch*.ckpt"))


AT_FLOOR = [
    "data=synthetic_tiny",
    "model=airobject_semantic",
    "model.encoder.d_crop=0",  # SIFT features carry no crops
    "model.encoder.d_o=160",
    "model.encoder.hidden=32",
    "stage1.start_as_candidate=true",
    "stage1.max_epochs=1",
]


def test_a_frame_model_at_its_floor_keeps_its_start_when_no_epoch_beats_it(tmp_path, tiny_home):
    # lr 0: the gate of the GAT branch stays shut, so every epoch ties the start, and a tie keeps the start.
    cfg = compose_config("train", [*AT_FLOOR, "stage1.module.lr=0"], tmp_path, tiny_home)
    datamodule = make_datamodule(cfg)
    module = fit_stage1(cfg, datamodule, tmp_path)
    assert module.frame_model.starts_at_floor
    assert len(list((tmp_path / "checkpoints" / "stage1").glob("start-pr_auc*.ckpt"))) == 1
    assert module.frame_model.encoder.floor.gate.item() == 0.0


def test_a_random_frame_model_is_no_candidate(tmp_path, tiny_home, caplog):
    cfg = compose_config(
        "train",
        ["data=synthetic_tiny", *SMALL_MODEL, "stage1.start_as_candidate=true", "stage1.max_epochs=1"],
        tmp_path,
        tiny_home,
    )
    with caplog.at_level("WARNING"):
        fit_stage1(cfg, make_datamodule(cfg), tmp_path)
    assert "no effect on a randomly initialised frame model" in caplog.text
    assert not list((tmp_path / "checkpoints" / "stage1").glob("start-*.ckpt"))

"""The experiments end to end on the tiny synthetic data: configs, both stages, checkpoints, evaluation."""

from __future__ import annotations

import json

import lightning as L
import pytest
import torch
from conftest import CONF_DIR, SMALL_MODEL, SMALL_SEMANTIC, compose_config, shared_data
from hydra.utils import instantiate
from lightning.pytorch.utilities import rank_zero_only

from airobject_pyg import evaluate, train
from airobject_pyg.checks import ConfigError
from airobject_pyg.lightning.modules import FrameModule, SequenceModule
from airobject_pyg.pipeline import evaluate as evaluate_module
from airobject_pyg.pipeline import evaluate_and_write, make_datamodule, resolved

EXPERIMENTS = sorted(p.stem for p in (CONF_DIR / "experiment").glob("*.yaml"))
NETVLAD_SMALL = ["model.frame_model.netvlad.num_clusters=4"]
PRETRAIN_SMALL = [*SMALL_MODEL, "pretrain.data.splits.train.limit=4"]
SMALL = {
    "baseline_netvlad": NETVLAD_SMALL,
    "baseline_seqnet": [*NETVLAD_SMALL, "model.temporal.out_dim=64"],
    "pretrain": PRETRAIN_SMALL,
    "airobject_real": SMALL_SEMANTIC,
}
NEEDS_SHARED_DATA = {"pretrain"}  # its pre-training images are COCO's and DAVIS's


def tiny(experiment: str) -> list[str]:
    """Overrides of a fast run of an experiment on the tiny synthetic data."""
    return [f"experiment={experiment}", "data=synthetic_tiny", *SMALL.get(experiment, SMALL_MODEL)]


def test_every_experiment_is_tested():
    assert len(EXPERIMENTS) == 13
    assert {"ablation_tcn", "baseline_netvlad", "baseline_seqnet", "ablation_topology"} <= set(EXPERIMENTS)


@pytest.mark.parametrize("experiment", EXPERIMENTS)
def test_experiment_fast_dev_run(experiment, tmp_path, tiny_home):
    if experiment in NEEDS_SHARED_DATA:
        shared_data()
    cfg = compose_config("train", [*tiny(experiment), "+trainer.fast_dev_run=true"], tmp_path, tiny_home)
    results = train.main(cfg)
    written = json.loads((tmp_path / "results.json").read_text())
    assert set(results) == {k for k in written if not k.startswith("_")}
    assert (tmp_path / "pr_curve.png").stat().st_size > 0
    expected = {cfg.model.frame_name, "baseline_mean_descriptor"}
    expected |= {cfg.model.name} if cfg.model.get("temporal") else set()
    assert expected <= set(results)
    for summary in results.values():
        assert 0.0 <= summary["pr_auc"] <= 1.0
        assert len(summary["curve"]["precision"]) == 51


def test_the_real_recipe_trains_with_the_crop_embedding_as_an_input(tmp_path, tiny_home):
    # The earlier form of the recipe (README, Real video): each frame's crop embedding enters the encoder's residual.
    overrides = [*tiny("airobject_real"), "model.encoder.d_crop=1280", "+trainer.fast_dev_run=true"]
    cfg = compose_config("train", overrides, tmp_path, tiny_home)
    results = train.main(cfg)
    assert {cfg.model.name, "baseline_crop_embedding", "baseline_mean_descriptor"} <= set(results)


def test_the_real_recipe_trains_netvlad_and_seqnet_the_same_way(tmp_path, tiny_home):
    # The baselines of the real recipe's table: stages 1-2 as for AirObject (cross-video negatives, SeqNet from
    # cached NetVLAD frame descriptors), only the networks differ.
    overrides = [
        "experiment=airobject_real",
        "data=synthetic_tiny",
        "model=seqnet",
        "stage1.monitor=frame",
        *SMALL_SEMANTIC[:6],
        *SMALL["baseline_seqnet"],
        "+trainer.fast_dev_run=true",
    ]
    cfg = compose_config("train", overrides, tmp_path, tiny_home)
    assert cfg.stage2.module.cached_features and cfg.stage2.module.train_negatives == "cross_video"
    results = train.main(cfg)
    assert {"netvlad", "seqnet", "baseline_mean_descriptor"} <= set(results)


def test_the_real_recipe_validates_on_the_test_videos_objects_unseen_coco_views_and_pedestrians(tmp_path, tiny_home):
    cfg = compose_config("train", ["experiment=airobject_real"], tmp_path, tiny_home)
    splits = resolved(cfg.data.splits)
    labelled, views, pedestrians = splits["val"]["parts"]
    assert labelled == splits["test"] and labelled["videos"].endswith("davis2016_val.txt")
    assert pedestrians["_target_"].endswith("MotsDataset") and pedestrians["root"].endswith("mots_0005")
    # The views of one half of the COCO images train, of the other half validate; the rest of their settings agree.
    trained = next(p for p in splits["train"]["parts"] if p["_target_"].endswith("HomographyViews"))
    assert views["_target_"].endswith("HomographyViews") and views["views"] >= 4  # 2 frames per half
    assert (trained["sources"][0]["part"], views["sources"][0]["part"]) == ([0, 2], [1, 2])
    strip = lambda v: {  # noqa: E731
        **{k: x for k, x in v.items() if k != "limit"},
        "sources": [{k: x for k, x in s.items() if k != "part"} for s in v["sources"]],
    }
    assert strip(trained) == strip(views) and views["limit"] == 100 and trained.get("limit") is None
    assert cfg.data.roles.test == "val"  # the labelled objects choose epochs: reported as validation numbers
    assert not cfg.get("pretrain")  # no stage 0 (it never beat its start on this backend)
    assert cfg.model.temporal.normalize_frames and cfg.stage2.init_from_frame_head and cfg.stage2.start_as_candidate
    assert cfg.features.name == "semantic" and cfg.features.crops and cfg.model.encoder.floor_residual
    assert cfg.model.encoder.d_crop == 0  # validation chose the nodes alone over the crop as an input (README)
    assert cfg.model.frame_model.head.init == "identity" and cfg.stage1.start_as_candidate
    assert cfg.stage1.monitor == "mean"  # the TCN starts from the 3D baseline: stage 1 is chosen by it


def _datamodule(cfg):
    dm = make_datamodule(cfg)
    dm.prepare_data()
    return dm


def _stage1(cfg) -> FrameModule:
    return instantiate(cfg.stage1.module)


def test_stage2_freezes_stage1_parameters_and_batchnorm(tmp_path, tiny_home):
    cfg = compose_config("train", tiny("ablation_tcn"), tmp_path, tiny_home)
    dm = _datamodule(cfg)
    stage1 = _stage1(cfg)
    stage2 = SequenceModule(frame_model=stage1.hparams.frame_model, temporal=resolved(cfg.model.temporal))
    stage2.load_frame_model(stage1.frame_model.state_dict())
    before = {k: v.clone() for k, v in stage2.frame_model.state_dict().items()}
    temporal_before = {k: v.clone() for k, v in stage2.temporal.state_dict().items()}
    dm = dm.sampling("sequences")
    stage2.train()
    assert not stage2.frame_model.training  # BatchNorm keeps its running statistics
    optimizer = stage2.configure_optimizers()
    for _, batch in zip(range(3), dm.train_dataloader()):
        optimizer.zero_grad()
        stage2.training_step(batch, 0).backward()
        optimizer.step()
    after = stage2.frame_model.state_dict()
    assert any("running_mean" in k for k in after)
    for k, v in before.items():
        assert torch.equal(v, after[k]), f"stage-1 tensor {k} changed in stage 2"
    assert any(not torch.equal(v, stage2.temporal.state_dict()[k]) for k, v in temporal_before.items())


def test_validation_metrics_are_registered_once_and_reset_every_epoch(tmp_path, tiny_home):
    cfg = compose_config("train", tiny("ablation_tcn"), tmp_path, tiny_home)
    dm = _datamodule(cfg)
    module = instantiate(cfg.stage2.module, frame_model=resolved(cfg.model.frame_model))
    assert list(module.val_metrics) == list(module.describer.names)
    assert all(metric in set(module.modules()) for metric in module.val_metrics.values())  # they move with .to()
    trainer = L.Trainer(logger=False, enable_checkpointing=False, enable_progress_bar=False, accelerator="cpu")
    first, second = (trainer.validate(module, datamodule=dm, verbose=False)[0] for _ in range(2))
    assert first == second and all(metric.update_count == 0 for metric in module.val_metrics.values())
    expected = module.describer.for_inference().run(dm.val_dataloader())
    assert set(first) == {"val/pr_auc"} | {f"val/{name}/pr_auc" for name in expected if name != cfg.model.name}
    assert "baseline_crop_embedding" not in expected  # no crop embeddings in these features: nothing logged
    for name, descriptors in expected.items():
        key = "val/pr_auc" if name == cfg.model.name else f"val/{name}/pr_auc"
        assert first[key] == pytest.approx(descriptors.score(cfg.stage2.module.negatives)["pr_auc"], abs=1e-6)


def test_only_process_zero_writes_the_results(tmp_path, tiny_home, monkeypatch):
    cfg = compose_config("train", tiny("baseline_2d"), tmp_path, tiny_home)
    dm, module = _datamodule(cfg), _stage1(cfg)
    monkeypatch.setattr(rank_zero_only, "rank", 1)
    assert evaluate_and_write(cfg, dm, module, tmp_path / "rank1")
    assert not (tmp_path / "rank1").exists()
    monkeypatch.setattr(rank_zero_only, "rank", 0)
    evaluate_and_write(cfg, dm, module, tmp_path / "rank0")
    assert {p.name for p in (tmp_path / "rank0").iterdir()} == {"results.json", "pr_curve.png"}


def test_checkpoint_round_trip_gives_the_same_numbers(tmp_path, tiny_home):
    cfg = compose_config(
        "train", [*tiny("ablation_tcn"), "stage1.max_epochs=1", "stage2.max_epochs=1"], tmp_path, tiny_home
    )
    results = train.main(cfg)
    ckpt = tmp_path / "checkpoints" / "stage2" / "last.ckpt"
    assert ckpt.is_file() and (tmp_path / "checkpoints" / "stage1" / "last.ckpt").is_file()
    module = SequenceModule.load_from_checkpoint(ckpt, map_location="cpu")
    dm = _datamodule(cfg)
    again = evaluate_module(cfg, dm, module)
    assert again.keys() == results.keys()
    for name in results:
        assert again[name]["pr_auc"] == pytest.approx(results[name]["pr_auc"], abs=1e-9), name


def test_resume_continues_the_step_count(tmp_path, tiny_home):
    cfg = compose_config("train", tiny("baseline_2d"), tmp_path, tiny_home)
    dm = _datamodule(cfg)
    dm = dm.sampling("frames")
    first = L.Trainer(
        max_epochs=1,
        logger=False,
        enable_progress_bar=False,
        default_root_dir=tmp_path,
        limit_val_batches=0,
        enable_checkpointing=False,
    )
    module = _stage1(cfg)
    first.fit(module, datamodule=dm)
    steps = first.global_step
    assert steps > 0
    path = tmp_path / "one_epoch.ckpt"
    first.save_checkpoint(path)
    second = L.Trainer(
        max_epochs=2,
        logger=False,
        enable_progress_bar=False,
        default_root_dir=tmp_path,
        limit_val_batches=0,
        enable_checkpointing=False,
    )
    second.fit(_stage1(cfg), datamodule=dm, ckpt_path=path)
    assert second.global_step == 2 * steps
    assert second.current_epoch == 2


LEARNING_DATA = [
    "data.generator.num_videos={train: 6, val: 1, test: 1}",
    "data.generator.frames=12",
    "data.generator.objects=4",
]


def test_training_learns_on_a_small_generated_dataset(tmp_path, tiny_home):
    """Both stages fit their training videos: PR-AUC there clearly beats the untrained model's (seed 1; margins
    0.1 for the 2D baseline after stage 1 and for AirObject after stage 2)."""
    cfg = compose_config("train", [*tiny("ablation_tcn"), *LEARNING_DATA, "seed=1"], tmp_path, tiny_home)
    dm = _datamodule(cfg)
    L.seed_everything(1)
    untrained = SequenceModule(frame_model=resolved(cfg.model.frame_model), temporal=resolved(cfg.model.temporal))
    scores = evaluate_module(cfg, dm, untrained, "train")
    before_2d, before = scores["2d_baseline"]["pr_auc"], scores["airobject"]["pr_auc"]
    fit = dict(logger=False, enable_progress_bar=False, limit_val_batches=0, enable_checkpointing=False)

    stage1 = instantiate(cfg.stage1.module, lr=1e-3)
    dm = dm.sampling("frames")
    L.Trainer(max_epochs=10, **fit).fit(stage1, datamodule=dm)
    after_2d = evaluate_module(cfg, dm, stage1, "train")["2d_baseline"]["pr_auc"]
    assert after_2d > before_2d + 0.1, (before_2d, after_2d)

    stage2 = instantiate(cfg.stage2.module, frame_model=stage1.hparams.frame_model, lr=1e-3)
    stage2.load_frame_model(stage1.frame_model.state_dict())
    dm = dm.sampling("sequences")
    L.Trainer(max_epochs=10, **fit).fit(stage2, datamodule=dm)
    after = evaluate_module(cfg, dm, stage2, "train")["airobject"]["pr_auc"]
    assert after > before + 0.1, (before, after)


def test_evaluate_a_checkpoint_on_real_davis(tmp_path, tiny_home):
    data = shared_data()
    cfg = compose_config("train", [*tiny("ablation_tcn"), "+trainer.fast_dev_run=true"], tmp_path / "train", tiny_home)
    train.main(cfg)
    ckpt = tmp_path / "train" / "stage.ckpt"
    module = SequenceModule(
        frame_model=resolved(cfg.model.frame_model),
        temporal=resolved(cfg.model.temporal),
        provenance=resolved(cfg.provenance),
    )
    L.Trainer(logger=False).strategy.connect(module)
    torch.save(
        {
            "state_dict": module.state_dict(),
            "hyper_parameters": dict(module.hparams),
            "pytorch-lightning_version": L.__version__,
        },
        ckpt,
    )
    overrides = [
        f"checkpoint={ckpt}",
        "data=davis",
        f"data.root={data / 'davis2017_multi'}",
        "eval.negatives=cross_video",
        "eval.seq_len=[1,null]",
    ]
    results = evaluate.main(compose_config("evaluate", overrides, tmp_path / "eval", tiny_home))
    assert {"airobject[s_l=1]", "airobject[s_l=half]", "2d_baseline[s_l=half]"} <= set(results)
    meta = json.loads((tmp_path / "eval" / "results.json").read_text())["_meta"]
    assert meta["dataset"] == "davis" and meta["negatives"] == "cross_video"

    wrong = compose_config("evaluate", [*overrides, "features=orb_teblid"], tmp_path / "eval2", tiny_home)
    with pytest.raises(ValueError, match="dim 128"):
        evaluate.main(wrong)

    # Another split of a data config (a recipe's validation set), labelled by its role; an unknown one is refused.
    on_val = [f"checkpoint={ckpt}", "data=synthetic_tiny", "split=val"]
    val_results = evaluate.main(compose_config("evaluate", on_val, tmp_path / "val", tiny_home))
    assert json.loads((tmp_path / "val" / "results.json").read_text())["_meta"]["split"] == "val"
    assert 0.0 <= val_results["airobject"]["pr_auc"] <= 1.0
    with pytest.raises(ConfigError, match="split='nope' is not a split of data=synthetic_tiny"):
        evaluate.main(compose_config("evaluate", [*on_val, "split=nope"], tmp_path / "nope", tiny_home))


def test_a_tiny_real_data_run_learns(tmp_path, tiny_home):
    """Stage 0 on random views of 40 real COCO photos (the first source's first images), validated on 4 real
    DAVIS-2016 videos (cross-video): the trained 2D baseline beats the same model untrained by 2 PR-AUC points."""
    shared_data()
    val = "[boat,car-turn,hike,surf]"
    overrides = [
        "experiment=pretrain",
        *SMALL_MODEL,
        "pretrain.data.splits.train.limit=40",
        "pretrain.max_epochs=2",
        f"data.splits.val.videos={val}",
        "seed=0",
    ]
    cfg = compose_config("train", overrides, tmp_path, tiny_home)
    results = train.main(cfg)
    untrained = FrameModule(frame_model=resolved(cfg.model.frame_model), name=cfg.model.frame_name)
    dm = make_datamodule(cfg)
    before = evaluate_module(cfg, dm, untrained)
    gain = results["2d_baseline"]["pr_auc"] - before["2d_baseline"]["pr_auc"]
    # Measured: 58.0 -> 62.5 (seed 0). Half of that gain is the bar.
    assert gain > 0.02, (before["2d_baseline"]["pr_auc"], results["2d_baseline"]["pr_auc"])


def test_pretraining_settings_without_data_are_a_clear_error(tmp_path, tiny_home):
    from airobject_pyg.pipeline import fit_stage0

    cfg = compose_config("train", ["experiment=airobject_real", "+pretrain.max_epochs=2"], tmp_path, tiny_home)
    with pytest.raises(ValueError, match="pretrain has settings .* but no data"):
        fit_stage0(cfg, tmp_path)
    given = ["experiment=airobject_real", "+pretrain.max_epochs=2", "stage1.checkpoint=x.ckpt"]
    skipped = compose_config("train", given, tmp_path, tiny_home)
    assert fit_stage0(skipped, tmp_path) is None


def test_stage0_validates_from_the_main_datas_cache(tmp_path, tiny_home, monkeypatch):
    # Stage 0's val split is the main data's: one extraction serves stages 0, 1 and 2.
    from airobject_pyg.pipeline import stages

    shared_data()
    cfg = compose_config("train", tiny("pretrain"), tmp_path, tiny_home)
    seen = {}
    monkeypatch.setattr(stages, "fit_stage", lambda cfg, stage, module, dm, *a, **k: seen.update(dm=dm))
    stages.fit_stage0(cfg, tmp_path)
    dm = seen["dm"]
    assert dm.cache("val").dataset_name.startswith(f"{cfg.data.name}-")
    assert dm.cache("val").directory == make_datamodule(cfg).cache("val").directory
    assert dm.cache("train").dataset_name.startswith(f"{cfg.pretrain.data.name}-")


def save_module(module: L.LightningModule, path):
    """A Lightning checkpoint of a module as it is (no training)."""
    L.Trainer(logger=False).strategy.connect(module)
    state = {"state_dict": module.state_dict(), "hyper_parameters": dict(module.hparams)}
    torch.save({**state, "pytorch-lightning_version": L.__version__}, path)
    return path


def test_stage0_can_come_from_a_checkpoint(tmp_path, tiny_home):
    from airobject_pyg.checks import CheckpointError, check_train_config
    from airobject_pyg.pipeline import fit_stage0

    overrides = ["experiment=pretrain", "data=synthetic_tiny", *SMALL_MODEL]
    cfg = compose_config("train", overrides, tmp_path, tiny_home)
    torch.manual_seed(3)
    trained = save_module(_stage1(cfg), tmp_path / "stage0.ckpt")
    cfg = compose_config("train", [*overrides, f"pretrain.checkpoint={trained}"], tmp_path, tiny_home)
    check_train_config(cfg)
    start = fit_stage0(cfg, tmp_path)  # no pre-training data is read: the checkpoint is stage 0's result
    expected = torch.load(trained, weights_only=False)["state_dict"]
    assert all(torch.equal(v, expected[f"frame_model.{k}"]) for k, v in start.frame_model.state_dict().items())
    assert not (tmp_path / "checkpoints").exists()
    mean = {"_target_": "airobject_pyg.nn.temporal.MeanOfFrames", "d_o": 64}
    stage2 = SequenceModule(frame_model=resolved(cfg.model.frame_model), temporal=mean, name="3d")
    s2 = save_module(stage2, tmp_path / "s2.ckpt")
    wrong = compose_config("train", [*overrides, f"pretrain.checkpoint={s2}"], tmp_path, tiny_home)
    with pytest.raises(CheckpointError, match="pretrain.checkpoint=.* takes a stage 1"):
        check_train_config(wrong)


def test_a_stage_s_own_trainer_arguments_override_the_trainer_for_that_stage_alone(tmp_path, tiny_home):
    """``stage1.trainer`` shortens stage 1 (the ablation sweep's complete graph and NetVLAD) and leaves stage 2."""
    from airobject_pyg.pipeline import make_trainer

    cfg = compose_config(
        "train", ["++trainer.limit_train_batches=0.5", "++stage1.trainer.limit_train_batches=0.25"], tmp_path, tiny_home
    )
    assert make_trainer(cfg, "stage1", 1, True, tmp_path).limit_train_batches == 0.25
    assert make_trainer(cfg, "stage2", 1, True, tmp_path).limit_train_batches == 0.5
    assert make_trainer(cfg, "stage0", 1, True, tmp_path).limit_train_batches == 0.5
    assert make_trainer(cfg, "stage1", 1, False, tmp_path).limit_val_batches == 0  # no val split: validation off


def test_the_checkpoint_a_run_kept_for_a_stage(tmp_path):
    from airobject_pyg.checks import CheckpointError
    from airobject_pyg.pipeline import kept_checkpoint

    folder = tmp_path / "checkpoints" / "stage1"
    folder.mkdir(parents=True)
    with pytest.raises(CheckpointError, match="holds no checkpoint"):
        kept_checkpoint(tmp_path, "stage1")
    for name in ("last.ckpt", "epoch001.ckpt", "epoch002.ckpt"):
        (folder / name).touch()
    assert kept_checkpoint(tmp_path, "stage1").name == "epoch002.ckpt"  # no validation: the last epoch
    for name in ("epoch003-pr_auc0.5000.ckpt", "epoch001-pr_auc0.6250.ckpt"):  # a resumed run can leave two
        (folder / name).touch()
    assert kept_checkpoint(tmp_path, "stage1").name == "epoch001-pr_auc0.6250.ckpt"
    (folder / "start-pr_auc0.6000.ckpt").touch()  # written only when the start is kept
    assert kept_checkpoint(tmp_path, "stage1").name == "start-pr_auc0.6000.ckpt"
    with pytest.raises(CheckpointError, match="has no stage2 checkpoints"):
        kept_checkpoint(tmp_path, "stage2")


def test_a_mixed_split_is_scored_by_part_as_each_part_alone(checkpoint, tmp_path, tiny_home):
    """``eval.by_part``: each part of a `VideoUnion` split scores as an evaluation of that part by itself (its items,
    its negatives), both negatives, every sequence length; the whole set's rows are unchanged (known answer)."""
    union = "{_target_:airobject_pyg.data.splits.VideoUnion,parts:[${data.splits.val},${data.splits.test}]}"
    base = [f"checkpoint={checkpoint}", "data=synthetic_tiny", "eval.seq_len=[2,null]"]
    alone = {}
    for split in ("val", "test"):
        for mode in ("within_video", "cross_video"):
            cfg = compose_config(
                "evaluate", [*base, f"split={split}", f"eval.negatives={mode}"], tmp_path / split, tiny_home
            )
            alone[split, mode] = evaluate.main(cfg)
    for mode in ("within_video", "cross_video"):
        overrides = [*base, f"+data.splits.both={union}", "split=both", "eval.by_part=true", f"eval.negatives={mode}"]
        whole = evaluate.main(compose_config("evaluate", [*overrides, "eval.by_part=false"], tmp_path / "w", tiny_home))
        found = evaluate.main(compose_config("evaluate", overrides, tmp_path / "parts", tiny_home))
        labels = {"val": "SyntheticDataset:JPEGImages#1", "test": "SyntheticDataset:JPEGImages#2"}  # one root: numbered
        assert set(found) == set(whole) | {f"{m} @{label}" for m in whole for label in labels.values()}
        for method, summary in whole.items():
            assert found[method]["pr_auc"] == summary["pr_auc"]
            for split, label in labels.items():
                assert found[f"{method} @{label}"]["pr_auc"] == pytest.approx(
                    alone[split, mode][method]["pr_auc"], abs=1e-12
                )
        assert json.loads((tmp_path / "parts" / "results.json").read_text())["_meta"]["split"] == "both"

"""The ablation sweep on the tiny synthetic data: one shared stage-1 model per seed, every variant's stage 2, the
evaluations at every sequence length, and the report's tables over two seeds."""

from __future__ import annotations

import copy
import ctypes.util
import gc
import json
import re
import statistics
from pathlib import Path

import pytest
import torch
from conftest import SMALL_MODEL, compose_config
from omegaconf import OmegaConf, open_dict

from airobject_pyg import ablate, report
from airobject_pyg.checks import ConfigError, check_ablate_config
from airobject_pyg.pipeline import ablation as sweep_module
from airobject_pyg.pipeline import (
    evaluate,
    evaluate_negatives,
    kept_checkpoint,
    load_checkpoint,
    make_datamodule,
    train_and_evaluate,
)
from airobject_pyg.pipeline.ablation import release_memory, resident_bytes

SEEDS = [0, 1]
SEQ_LEN = [1, 2, None]
RECIPE = [
    "data=synthetic_tiny",
    "model=airobject_real",
    "stage1.max_epochs=1",
    "stage2.max_epochs=1",
    "stage2.module.cached_features=true",
    "stage2.init_from_frame_head=true",  # as the real recipe: the TCNs start at the 3D baseline
    "+trainer.limit_train_batches=1",
    "+trainer.limit_val_batches=1",
    "print_config=false",
    # A stage 0 on the tiny train split, so that the complete-graph variant has the base run's stage 0 to start from.
    "pretrain=coco_davis",
    "pretrain.max_epochs=1",
    "pretrain.data.name=pretrain_tiny",
    "pretrain.data.splits.train=${data.splits.train}",
]
SEQNET_SMALL = ["model=seqnet", "model.frame_model.netvlad.num_clusters=4", "model.temporal.out_dim=64"]
EVALUATIONS = {"test": {"overrides": ["data=synthetic_tiny"], "negatives": ["within_video", "cross_video"]}}


def sweep_config(out: Path, home: Path, given_seed0: Path | None = None):
    """The sweep's own config with the tiny recipe: every AirObject variant small, SeqNet small, the tiny test split
    as the one evaluation; seed 0's base run given (as the lead's finished runs), seed 1's trained here."""
    lengths = "seq_len=[" + ",".join("null" if n is None else str(n) for n in SEQ_LEN) + "]"
    cfg = compose_config("ablate", [f"seeds={SEEDS}", lengths], out, home)
    with open_dict(cfg):
        cfg.recipe = [r.replace("${", "\\${") for r in RECIPE]  # interpolations of the train config, not this one
        cfg.evaluations = EVALUATIONS
        for name, variant in cfg.variants.items():
            variant.overrides = SEQNET_SMALL if name == "seqnet" else [*variant.overrides, *SMALL_MODEL]
            # The recipe's one epoch of one batch, not the variant's share of them.
            variant.overrides += [
                "++trainer.limit_train_batches=1",
                "++stage1.trainer.limit_train_batches=1",
                "stage2.max_epochs=1",
            ]
        if given_seed0 is not None:
            cfg.variants.tcn.runs = [str(given_seed0), None]
    return cfg


@pytest.fixture(scope="module")
def sweep(tmp_path_factory, tiny_home):
    """A finished base run for seed 0 (what the lead's seed runs are), then the sweep over two seeds."""
    root = tmp_path_factory.mktemp("ablate")
    given = root / "given_seed0"
    train_and_evaluate(compose_config("train", [*RECIPE, *SMALL_MODEL, "seed=0"], given, tiny_home))
    cfg = sweep_config(root / "sweep", tiny_home, given)
    folders = ablate.main(cfg)
    return cfg, folders, given


def results(folder: Path) -> tuple[dict, dict]:
    data = json.loads((folder / "results.json").read_text())
    return {k: v for k, v in data.items() if not k.startswith("_")}, data["_meta"]


def frame_weights(checkpoint: Path) -> dict[str, torch.Tensor]:
    state = torch.load(checkpoint, map_location="cpu", weights_only=False)["state_dict"]
    return {k: v for k, v in state.items() if k.startswith("frame_model.")}


def test_every_variant_trains_one_stage_2_epoch_over_the_base_runs_frame_model(sweep):
    cfg, folders, given = sweep
    out = Path(cfg.paths.output_dir)
    shared = [name for name, v in cfg.variants.items() if v.frame == "shared"]
    assert set(shared) == {"tcn_nodes", "attention_tcn", "slp", "gat", "concat_slp_seqnet", "unique_features"}
    assert not (out / "tcn" / "seed0" / "checkpoints").exists()  # seed 0's base run was given: only evaluated
    assert (out / "tcn" / "seed1" / "checkpoints" / "stage0").is_dir()  # seed 1's was trained here, stages 0-1-2
    for seed, base in zip(SEEDS, (given, out / "tcn" / "seed1")):
        stage1 = frame_weights(kept_checkpoint(base, "stage1"))
        for name in [*shared, "complete_graph", "seqnet"]:
            last = torch.load(out / name / f"seed{seed}" / "checkpoints" / "stage2" / "last.ckpt", weights_only=False)
            assert (last["epoch"], last["global_step"]) == (0, 1), name  # one stage-2 epoch (of one batch)
        for name in shared:
            run = out / name / f"seed{seed}"
            assert sorted(p.name for p in (run / "checkpoints").iterdir()) == ["stage2"], name  # stage 2 only
            got = frame_weights(kept_checkpoint(run, "stage2"))
            assert got.keys() == stage1.keys() and all(torch.equal(got[k], stage1[k]) for k in stage1), name
        # The complete graph: its own stage 1 (its input differs), started from the base run's stage 0.
        complete = out / "complete_graph" / f"seed{seed}"
        assert sorted(p.name for p in (complete / "checkpoints").iterdir()) == ["stage1", "stage2"]
        composed = OmegaConf.load(complete / ".hydra" / "config.yaml")
        assert composed.pretrain.checkpoint == str(kept_checkpoint(base, "stage0"))
        hparams = torch.load(kept_checkpoint(complete, "stage2"), weights_only=False)["hyper_parameters"]
        assert hparams["provenance"]["graph"]["topology"] == "complete"
        assert hparams["frame_model"]["encoder"]["conv"]["_target_"].endswith("CompleteGATConv")
        # SeqNet: other networks, its own stages 0-1-2.
        seqnet = out / "seqnet" / f"seed{seed}"
        assert sorted(p.name for p in (seqnet / "checkpoints").iterdir()) == ["stage0", "stage1", "stage2"]
    modes = ("within_video", "cross_video")
    expected = [
        out / name / f"seed{s}" / "eval" / f"test_{mode}" for name in cfg.variants for s in SEEDS for mode in modes
    ]
    assert folders == expected
    assert (out / sweep_module.RUNS_FILE).read_text().split() == [str(f) for f in folders]
    found, meta = results(out / "slp" / "seed1" / "eval" / "test_cross_video")
    assert meta["variant"] == "slp" and meta["seed"] == 1 and meta["negatives"] == "cross_video"
    assert meta["checkpoint"] == str(kept_checkpoint(out / "slp" / "seed1", "stage2"))
    assert {f"airobject_slp[s_l={n}]" for n in ("1", "2", "half")} <= set(found)
    assert {"2d_baseline[s_l=half]", "3d_baseline[s_l=half]", "baseline_mean_descriptor[s_l=half]"} <= set(found)
    _, meta = results(out / "tcn" / "seed0" / "eval" / "test_within_video")
    assert meta["checkpoint"] == str(kept_checkpoint(given, "stage2"))  # the given run's own checkpoint


def table_rows(block: str) -> dict[str, list[str]]:
    """A markdown table's rows: method -> its cells."""
    lines = [line for line in block.splitlines() if line.startswith("| ")][1:]  # the header's line off
    return {cells[0]: cells[1:] for cells in (line[2:-2].split(" | ") for line in lines)}


def test_the_sequence_length_rows_equal_separate_evaluations_at_each_length(sweep, tiny_home, tmp_path, capsys):
    cfg, _, _ = sweep
    run = Path(cfg.paths.output_dir) / "concat_slp_seqnet" / "seed0"
    folders = [run / "eval" / f"test_{mode}" for mode in ("within_video", "cross_video")]
    assert report.main([*map(str, folders), "--spread", "--out", str(tmp_path)]) == 0
    _, *blocks = capsys.readouterr().out.split("PR-AUC by sequence length: ")
    for folder, block, mode in zip(folders, blocks, ("within_video", "cross_video")):
        assert block.startswith(f"synthetic_tiny ({mode})")
        rows = table_rows(block)
        found, _ = results(folder)
        alone = {}  # method -> PR-AUC at each length, each from an evaluation at that length alone
        for length in SEQ_LEN:
            overrides = [
                f"checkpoint={kept_checkpoint(run, 'stage2')}",
                "data=synthetic_tiny",
                f"eval.negatives={mode}",
                f"eval.seq_len={'null' if length is None else length}",
            ]
            eval_cfg = compose_config("evaluate", overrides, run / "separate", tiny_home)
            module, features, graph = load_checkpoint(eval_cfg)
            for name, summary in evaluate(
                eval_cfg, make_datamodule(eval_cfg, features=features, graph=graph), module
            ).items():
                assert found[f"{name}[s_l={length or 'half'}]"] == summary, (mode, length, name)
                alone.setdefault(name, []).append(summary["pr_auc"])
        assert rows == {name: [*(f"{100 * v:.2f}" for v in values), "1"] for name, values in alone.items()}
        # Known answers: the 2D baseline describes single frames, the same at every length; a chunk of one frame
        # is that frame, so the 3D baseline (their mean) equals it at s_l=1.
        assert alone["2d_baseline"] == pytest.approx([alone["2d_baseline"][0]] * len(SEQ_LEN), abs=1e-9)
        assert alone["3d_baseline"][0] == pytest.approx(alone["2d_baseline"][0], abs=1e-9)
        assert alone["3d_baseline"][-1] != pytest.approx(alone["2d_baseline"][-1], abs=1e-6)  # whole halves differ


def spread(values: list[float]) -> str:
    """An independent mean ± sample std, in %, as the report prints it."""
    values = [100 * v for v in values]
    return f"{statistics.mean(values):.2f} ± {statistics.stdev(values):.2f}"


def test_the_report_gives_each_method_its_seed_spread_from_the_results_files(sweep, tmp_path, capsys):
    cfg, folders, _ = sweep
    assert report.main([*map(str, folders), "--spread", "--metrics", "pr_auc", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    main_table, *by_length = out.split("PR-AUC by sequence length: ")
    rows = table_rows(main_table)
    # Per (method, length, negatives, seed): the values of every run that reports it, read straight from the files.
    given: dict[tuple[str, str, str, int], list[float]] = {}
    for folder in folders:
        found, meta = results(folder)
        for name, summary in found.items():
            method, length = name.split("[s_l=")
            given.setdefault((method, length[:-1], meta["negatives"], meta["seed"]), []).append(summary["pr_auc"])
    # A method several variants report has one value per seed (one model): the 2D and 3D baselines (the base run's
    # frame model, in every variant but the complete graph and SeqNet), the floor (the same features, in all).
    # (At whole halves: the temporal GAT is evaluated on chunks of 4 frames only.)
    assert len(given["2d_baseline", "half", "cross_video", 0]) == len(cfg.variants) - 3
    assert len(given["2d_baseline", "4", "cross_video", 0]) == 1
    assert len(given["baseline_mean_descriptor", "half", "cross_video", 1]) == len(cfg.variants) - 1
    assert all(len(set(values)) == 1 for values in given.values())
    expected = {
        (method, length, mode): [given[method, length, mode, seed][0] for seed in SEEDS]
        for method, length, mode, _ in given
    }
    methods = {method for method, _, _ in expected}
    variants = {f"airobject{s}" for s in ("", "_paper_tcn", "_attention_tcn", "_slp", "_concat_slp_seqnet")}
    variants |= {"airobject_unique_features", "airobject_complete_graph", "seqnet", "netvlad"}
    # The main table is at whole halves: the temporal GAT, evaluated on chunks of 4 frames only, is not in it.
    halves = {method for method, length, _ in expected if length == "half"}
    assert variants | {"2d_baseline", "3d_baseline", "baseline_mean_descriptor"} <= halves == set(rows)
    assert methods == halves | {"airobject_gat"}
    for (method, length, mode), values in expected.items():
        if length == "half":  # columns: within-video PR-AUC, runs, cross-video PR-AUC, runs
            column = 0 if mode == "within_video" else 2
            assert rows[method][column : column + 2] == [spread(values), "2"], (method, mode)
    assert len(by_length) == 2
    for block, mode in zip(by_length, ("within_video", "cross_video")):
        assert block.startswith(f"synthetic_tiny ({mode})")
        assert "| Method | s_l=1 | s_l=2 | s_l=4 | all | runs |" in block  # s_l=4: the temporal GAT's own
        table = table_rows(block)
        assert set(table) == methods
        lengths = ("1", "2", "4", "half")
        for method, cells in table.items():
            # A variant is evaluated at its own lengths only (the temporal GAT at 4): "-" elsewhere.
            want = [spread(expected[method, n, mode]) if (method, n, mode) in expected else "-" for n in lengths]
            assert cells == [*want, "2"], (method, mode)
        assert table["airobject_gat"][:2] + table["airobject_gat"][3:] == ["-", "-", "-", "2"]
        # The other node readers are evaluated at every length, from their node cache.
        assert table["airobject_attention_tcn"][2] == "-" and "-" not in table["airobject_unique_features"][:2]
        for frame, mean in (
            ("2d_baseline", "3d_baseline"),
            ("2d_baseline_complete_graph", "3d_baseline_complete_graph"),
        ):
            frame_cells = [c for c in table[frame][:-1] if c != "-"]
            assert frame_cells == [frame_cells[0]] * len(frame_cells) and table[mean][0] == table[frame][0]
    assert (tmp_path / "pr_curves.png").stat().st_size > 0 and (tmp_path / "seq_len.png").stat().st_size > 0


def test_a_rerun_skips_what_is_done_and_redoes_what_is_missing(sweep, monkeypatch):
    cfg, folders, _ = sweep

    def refuse(*args, **kwargs):
        raise AssertionError("the sweep trained or evaluated a finished run again")

    monkeypatch.setattr(sweep_module, "train_and_evaluate", refuse)
    monkeypatch.setattr(sweep_module, "evaluate_negatives", refuse)
    assert sweep_module.run_sweep(cfg) == folders
    # One evaluation lost: only that run's evaluation is done again (one describer pass for both negatives).
    lost = Path(cfg.paths.output_dir) / "slp" / "seed1" / "eval" / "test_cross_video" / "results.json"
    before = lost.read_bytes()
    lost.unlink()
    calls = []

    def count(*args, **kwargs):
        calls.append(args[2].hparams.name)
        return evaluate_negatives(*args, **kwargs)

    monkeypatch.setattr(sweep_module, "evaluate_negatives", count)
    assert sweep_module.run_sweep(cfg) == folders
    assert calls == ["airobject_slp"] and lost.read_bytes() == before


@pytest.mark.parametrize("stages", [["stage1"], ["stage1", "stage2"], ["stage0"], ["stage0", "stage1"]])
def test_an_interrupted_training_run_resumes_its_latest_stage(stages, tmp_path, tiny_home, monkeypatch):
    cfg = sweep_config(tmp_path / "sweep", tiny_home)
    run = tmp_path / "sweep" / "complete_graph" / "seed0"
    for stage in stages:
        (run / "checkpoints" / stage).mkdir(parents=True)
        (run / "checkpoints" / stage / "last.ckpt").write_bytes(b"epoch")
        (run / "checkpoints" / stage / "epoch000-pr_auc0.5000.ckpt").write_bytes(b"best")
    (run / "logs" / stages[-1]).mkdir(parents=True)
    (run / "logs" / stages[-1] / "metrics.csv").write_text("epoch\n0\n")
    trained = []
    monkeypatch.setattr(sweep_module, "train_and_evaluate", trained.append)
    sweep_module.train_run(cfg, ["pretrain=coco_davis", "seed=0"], run)
    key = dict(sweep_module.RESUME_KEYS)[stages[-1]]
    assert OmegaConf.select(trained[0], key) == str(run / "checkpoints" / stages[-1] / "last.ckpt")
    others = [k for s, k in sweep_module.RESUME_KEYS if s != stages[-1]]
    assert all(not OmegaConf.select(trained[0], k) for k in others)
    # Nothing of the interrupted run is removed: its checkpoints and the logs the resumed run appends to.
    assert all((run / "checkpoints" / s / "epoch000-pr_auc0.5000.ckpt").is_file() for s in stages)
    assert (run / "logs" / stages[-1] / "metrics.csv").read_text() == "epoch\n0\n"


def test_an_interrupted_training_run_without_an_epoch_starts_over(tmp_path, tiny_home, monkeypatch):
    cfg = sweep_config(tmp_path / "sweep", tiny_home)
    run = tmp_path / "sweep" / "slp" / "seed0"
    (run / "checkpoints" / "stage2").mkdir(parents=True)
    (run / "checkpoints" / "stage2" / "epoch000.ckpt").touch()
    (run / "logs").mkdir()
    trained = []

    def train(train_cfg):
        assert not (run / "checkpoints").exists() and not (run / "logs").exists()  # the leftovers went first
        trained.append(train_cfg)

    monkeypatch.setattr(sweep_module, "train_and_evaluate", train)
    sweep_module.train_run(cfg, ["model/temporal=slp", "seed=0"], run)
    assert len(trained) == 1 and Path(trained[0].paths.output_dir) == run and trained[0].seed == 0
    assert OmegaConf.load(run / ".hydra" / "config.yaml") == trained[0]
    (run / "results.json").write_text("{}")  # a finished run is not trained again
    sweep_module.train_run(cfg, ["model/temporal=slp", "seed=0"], run)
    assert len(trained) == 1


def test_a_base_run_given_as_a_stage_1_checkpoint_trains_its_stage_2_here(sweep, tmp_path):
    cfg, _, given = sweep
    stage1 = kept_checkpoint(given, "stage1")
    cfg = copy.deepcopy(cfg)
    with open_dict(cfg):
        cfg.seeds = [0]
        cfg.paths.output_dir = str(tmp_path)
        cfg.variants.tcn.runs = [str(stage1)]
    check_ablate_config(cfg)
    run, frame = sweep_module.run_variant(cfg, "tcn", 0, 0, None)
    assert run == tmp_path / "tcn" / "seed0" and frame == sweep_module.FrameCheckpoints(stage1, None)
    assert sorted(p.name for p in (run / "checkpoints").iterdir()) == ["stage2"]
    got = frame_weights(kept_checkpoint(run, "stage2"))
    assert all(torch.equal(got[k], v) for k, v in frame_weights(stage1).items())
    for folder in sweep_module.evaluation_dirs(cfg, run):
        _, meta = results(folder)
        assert meta["checkpoint"] == str(kept_checkpoint(run, "stage2")) and meta["variant"] == "tcn"


def test_the_real_sweeps_variants_compose_on_the_real_recipe(tmp_path, tiny_home):
    cfg = compose_config("ablate", [], tmp_path, tiny_home)
    check_ablate_config(cfg)
    names = set()
    for name, variant in cfg.variants.items():
        train = compose_config("train", [*cfg.recipe, *variant.overrides], tmp_path, tiny_home)
        # Every stage 2 from a cache: frame statistics for the pooled encoders, nodes for the others.
        assert train.stage2.module.cached_features, name
        assert train.features.name == "semantic" and train.data.name == "real_mix"
        names |= {train.model.name, train.model.frame_name, train.model.mean_name}
    temporal = {f"airobject{s}" for s in ("", "_paper_tcn", "_attention_tcn", "_slp", "_gat", "_concat_slp_seqnet")}
    frame = {"2d_baseline", "3d_baseline", "2d_baseline_complete_graph", "3d_baseline_complete_graph", "netvlad"}
    assert names == temporal | frame | {"airobject_unique_features", "airobject_complete_graph", "seqnet", None}
    for name, evaluation in cfg.evaluations.items():
        data = compose_config("evaluate", ["checkpoint=x.ckpt", *evaluation.overrides], tmp_path, tiny_home).data
        assert (data.name, dict(data.get("roles") or {})) == {"val": ("real_mix", {"test": "val"})}.get(
            name, ("davis", {})
        )


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"seeds": [0, 0]}, "must not repeat"),
        ({"variants": {"tcn": {"frame": "shared"}}}, r"share the base run's frame model .*give a frame: base"),
        ({"variants": {"slp": {"frame": "base"}}}, "at most one variant may have frame: base"),
        ({"variants": {"slp": {"frame": "twice"}}}, r"variants.slp.frame must be one of"),
        ({"variants": {"seqnet": {"runs": ["a"]}}}, r"one run per seed \(3"),
        ({"variants": {"seqnet": {"runs": ["/nowhere", None, None]}}}, "/nowhere is not a run folder$"),
        ({"evaluations": {"val": {"negatives": ["other"]}}}, "evaluations.val.negatives"),
        ({"seq_len": [0]}, "seq_len must be"),
    ],
)
def test_sweep_configs_that_cannot_run_are_refused(change, message, tmp_path, tiny_home):
    cfg = compose_config("ablate", [], tmp_path, tiny_home)
    with open_dict(cfg):
        merged = OmegaConf.merge(cfg, change)
    with pytest.raises(ConfigError, match=message):
        check_ablate_config(merged)


def test_given_runs_must_be_finished_runs(tmp_path, tiny_home):
    cfg = compose_config("ablate", [], tmp_path / "sweep", tiny_home)
    runs = {}
    for name, stages in (("empty", ()), ("stage1_run", ("stage1",)), ("stage2_run", ("stage2",))):
        runs[name] = tmp_path / name
        runs[name].mkdir()
        for stage in stages:
            (runs[name] / "checkpoints" / stage).mkdir(parents=True)
            (runs[name] / "checkpoints" / stage / "last.ckpt").touch()
    runs["file"] = tmp_path / "stage1.ckpt"
    runs["file"].touch()

    def check(variant: str, given: object) -> None:
        check_ablate_config(OmegaConf.merge(cfg, {"variants": {variant: {"runs": given}}}))

    check("tcn", [str(runs["stage1_run"]), None, str(runs["file"])])  # a base run: a run folder or its stage 1
    check("seqnet", [None, str(runs["stage2_run"]), str(runs["stage1_run"])])
    with pytest.raises(ConfigError, match=re.escape(f"variants.seqnet.runs: {runs['file']} is not a run folder")):
        check("seqnet", [str(runs["file"]), None, None])  # only the base variant takes a stage-1 checkpoint
    with pytest.raises(ConfigError, match="has no checkpoint in checkpoints/stage1/ or checkpoints/stage2/"):
        check("complete_graph", [str(runs["empty"]), None, None])
    with pytest.raises(ConfigError, match="has no checkpoint in checkpoints/stage1/: not a finished run"):
        check("tcn", [None, None, str(runs["stage2_run"])])  # the other variants start from its stage 1
    with pytest.raises(ConfigError, match="has no checkpoint in checkpoints/stage2/: not a finished run"):
        check("slp", [None, str(runs["stage1_run"]), None])  # a shared variant trains stage 2 only
    check("slp", [None, str(runs["stage2_run"]), None])
    with pytest.raises(ConfigError, match="must list one run per seed"):
        check("tcn", str(runs["stage1_run"]))


def test_a_variant_may_evaluate_at_its_own_sequence_lengths(tmp_path, tiny_home):
    cfg = compose_config("ablate", ["seq_len=[1,4,null]", "++variants.gat.seq_len=[null]"], tmp_path, tiny_home)
    assert sweep_module.seq_len_override(cfg, "gat") == "eval.seq_len=[null]"
    assert sweep_module.seq_len_override(cfg, "slp") == "eval.seq_len=[1,4,null]"
    check_ablate_config(cfg)
    with open_dict(cfg):
        cfg.variants.gat.seq_len = [0]
    with pytest.raises(ConfigError, match=r"variants\.gat\.seq_len must be null"):
        check_ablate_config(cfg)


def test_an_evaluation_of_another_split_scores_that_split_under_its_role(sweep, tmp_path):
    cfg, _, _ = sweep
    cfg = copy.deepcopy(cfg)
    with open_dict(cfg):
        cfg.evaluations = {
            "val": {
                "overrides": ["data=synthetic_tiny", "split=val", "eval.seq_len=[null]"],
                "negatives": ["cross_video"],
            }
        }
        cfg.seq_len = None
    run = Path(cfg.paths.output_dir) / "slp" / "seed0"
    checkpoint = kept_checkpoint(run, "stage2")
    sweep_module.evaluate_run(cfg, checkpoint, tmp_path, "slp", 0)
    found, meta = results(tmp_path / "eval" / "val_cross_video")
    assert meta["split"] == "val" and meta["variant"] == "slp"
    eval_cfg = compose_config(
        "evaluate",
        [f"checkpoint={checkpoint}", "data=synthetic_tiny", "split=val", "eval.seq_len=[null]"],
        tmp_path / "alone",
        Path(cfg.paths.root_dir),
    )
    module, features, graph = load_checkpoint(eval_cfg)
    alone = evaluate_negatives(
        eval_cfg, make_datamodule(eval_cfg, features=features, graph=graph), module, ["cross_video"], "val"
    )["cross_video"]
    assert found == alone and found != results(run / "eval" / "test_cross_video")[0]


def test_a_sweep_of_variants_with_their_own_frame_model_needs_no_base_run(tmp_path, tiny_home):
    """The graph ablation and SeqNet train their own frame model: a sweep of them alone (more seeds of the costly
    variants) runs no base run, and its runs are those the full sweep would make."""
    cfg = sweep_config(tmp_path / "sweep", tiny_home)
    with open_dict(cfg):
        cfg.seeds = [3]
        cfg.variants = {name: cfg.variants[name] for name in ("complete_graph", "seqnet")}
    check_ablate_config(cfg)
    folders = ablate.main(cfg)
    assert sorted((tmp_path / "sweep").iterdir()) == [
        tmp_path / "sweep" / n for n in ("complete_graph", "runs.txt", "seqnet")
    ]
    assert len(folders) == 4 and all((f / "results.json").is_file() for f in folders)
    assert {results(f)[1]["variant"] for f in folders} == {"complete_graph", "seqnet"}
    assert (tmp_path / "sweep" / "complete_graph" / "seed3" / "checkpoints" / "stage1").is_dir()  # its own stage 1


def test_runs_txt_keeps_the_seeds_of_earlier_processes_of_the_sweep(tmp_path):
    """A sweep run one seed per process (``seeds=[k]``, same ``hydra.run.dir``) lists every seed's evaluations in
    ``runs.txt``, variant by variant, seed by seed; a listed folder whose results are gone is left out."""

    def folders(seed, variants=("tcn", "slp")):
        made = []
        for variant in variants:
            for mode in ("within_video", "cross_video"):
                folder = tmp_path / variant / f"seed{seed}" / "eval" / f"val_{mode}"
                folder.mkdir(parents=True, exist_ok=True)
                (folder / "results.json").write_text("{}")
                made.append(folder)
        return made

    listing = tmp_path / sweep_module.RUNS_FILE
    zero, one, two = folders(0), folders(1), folders(2, variants=("tcn",))
    listing.write_text("".join(f"{f}\n" for f in [*zero, *two]))
    (two[0] / "results.json").unlink()
    merged = sweep_module.merge_listing(listing, one, ["tcn", "slp"])
    assert merged == [*zero[:2], *one[:2], two[1], *zero[2:], *one[2:]]
    assert sweep_module.merge_listing(tmp_path / "none.txt", one, ["tcn", "slp"]) == one


def test_release_memory_returns_the_freed_heap_to_the_system():
    """What a finished run leaves: small blocks freed with a few still alive keep the heap's pages resident until
    the allocator is asked to return them (the 20 GB a sweep carried into its next seed)."""
    if resident_bytes() is None or ctypes.util.find_library("c") is None:
        pytest.skip("needs /proc/self/statm and glibc")
    blocks = [torch.ones(1000 + (i % 7) * 100) for i in range(100_000)]  # about 0.5 GB of small heap blocks
    alive = blocks[::1000]
    del blocks
    gc.collect()
    before, after = release_memory()
    assert len(alive) == 100 and before - after > 0.25e9

"""The ablation sweep of ``python -m airobject_pyg.ablate`` (``conf/ablate.yaml``): the paper's Tables 2-5 on a
training recipe, seed by seed.

For each seed the base variant (the recipe itself) is trained, or taken from a finished run; every ``shared``
variant trains stage 2 only, over the base run's kept stage-1 checkpoint (`kept_checkpoint`: the same frozen frame
model for all of them); a ``stage0`` variant (another graph) trains its own stage 1 from the base run's stage-0
weights (``pretrain.checkpoint``); an ``own`` variant (other networks) trains everything. Each run is an ordinary
``train`` run in ``<sweep>/<variant>/seed<k>/`` (its composed config in ``.hydra/``), evaluated as ``evaluate``
would (`evaluate_negatives`: one describer pass per sequence length for all negatives) into
``<sweep>/<variant>/seed<k>/eval/<evaluation>_<negatives>/results.json``, whose ``_meta`` names the variant, the
seed and the checkpoint. A run whose evaluations are all written is skipped, a training run that has written its
``results.json`` is not trained again, and an interrupted one resumes from its latest stage's ``last.ckpt``
(`resume_overrides`; it starts over when it left none): the same command resumes a sweep.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import gc
import logging
import os
import shutil
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from hydra import compose, initialize_config_dir
from hydra.core.global_hydra import GlobalHydra
from omegaconf import DictConfig, OmegaConf

from ..checks import check_ablate_config, check_evaluate_config
from ..config import CONFIG_DIR, resolved
from ..io import atomic_write
from .checkpoints import kept_checkpoint, load_describer
from .data import make_datamodule
from .evaluation import evaluate_negatives, write_evaluation
from .run import train_and_evaluate

log = logging.getLogger(__name__)

RESUME_KEYS = (("stage2", "stage2.resume"), ("stage1", "stage1.resume"), ("stage0", "pretrain.resume"))
"""Each stage's checkpoint folder and the train override that resumes it, latest stage first."""

RUNS_FILE = "runs.txt"
"""The sweep's list of evaluation folders, in variant then seed order (``report $(cat <sweep>/runs.txt)``)."""


@dataclass(frozen=True)
class FrameCheckpoints:
    """The base run's frame model of one seed: its kept stage-1 checkpoint and, when it has one, stage 0's."""

    stage1: Path
    stage0: Path | None


def compose_app(name: str, overrides: list[str]) -> DictConfig:
    """``conf/<name>.yaml`` composed with ``overrides``, inside a running Hydra app or outside one."""
    if GlobalHydra.instance().is_initialized():
        return compose(config_name=name, overrides=overrides)
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        return compose(config_name=name, overrides=overrides)


def quoted(value: object) -> str:
    """A value as a Hydra override's right-hand side: a quoted string (paths may hold ``=`` or ``,``)."""
    text = str(value).replace("\\", "\\\\").replace("'", "\\'")
    return f"'{text}'"


def shared_overrides(cfg: DictConfig) -> list[str]:
    """The sweep's paths (all but its own output folder) for every config it composes."""
    paths = resolved(cfg.paths)
    return [f"paths.{key}={quoted(value)}" for key, value in paths.items() if key != "output_dir"]


def seq_len_override(cfg: DictConfig, variant: str | None = None) -> str:
    """The evaluations' sequence lengths as an override: a variant's own ``seq_len`` where it has one, else the
    sweep's."""
    own = cfg.variants[variant] if variant is not None else {}
    lengths = resolved(own.seq_len if "seq_len" in own else cfg.seq_len)
    lengths = lengths if isinstance(lengths, list) else [lengths]
    return "eval.seq_len=[" + ",".join("null" if v is None else str(v) for v in lengths) + "]"


def evaluated_stage(run: Path) -> str:
    """The stage of a finished run that is evaluated: its stage 2 where it has one, else its stage 1."""
    return "stage2" if (run / "checkpoints" / "stage2").is_dir() else "stage1"


def frame_checkpoints(source: Path) -> FrameCheckpoints:
    """The frame model of a base run (a run folder), or a stage-1 checkpoint file alone."""
    if source.is_file():
        return FrameCheckpoints(source, None)
    stage0 = kept_checkpoint(source, "stage0") if (source / "checkpoints" / "stage0").is_dir() else None
    return FrameCheckpoints(kept_checkpoint(source, "stage1"), stage0)


def evaluation_dirs(cfg: DictConfig, run: Path) -> list[Path]:
    """Where a run's evaluations go: ``<run>/eval/<evaluation>_<negatives>``, in config order."""
    return [run / "eval" / f"{name}_{mode}" for name, e in cfg.evaluations.items() for mode in e.negatives]


def resume_overrides(run: Path) -> list[str]:
    """The override that resumes an interrupted training run in ``run``: its latest stage's ``last.ckpt`` (written
    atomically after every epoch) as that stage's resume key; none when no stage finished an epoch."""
    for stage, key in RESUME_KEYS:
        last = run / "checkpoints" / stage / "last.ckpt"
        if last.is_file():
            return [f"{key}={quoted(last)}"]
    return []


def train_run(cfg: DictConfig, overrides: list[str], run: Path) -> None:
    """One ``train`` run of ``overrides`` in ``run`` (nothing when it wrote its ``results.json`` already; an
    interrupted one resumes, `resume_overrides`, or starts over when it finished no epoch)."""
    if (run / "results.json").is_file():
        log.info("%s: trained already", run)
        return
    resume = resume_overrides(run)
    if resume:
        log.warning("%s: an interrupted run; it resumes (%s)", run, resume[0])
    for leftover in ("checkpoints", "logs"):
        if not resume and (run / leftover).exists():
            log.warning("%s: an interrupted run left %s/, no epoch: removed, the run starts over", run, leftover)
            shutil.rmtree(run / leftover)
    overrides = [*overrides, *resume, *shared_overrides(cfg), f"paths.output_dir={quoted(run)}"]
    train_cfg = compose_app("train", overrides)
    run.mkdir(parents=True, exist_ok=True)
    (run / ".hydra").mkdir(exist_ok=True)
    OmegaConf.save(train_cfg, run / ".hydra" / "config.yaml")
    OmegaConf.save(OmegaConf.create(overrides), run / ".hydra" / "overrides.yaml")
    train_and_evaluate(train_cfg)
    # Before the evaluations build their own graphs: a complete-graph run's training graphs, freed but kept by the
    # allocator, and the evaluation's on top of them got the process killed at 24 GB.
    log_release(release_memory(), f"{run}: trained")


def evaluate_run(cfg: DictConfig, checkpoint: Path, run: Path, variant: str, seed: int) -> None:
    """Every evaluation of ``cfg.evaluations`` of one checkpoint, each at every sequence length and with each of its
    negatives, into `evaluation_dirs` (those already written are skipped)."""
    for name, evaluation in cfg.evaluations.items():
        folders = {mode: run / "eval" / f"{name}_{mode}" for mode in evaluation.negatives}
        if all((folder / "results.json").is_file() for folder in folders.values()):
            continue
        overrides = [
            f"checkpoint={quoted(checkpoint)}",
            *evaluation.overrides,
            seq_len_override(cfg, variant),
            f"seed={seed}",
            *shared_overrides(cfg),
            f"paths.output_dir={quoted(run / 'eval')}",
        ]
        eval_cfg = compose_app("evaluate", overrides)
        check_evaluate_config(eval_cfg)
        loaded = load_describer(
            eval_cfg.checkpoint,
            device=eval_cfg.device,
            bf16=eval_cfg.bf16,
            features=eval_cfg.get("features"),
            graph=eval_cfg.get("graph"),
        )
        datamodule = make_datamodule(eval_cfg, features=loaded.features, graph=loaded.graph)
        modes, split = list(evaluation.negatives), eval_cfg.split
        results = evaluate_negatives(eval_cfg, datamodule, loaded.module, modes, split, loaded.describer)
        meta = {"evaluation": name, "variant": variant, "seed": seed, "checkpoint": str(checkpoint)}
        for mode, found in results.items():
            write_evaluation(eval_cfg, found, folders[mode], mode, split, meta=meta, plot=False)  # report plots them


def resident_bytes() -> int | None:
    """This process's resident memory (Linux ``/proc/self/statm``), or None where it cannot be read."""
    try:
        with open("/proc/self/statm") as handle:
            return int(handle.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")
    except (OSError, ValueError, IndexError):
        return None


def release_memory() -> tuple[int | None, int | None]:
    """Frees what the finished run left: Python's garbage, then the C heap's free pages back to the system.

    A run's tensors are freed when it ends, but glibc's allocator keeps the freed pages of its heaps: a sweep that
    went on to the next seed still held a complete-graph run's 20 GB, and the next run's peak came on top of it.
    ``malloc_trim(0)`` returns every free page of every heap (glibc only; elsewhere nothing more is done).

    Returns:
        The resident bytes before and after (`resident_bytes`).
    """
    before = resident_bytes()
    gc.collect()
    libc = ctypes.util.find_library("c")
    if libc is not None:
        trim = getattr(ctypes.CDLL(libc), "malloc_trim", None)
        if trim is not None:
            trim(0)
    return before, resident_bytes()


def run_variant(
    cfg: DictConfig, name: str, seed: int, index: int, frame: FrameCheckpoints | None
) -> tuple[Path, FrameCheckpoints | None]:
    """Train (unless its runs are given or it is done) and evaluate one variant for one seed.

    Returns:
        The run folder, and the frame model for the other variants (the base variant's; ``frame`` otherwise).
    """
    variant = cfg.variants[name]
    given = Path(variant.runs[index]) if variant.get("runs") and variant.runs[index] is not None else None
    run = Path(cfg.paths.output_dir) / name / f"seed{seed}"
    overrides = [*cfg.recipe, *variant.overrides, f"seed={seed}"]
    if variant.frame == "base":
        if given is None:
            train_run(cfg, overrides, run)
            frame = frame_checkpoints(run)
        else:
            frame = frame_checkpoints(given)
            if given.is_file() or evaluated_stage(given) == "stage1":
                log.info("%s seed %d: stage 2 from %s", name, seed, frame.stage1)
                train_run(cfg, [*overrides, f"stage1.checkpoint={quoted(frame.stage1)}"], run)
                given = None
    elif given is None and variant.frame == "shared":
        train_run(cfg, [*overrides, f"stage1.checkpoint={quoted(frame.stage1)}"], run)
    elif given is None and variant.frame == "stage0":
        if frame is None or frame.stage0 is None:
            log.warning("%s seed %d: no base run with a stage 0; this variant trains its own", name, seed)
            train_run(cfg, overrides, run)
        else:
            train_run(cfg, [*overrides, f"pretrain.checkpoint={quoted(frame.stage0)}"], run)
    elif given is None:
        train_run(cfg, overrides, run)
    source = given if given is not None else run
    checkpoint = kept_checkpoint(source, evaluated_stage(source))
    log.info("%s seed %d: evaluating %s", name, seed, checkpoint)
    evaluate_run(cfg, checkpoint, run, name, seed)
    log_release(release_memory(), f"{name} seed {seed} done")
    return run, frame


def log_release(released: tuple[int | None, int | None], what: str) -> None:
    """Log `release_memory`'s resident bytes, before and after."""
    before, after = released
    if before is not None and after is not None:
        log.info("%s: resident memory %.1f GB, %.1f GB once released", what, before / 1e9, after / 1e9)


def run_sweep(cfg: DictConfig) -> list[Path]:
    """The whole sweep, seed by seed, the base variant first (a sweep of variants that train their own frame
    model, ``stage0`` and ``own``, may leave it out); writes ``<sweep>/runs.txt``.

    Returns:
        Every evaluation folder (each with its ``results.json``), in variant order, seed by seed within a variant.
    """
    check_ablate_config(cfg)
    if cfg.get("print_config"):
        log.info("config:\n%s", OmegaConf.to_yaml(cfg, resolve=False))
    base = next((name for name, v in cfg.variants.items() if v.frame == "base"), None)
    order = [name for name in cfg.variants if name == base] + [name for name in cfg.variants if name != base]
    runs: dict[str, list[Path]] = {name: [] for name in cfg.variants}
    for index, seed in enumerate(cfg.seeds):
        frame = None
        for name in order:
            run, found = run_variant(cfg, name, seed, index, frame)
            frame = found if name == base else frame
            runs[name].append(run)
    folders = [folder for name in cfg.variants for run in runs[name] for folder in evaluation_dirs(cfg, run)]
    listing = Path(cfg.paths.output_dir) / RUNS_FILE
    listed = merge_listing(listing, folders, list(cfg.variants))
    atomic_write(listing, lambda handle: handle.write("".join(f"{f}\n" for f in listed).encode("utf-8")))
    log.info(
        "the tables: python -m airobject_pyg.report $(cat %s) --spread --metrics pr_auc --out %s",
        listing,
        listing.parent,
    )
    return folders


def merge_listing(listing: Path, folders: Sequence[Path], variants: Sequence[str]) -> list[Path]:
    """This process's evaluation folders with those an earlier process of the same sweep listed (a sweep run one
    seed per process, as a 24 GB machine needs), so ``runs.txt`` names every seed's: variant by variant (in
    ``variants`` order, then others by name), seed by seed. A listed folder whose ``results.json`` is gone is left
    out, with a warning."""
    earlier: list[Path] = []
    if listing.is_file():
        for line in listing.read_text(encoding="utf-8").splitlines():
            folder = Path(line.strip())
            if not line.strip() or folder in folders:
                continue
            if (folder / "results.json").is_file():
                earlier.append(folder)
            else:
                log.warning("%s listed %s, which holds no results.json any more: left out", listing, folder)
    rank = {name: i for i, name in enumerate(variants)}

    def key(folder: Path) -> tuple:
        variant, seed = folder.parent.parent.parent.name, folder.parent.parent.name
        number = int(seed[4:]) if seed.startswith("seed") and seed[4:].isdigit() else -1
        return rank.get(variant, len(rank)), variant, number

    return sorted(dict.fromkeys([*earlier, *folders]), key=key)

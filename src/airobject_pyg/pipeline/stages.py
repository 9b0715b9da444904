"""Fitting the training stages (docs/METHOD.md 2 and 5): stage 0 (self-supervised pre-training of the frame model),
stage 1 (the frame model on single frames), stage 2 (a temporal encoder over the frozen frame model); each stage's
module is ``instantiate(cfg.stage<n>.module)``, fitted by `fit_stage`, which keeps the best epoch by validation
PR-AUC (or the start, `fit_stage`'s ``start_as_candidate``)."""

from __future__ import annotations

import logging
import time
from pathlib import Path

import lightning as L
from hydra.utils import instantiate
from omegaconf import DictConfig, OmegaConf

from ..checks import read_checkpoint
from ..config import resolved
from ..lightning.datamodule import VideoObjectDataModule
from ..lightning.modules import FrameModule, SequenceModule
from .data import make_datamodule
from .trainer import MONITOR, make_trainer

log = logging.getLogger(__name__)


def best_module(trainer: L.Trainer, cls: type[L.LightningModule], module: L.LightningModule) -> L.LightningModule:
    """The best checkpoint of a fit by its monitored validation PR-AUC (the fitted module when none was kept)."""
    cb = trainer.checkpoint_callback
    path = getattr(cb, "best_model_path", "") if cb is not None else ""
    if path and Path(path).exists():
        log.info("best checkpoint: %s (%s %s)", path, cb.monitor, getattr(cb, "best_model_score", None))
        return cls.load_from_checkpoint(path, map_location="cpu")
    return module


def fit_stage(
    cfg: DictConfig,
    stage: str,
    module: L.LightningModule,
    datamodule: VideoObjectDataModule,
    max_epochs: int,
    run_dir: Path,
    resume: str | None = None,
    start_as_candidate: bool = False,
    monitor: str = MONITOR,
) -> L.LightningModule:
    """Fit one stage (``stage0``, ``stage1``, ``stage2``): its Trainer, checkpoints under
    ``<run_dir>/checkpoints/<stage>/``, logs under ``logs/<stage>/``; returns the best epoch's module.

    ``start_as_candidate`` (``stage1.start_as_candidate`` for stages 0 and 1, ``stage2.start_as_candidate``): the
    module as it starts is validated first and kept, written to ``checkpoints/<stage>/start-pr_auc<score>.ckpt``,
    when no epoch beats its validation PR-AUC (a frame model that starts at its floor never ends below the floor on
    the validation split, nor stage 1 below stage 0, nor a TCN started from the 2D head below that 3D baseline).
    ``monitor``: the logged validation score that chooses the epoch and the start (`frame_monitor`).
    """
    trainer = make_trainer(cfg, stage, max_epochs, datamodule.has_split("val"), run_dir, monitor)
    if start_as_candidate:
        start_score = float(trainer.validate(module, datamodule=datamodule, verbose=False)[0][monitor])
        start_state = {k: v.clone() for k, v in module.state_dict().items()}
    begin = time.perf_counter()
    trainer.fit(module, datamodule=datamodule, ckpt_path=resume)
    log.info("%s trained in %.0f s", stage, time.perf_counter() - begin)
    best = getattr(trainer.checkpoint_callback, "best_model_score", None)
    if start_as_candidate and (best is None or float(best) <= start_score):
        log.info("%s: no epoch beat the start's %s %.4f (best %s): start kept", stage, monitor, start_score, best)
        module.load_state_dict(start_state, strict=True)
        trainer.save_checkpoint(run_dir / "checkpoints" / stage / f"start-pr_auc{start_score:.4f}.ckpt")
        return module
    return best_module(trainer, type(module), module)


def frame_monitor(cfg: DictConfig, module: FrameModule) -> str:
    """The validation score that chooses a frame-model stage's epoch (``stage1.monitor``, checked by
    `check_train_config`): the frame descriptor's (``frame``) or its per-sequence mean's (``mean``, logged as
    ``val/<mean_name>/pr_auc``)."""
    if cfg.stage1.get("monitor", "frame") == "frame":
        return MONITOR
    return f"val/{module.describer.mean_name}/pr_auc"


def frame_start_is_candidate(cfg: DictConfig, module: FrameModule, trained_start: bool, stage: str) -> bool:
    """Whether a frame-model stage keeps its start as a candidate (``stage1.start_as_candidate``): only a start that
    is a method (trained weights, or a model that starts at its floor), never a random one."""
    if not cfg.stage1.get("start_as_candidate"):
        return False
    if trained_start or getattr(module.frame_model, "starts_at_floor", False):
        return True
    log.warning("%s: stage1.start_as_candidate has no effect on a randomly initialised frame model", stage)
    return False


def fit_stage0(cfg: DictConfig, run_dir: Path) -> FrameModule | None:
    """Self-supervised pre-training of the frame model (``cfg.pretrain``; None when it is not configured, or when
    stage 1 comes from a checkpoint).

    The frame model trains as in stage 1 (``stage1.module`` merged with ``pretrain.module``), on the pre-training
    data's frames (random views of real images: positives are the views of one region, negatives the other regions
    of the batch); its validation split is the main data's, so the epoch kept is chosen on the task's own
    validation videos. With ``pretrain.checkpoint`` the stage is not trained: that checkpoint's frame model is the
    start of stage 1 (stage 1 loads its weights strictly, so its networks must be the config's).
    """
    pre = cfg.get("pretrain")
    if not pre:
        return None
    for key in ("stage1.checkpoint", "stage1.resume"):
        if OmegaConf.select(cfg, key):
            log.info("stage 0 skipped: stage 1 comes from %s=%s", key, OmegaConf.select(cfg, key))
            return None
    if pre.get("checkpoint"):
        log.info("stage 0 from %s", pre.checkpoint)
        return FrameModule.load_from_checkpoint(pre.checkpoint, map_location="cpu")
    if not pre.get("data"):
        raise ValueError(
            f"pretrain has settings ({sorted(pre)}) but no data: choose one with pretrain=coco_davis or "
            "pretrain=folder pretrain.root=<images>, or pretrain=none"
        )
    module = instantiate(OmegaConf.merge(cfg.stage1.module, pre.get("module") or {}))
    splits = {**resolved(pre.data.splits), "val": resolved(cfg.data.splits.get("val"))}
    data = OmegaConf.create({"name": pre.data.name, "splits": splits})
    overrides = {**(resolved(pre.get("datamodule")) or {}), "cache_names": {"val": cfg.data.name}}
    datamodule = make_datamodule(cfg, data=data, overrides=overrides).sampling("frames")
    keep_start = frame_start_is_candidate(cfg, module, False, "stage0") and datamodule.has_split("val")
    monitor = frame_monitor(cfg, module)
    return fit_stage(cfg, "stage0", module, datamodule, pre.max_epochs, run_dir, pre.get("resume"), keep_start, monitor)


def fit_stage1(
    cfg: DictConfig, datamodule: VideoObjectDataModule, run_dir: Path, start_from: FrameModule | None = None
) -> FrameModule:
    """Stage 1 (or its checkpoint, when ``stage1.checkpoint`` is given), from ``start_from``'s weights if given."""
    if cfg.stage1.checkpoint:
        log.info("stage 1 from %s", cfg.stage1.checkpoint)
        return FrameModule.load_from_checkpoint(cfg.stage1.checkpoint, map_location="cpu")
    module = instantiate(cfg.stage1.module)
    if start_from is not None:
        module.frame_model.load_state_dict(start_from.frame_model.state_dict(), strict=True)
    if cfg.stage1.max_epochs == 0 and start_from is not None:
        return module
    frames = datamodule.sampling("frames")
    keep_start = frame_start_is_candidate(cfg, module, start_from is not None, "stage1") and frames.has_split("val")
    epochs, monitor = cfg.stage1.max_epochs, frame_monitor(cfg, module)
    return fit_stage(cfg, "stage1", module, frames, epochs, run_dir, cfg.stage1.resume, keep_start, monitor)


def fit_stage2(
    cfg: DictConfig, datamodule: VideoObjectDataModule, stage1: FrameModule | None, run_dir: Path
) -> SequenceModule:
    """Stage 2 over the frozen stage-1 model (a temporal encoder without parameters is only checkpointed).

    ``stage1`` is None when stage 2 resumes (``stage2.resume``): the checkpoint holds the frame model.
    """
    if stage1 is None and not cfg.stage2.resume:
        raise ValueError("fit_stage2 needs the stage-1 model unless it resumes from stage2.resume")
    resumed = read_checkpoint(cfg.stage2.resume, "stage2.resume") if stage1 is None else None
    # The frame model the stage-1 module was built with (a stage1.checkpoint may come from another config).
    frame_model = stage1.hparams.frame_model if resumed is None else resumed["hyper_parameters"]["frame_model"]
    module = instantiate(cfg.stage2.module, frame_model=frame_model)
    if resumed is not None:  # the weights now, so that everything before Trainer.fit's restore sees them
        module.load_state_dict(resumed["state_dict"], strict=True)
    else:
        module.load_frame_model(stage1.frame_model.state_dict())
    from_head = stage1 is not None and cfg.stage2.get("init_from_frame_head") and module.init_temporal_from_frame_head()
    if from_head:
        log.info("stage 2: the temporal encoder starts from the trained 2D head (a 3D baseline)")
    sequences = datamodule.sampling("sequences")
    if module.trainable:
        # Only a start taken from the 2D head is a candidate: a randomly initialised encoder is not a method.
        keep_start = bool(from_head and cfg.stage2.get("start_as_candidate") and sequences.has_split("val"))
        if cfg.stage2.get("start_as_candidate") and not keep_start:
            log.warning("stage2.start_as_candidate has no effect: it needs a start from the 2D head and a val split")
        epochs, resume = cfg.stage2.max_epochs, cfg.stage2.resume
        return fit_stage(cfg, "stage2", module, sequences, epochs, run_dir, resume, start_as_candidate=keep_start)
    has_val = sequences.has_split("val")
    trainer = make_trainer(cfg, "stage2", 0, has_val, run_dir)
    if has_val:
        trainer.validate(module, datamodule=sequences)
    else:
        trainer.strategy.connect(module)
    path = run_dir / "checkpoints" / "stage2" / "last.ckpt"
    path.parent.mkdir(parents=True, exist_ok=True)
    trainer.save_checkpoint(path)
    return module

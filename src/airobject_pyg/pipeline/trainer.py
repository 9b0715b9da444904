"""A run's start (seed, config in the log) and the Lightning Trainer of one training stage."""

from __future__ import annotations

import logging
from pathlib import Path

import lightning as L
from hydra.utils import get_class, instantiate
from lightning.pytorch.callbacks import ModelCheckpoint
from omegaconf import DictConfig, OmegaConf

log = logging.getLogger(__name__)


def seed_and_log(cfg: DictConfig) -> None:
    """Seed everything with ``cfg.seed`` (dataloader workers too) and log the config when ``print_config``."""
    L.seed_everything(cfg.seed, workers=True)
    if cfg.get("print_config"):
        log.info("config:\n%s", OmegaConf.to_yaml(cfg, resolve=False))


MONITOR = "val/pr_auc"
"""What a stage's checkpoints monitor by default: the validation PR-AUC of the stage's main method."""


def make_trainer(
    cfg: DictConfig, stage: str, max_epochs: int, has_val: bool, run_dir: Path, monitor: str = MONITOR
) -> L.Trainer:
    """The Trainer of one stage (``stage0``, ``stage1``, ``stage2``): ``cfg.trainer`` with ``cfg.callbacks`` and
    ``cfg.logger`` instantiated.

    Each stage keeps its checkpoints in ``<run_dir>/checkpoints/<stage>/`` (every `ModelCheckpoint` callback's
    ``dirpath``) and logs under the logger's version ``<stage>``. A checkpoint callback that monitors `MONITOR`
    monitors ``monitor`` instead (the score in its file name too). Without a validation split (``has_val`` false),
    validation is off and the checkpoints monitor nothing (``epoch<NNN>.ckpt``). ``cfg.<stage>.trainer`` (e.g.
    ``stage1.trainer.limit_train_batches=0.25``) overrides ``cfg.trainer`` for that stage alone.
    """
    callbacks = []
    for cb in (cfg.get("callbacks") or {}).values():
        if cb is None:
            continue
        extra = {}
        if issubclass(get_class(cb._target_), ModelCheckpoint):  # each stage's checkpoints in their own folder
            extra = {"dirpath": str(run_dir / "checkpoints" / stage)}
            if has_val and cb.get("monitor") == MONITOR and monitor != MONITOR:
                extra |= {"monitor": monitor, "filename": cb.filename.replace(MONITOR, monitor)}
            if not has_val and cb.get("monitor"):
                extra |= {"monitor": None, "filename": "epoch{epoch:03d}"}
        callbacks.append(instantiate(cb, **extra))
    logger = instantiate(cfg.logger, version=stage) if cfg.get("logger") else False
    own = OmegaConf.select(cfg, f"{stage}.trainer", default=None)
    extra = {} if own is None else OmegaConf.to_container(own, resolve=True)
    if not has_val:
        extra["limit_val_batches"] = 0
    return instantiate(cfg.trainer, max_epochs=max_epochs, callbacks=callbacks, logger=logger, **extra)

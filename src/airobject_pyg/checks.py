"""Everything the entry points can check before they train or evaluate: a mistake costs seconds, not a stage.

`check_train_config` and `check_evaluate_config` run first in ``train`` and ``evaluate``; `read_checkpoint` is the
one way the package opens a checkpoint file, so a truncated, empty or foreign file is named with the reason
instead of surfacing as torch's "PytorchStreamReader ... miniz" or "invalid load key".
"""

from __future__ import annotations

import pickle
import zipfile
from pathlib import Path
from typing import Any

import torch
from omegaconf import DictConfig, OmegaConf

from .eval.protocol import NEGATIVES

FRAME, SEQUENCE = "stage 1 (frame model)", "stage 2 (temporal encoder)"


class ConfigError(ValueError):
    """A config value that cannot work; the message names the key, the value and what is allowed."""


class CheckpointError(ValueError):
    """A checkpoint file that cannot be used; the message names the file and why."""


def read_checkpoint(path: str | Path, what: str = "checkpoint") -> dict[str, Any]:
    """Load an airobject_pyg Lightning checkpoint on the CPU, or raise `CheckpointError` saying what is wrong.

    Args:
        path: The file.
        what: How the message calls it (e.g. ``"stage2.resume"``).

    Returns:
        The checkpoint dict (``state_dict``, ``hyper_parameters`` with ``frame_model``, ...).

    Raises:
        CheckpointError: The file is missing, empty, truncated or damaged, not a PyTorch file, not a Lightning
            checkpoint, or not one of this package.
    """
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"{what} {path} does not exist")
    size = path.stat().st_size
    if size == 0:
        raise CheckpointError(f"{what} {path} is empty (0 bytes): an interrupted copy or write?")
    try:
        checkpoint = torch.load(path, map_location="cpu", weights_only=False)
    except (RuntimeError, EOFError, pickle.UnpicklingError, zipfile.BadZipFile, ValueError, OSError) as error:
        with path.open("rb") as handle:
            zipped = handle.read(4) == b"PK\x03\x04"
        reason = (
            "a damaged or truncated PyTorch checkpoint (its zip archive does not read to the end)"
            if zipped
            else "not a PyTorch checkpoint"
        )
        raise CheckpointError(f"{what} {path} ({size} bytes) is {reason}: {type(error).__name__}: {error}") from None
    if not isinstance(checkpoint, dict) or "state_dict" not in checkpoint:
        raise CheckpointError(f"{what} {path} is not a Lightning checkpoint (no state_dict in it)")
    if "frame_model" not in (checkpoint.get("hyper_parameters") or {}):
        raise CheckpointError(
            f"{what} {path} is not an airobject_pyg checkpoint (no frame_model in its hyperparameters)"
        )
    return checkpoint


def checkpoint_stage(checkpoint: dict[str, Any]) -> str:
    """`FRAME` or `SEQUENCE`: whether a checkpoint holds a temporal encoder."""
    return SEQUENCE if "temporal" in checkpoint["hyper_parameters"] else FRAME


def _plain(node: Any) -> Any:
    return OmegaConf.to_container(node, resolve=True) if OmegaConf.is_config(node) else node


def _check_checkpoint(cfg: DictConfig, key: str, stage: str, same_model: bool) -> None:
    """``key``'s checkpoint (if set) reads, is of ``stage``, was trained on features of ``cfg.features.dim`` and,
    with ``same_model`` (resuming: the config builds the module the checkpoint is loaded into), has its networks."""
    path = OmegaConf.select(cfg, key)
    if not path:
        return
    checkpoint = read_checkpoint(path, key)
    found = checkpoint_stage(checkpoint)
    if found != stage:
        raise CheckpointError(f"{key}={path} is a {found} checkpoint, but {key} takes a {stage} checkpoint")
    hparams = checkpoint["hyper_parameters"]
    trained = ((hparams.get("provenance") or {}).get("features") or {}).get("dim")
    wanted = OmegaConf.select(cfg, "features.dim")
    if trained is not None and wanted is not None and int(trained) != int(wanted):
        raise CheckpointError(
            f"{key}={path} was trained on {trained}-D descriptors, but features={cfg.features.get('name')} gives "
            f"{wanted}-D: use the checkpoint's features"
        )
    if same_model:
        networks = [("frame_model", "model.frame_model")]
        networks += [("temporal", "model.temporal")] if stage == SEQUENCE else []
        for name, config_key in networks:
            if hparams.get(name) != _plain(OmegaConf.select(cfg, config_key)):
                raise CheckpointError(
                    f"{key}={path} holds another {name} than {config_key} builds now; resume with the run's own "
                    "config (its .hydra/config.yaml)"
                )


def _epochs(cfg: DictConfig, key: str, minimum: int) -> None:
    value = OmegaConf.select(cfg, key)
    if not isinstance(value, int) or isinstance(value, bool) or value < minimum:
        hint = " (-1, Lightning's 'train forever', is not offered: give a number)" if value == -1 else ""
        raise ConfigError(f"{key} must be an integer >= {minimum}, got {value!r}{hint}")


def _negatives(cfg: DictConfig, key: str) -> None:
    value = OmegaConf.select(cfg, key)
    if value is not None and value not in NEGATIVES:
        raise ConfigError(f"{key} must be one of {NEGATIVES}, got {value!r}")


def _positive(cfg: DictConfig, key: str, minimum: int = 1, optional: bool = False) -> None:
    value = OmegaConf.select(cfg, key)
    if optional and value is None:
        return
    if not isinstance(value, int) or isinstance(value, bool) or value < minimum:
        raise ConfigError(f"{key} must be an integer >= {minimum}{' or null' if optional else ''}, got {value!r}")


def _check_eval(cfg: DictConfig) -> None:
    _negatives(cfg, "eval.negatives")
    _positive(cfg, "eval.batch_size")
    seq_lens = cfg.eval.seq_len if OmegaConf.is_list(cfg.eval.seq_len) else [cfg.eval.seq_len]
    for value in seq_lens:
        if value is not None and (not isinstance(value, int) or isinstance(value, bool) or value < 1):
            raise ConfigError(f"eval.seq_len must be null, an integer >= 1 or a list of those, got {value!r}")
    _positive(cfg, "datamodule.eval_seq_len", optional=True)
    _positive(cfg, "datamodule.min_keypoints")


def check_train_config(cfg: DictConfig) -> None:
    """Refuse a training config that would fail or do nothing useful, before any data is prepared.

    Epochs: stage 1 at least 1 (0 when it starts from pre-training, which then is its model), stage 2 and
    pre-training at least 1; sequence and batch sizes; the negatives' names; every checkpoint path
    (``stage1.checkpoint``, ``stage1.resume``, ``stage2.resume``, ``pretrain.resume``) exists, reads, is of the stage
    its key takes and of the configured feature width, and a resumed one holds the networks the config builds.

    Raises:
        ConfigError: A value is out of range or unknown.
        CheckpointError: A checkpoint cannot be used where it is given.
    """
    pretrain = cfg.get("pretrain") or {}
    _epochs(cfg, "stage1.max_epochs", 0 if pretrain.get("data") else 1)
    _epochs(cfg, "stage2.max_epochs", 1)
    if pretrain.get("data"):
        _epochs(cfg, "pretrain.max_epochs", 1)
    _positive(cfg, "datamodule.seq_len")
    _positive(cfg, "datamodule.batch_size", minimum=2)
    _positive(cfg, "datamodule.videos_per_batch")
    if cfg.datamodule.videos_per_batch > cfg.datamodule.batch_size:
        raise ConfigError(
            f"datamodule.videos_per_batch ({cfg.datamodule.videos_per_batch}) must not exceed datamodule.batch_size "
            f"({cfg.datamodule.batch_size})"
        )
    _positive(cfg, "datamodule.dilation", minimum=0)
    _positive(cfg, "datamodule.stride", optional=True)
    for stage in ("stage1", "stage2"):
        _negatives(cfg, f"{stage}.module.train_negatives")
    _check_eval(cfg)
    _check_checkpoint(cfg, "stage1.checkpoint", FRAME, same_model=False)
    _check_checkpoint(cfg, "stage1.resume", FRAME, same_model=True)
    _check_checkpoint(cfg, "pretrain.resume", FRAME, same_model=True)
    if cfg.stage2.get("resume") and not OmegaConf.select(cfg, "model.temporal"):
        raise ConfigError(f"stage2.resume={cfg.stage2.resume} is set, but model={cfg.model.get('name')} has no stage 2")
    _check_checkpoint(cfg, "stage2.resume", SEQUENCE, same_model=True)


def check_evaluate_config(cfg: DictConfig) -> None:
    """Refuse an evaluation config whose values cannot work, before data is prepared. (The checkpoint itself is
    read, once, by `airobject_pyg.pipeline.load_checkpoint` through `read_checkpoint`, also before any data.)

    Raises:
        ConfigError: As `check_train_config`.
    """
    _check_eval(cfg)

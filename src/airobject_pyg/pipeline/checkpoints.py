"""A trained checkpoint and the inputs it was trained on (what ``evaluate``, the notebook and the tracking commands
load), the one way from a checkpoint to a describer (`load_describer`), and the checkpoint a finished run kept for
each of its stages (`kept_checkpoint`)."""

from __future__ import annotations

import os
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import lightning as L
import torch
from omegaconf import DictConfig, OmegaConf

from ..checks import CheckpointError, read_checkpoint
from ..config import resolved
from ..inference import DESCRIPTOR_METHODS, Describer
from ..lightning.modules import FrameModule, SequenceModule
from ..tracking.streaming import StreamingDescriber


def load_checkpoint(cfg: DictConfig) -> tuple[L.LightningModule, dict, dict]:
    """The module of ``cfg.checkpoint`` (stage 2 if it has a temporal encoder, else stage 1) and the features
    and graph configs to evaluate it with: the checkpoint's own, or the user's after a compatibility check."""
    path = Path(cfg.checkpoint)
    hparams = read_checkpoint(path)["hyper_parameters"]
    cls = SequenceModule if "temporal" in hparams else FrameModule
    module = cls.load_from_checkpoint(path, map_location="cpu")
    made = hparams.get("provenance") or {}
    features = resolved(cfg.get("features")) or made.get("features")
    graph = resolved(cfg.get("graph")) or made.get("graph")
    if features is None or graph is None:
        raise ValueError(f"{path} does not record its features/graph configs: pass features=<name> graph=<name>")
    trained = (made.get("features") or {}).get("dim")
    if trained is not None and features.get("dim") != trained:
        raise ValueError(
            f"{path} was trained on {made['features'].get('name')} descriptors of dim {trained}, but "
            f"features={features.get('name')} gives dim {features.get('dim')}: use the checkpoint's features"
        )
    return module, features, graph


_SCORE = re.compile(r"pr_auc(\d+(?:\.\d+)?)")


def kept_checkpoint(run_dir: str | Path, stage: str) -> Path:
    """The checkpoint of ``<run_dir>/checkpoints/<stage>/`` that the run went on with (`fit_stage`'s result).

    `fit_stage` writes ``start-pr_auc<score>.ckpt`` only when it keeps the stage's start (no epoch beat it on
    validation), so that file wins; otherwise the best epoch by validation PR-AUC (``epoch<N>-pr_auc<score>.ckpt``,
    the highest score in the name where a resumed run left several); a stage without validation or with nothing to
    train keeps ``epoch<N>.ckpt`` (the last) or ``last.ckpt``.

    Raises:
        CheckpointError: The folder is missing or holds none of these.
    """
    folder = Path(run_dir) / "checkpoints" / stage
    if not folder.is_dir():
        raise CheckpointError(f"{folder} does not exist: {run_dir} has no {stage} checkpoints")
    starts = sorted(folder.glob("start-pr_auc*.ckpt"))
    if starts:
        return starts[-1]
    scored = [(float(m.group(1)), p) for p in folder.glob("epoch*-pr_auc*.ckpt") if (m := _SCORE.search(p.stem))]
    if scored:
        return max(scored)[1]
    unscored = sorted(folder.glob("epoch*.ckpt")) or sorted(folder.glob("last.ckpt"))
    if unscored:
        return unscored[-1]
    raise CheckpointError(f"{folder} holds no checkpoint (start-*.ckpt, epoch*.ckpt or last.ckpt)")


@dataclass
class LoadedDescriber:
    """A checkpoint's describer, with the module it came from and the features and graph configs to feed it."""

    describer: Describer | StreamingDescriber
    module: L.LightningModule
    features: dict
    graph: dict


def load_describer(
    checkpoint: str | os.PathLike,
    method: str | None = None,
    *,
    device: str | torch.device = "cpu",
    bf16: bool = False,
    window: int = 16,
    features: Any = None,
    graph: Any = None,
) -> LoadedDescriber:
    """The describer of a checkpoint for a method, with ``bf16`` and ``device`` applied: what ``evaluate``, ``track``,
    ``memory`` and ``track_eval`` all describe objects with.

    The module is put in eval mode and moved to ``device``, and so is the describer's frame model: the module's fast
    inference copy where it has one (`Describer.for_inference`: `AirCode.for_inference`).

    Args:
        checkpoint: A stage-1 or stage-2 checkpoint (`load_checkpoint`).
        method: None for every method of the checkpoint on evaluation items (`Describer`, ``evaluate``), or one of
            `airobject_pyg.inference.DESCRIPTOR_METHODS` for a tracker (`StreamingDescriber`).
        device: Where the networks run.
        bf16: Run the encoders under bf16 autocast.
        window: Frames kept per object by a temporal encoder that does not stream (tracking).
        features, graph: Configs to use instead of the checkpoint's (`load_checkpoint` checks them).

    Raises:
        ValueError: An unknown method, or one the checkpoint cannot describe (`StreamingDescriber`).
    """
    if method is not None and method not in DESCRIPTOR_METHODS:
        raise ValueError(f"method must be None (every method) or one of {DESCRIPTOR_METHODS}, got {method!r}")
    cfg = OmegaConf.create({"checkpoint": str(checkpoint), "features": resolved(features), "graph": resolved(graph)})
    module, features, graph = load_checkpoint(cfg)
    describer = module.eval().describer.for_inference(bf16=bf16)  # folded where the checkpoint was read
    module.to(device)
    describer.frame_model.to(device)
    if method is not None:
        describer = StreamingDescriber(
            describer.frame_model, getattr(module, "temporal", None), method, window, device, bf16
        )
    return LoadedDescriber(describer, module, features, graph)

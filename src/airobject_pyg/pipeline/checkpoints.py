"""A trained checkpoint and the inputs it was trained on (what ``evaluate``, the notebook and the tracking commands
load)."""

from __future__ import annotations

from pathlib import Path

import lightning as L
from omegaconf import DictConfig

from ..checks import read_checkpoint
from ..config import resolved
from ..lightning.modules import FrameModule, SequenceModule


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

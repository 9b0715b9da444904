"""The data of a config: its keypoint backend and crop embedder, and the DataModule that reads, extracts and
batches its splits."""

from __future__ import annotations

import functools
from typing import Any

from hydra.utils import get_class, instantiate
from omegaconf import DictConfig

from ..config import resolved
from ..lightning.datamodule import VideoObjectDataModule


def make_features(features: Any) -> tuple[Any, Any]:
    """The keypoint backend and the crop embedder (None when ``features.crops`` is empty) of a features config."""
    crops = features.get("crops")
    return instantiate(features["backend"]), instantiate(crops) if crops else None


def make_datamodule(
    cfg: DictConfig, features: Any = None, graph: Any = None, data: Any = None, overrides: Any = None
) -> VideoObjectDataModule:
    """The DataModule of ``cfg.data``; each split's reader is built only when it is first used.

    ``features`` / ``graph`` (configs) replace the ones the datamodule config names (evaluation of a checkpoint);
    ``data`` replaces ``cfg.data`` (the pre-training data) and ``overrides`` replaces datamodule options.
    """
    node = cfg.datamodule
    data = cfg.data if data is None else data
    backend, crops = make_features(features if features is not None else cfg.features)
    builder = instantiate(graph if graph is not None else node.builder)
    kwargs = {k: resolved(node[k]) for k in node if k not in ("_target_", "backend", "builder")}
    kwargs |= {"name": data.name, **(resolved(overrides) or {})}
    cls = get_class(node._target_)
    splits = {k: functools.partial(instantiate, v) for k, v in data.splits.items() if v is not None}
    return cls(splits=splits, backend=backend, builder=builder, crops=crops, **kwargs)

"""The model of the tracking commands, built in one place: ``track``, ``memory`` and ``track_eval`` call
`load_model` (or `tracker_maker`), which builds a checkpoint's describer with `airobject_pyg.pipeline.load_describer`
(as ``evaluate`` does), so a setting such as ``bf16`` or ``device`` reaches the describer in all four.

A checkpoint brings its keypoint backend, crop embedder and graph builder (its features and graph configs); the
untrained methods (``floor``, ``crop``, ``crop_masked``) run without one on the ``features`` config given
(`untrained_model`), and ``method=iou`` needs neither.
"""

from __future__ import annotations

import functools
import logging
import os
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from hydra.utils import instantiate
from omegaconf import DictConfig
from torch import nn

from airobject_pyg.features.base import KeypointBackend
from airobject_pyg.features.crops import CROP_KEYS, CropEmbedder
from airobject_pyg.graphs import ObjectGraphBuilder
from airobject_pyg.inference import MODEL_METHODS
from airobject_pyg.pipeline import load_describer, make_features
from airobject_pyg.tracking.streaming import StreamingDescriber
from airobject_pyg.tracking.tracker import Association, Tracker

log = logging.getLogger(__name__)


@dataclass
class TrackingModel:
    """What a tracker describes objects with: the describer, and the backend, crop embedder (or None) and graph
    builder its observations are made with."""

    describer: StreamingDescriber
    backend: KeypointBackend
    builder: ObjectGraphBuilder
    crops: CropEmbedder | None = None


def load_model(
    checkpoint: str | os.PathLike,
    method: str = "temporal",
    window: int = 16,
    device: str = "cpu",
    bf16: bool = False,
    features: Any = None,
    graph: Any = None,
    keep_unread_crops: bool = True,
) -> TrackingModel:
    """A checkpoint (stage 2, or stage 1 for the single-frame methods) for tracking: its describer for ``method``
    (`airobject_pyg.pipeline.load_describer`: the fast inference copy of the frame model, on ``device``, under bf16
    autocast where ``bf16``), with the backend, crop embedder and graph builder of its features and graph configs.

    Args:
        checkpoint: The checkpoint file.
        method: The describer's method (`airobject_pyg.inference.DESCRIPTOR_METHODS`).
        window: Frames kept per object by temporal encoders that cannot stream.
        device: Where the networks run.
        bf16: Run the frame model under bf16 autocast (`StreamingDescriber`).
        features: A features config to use instead of the checkpoint's (checked to be of its width).
        graph: A graph config to use instead of the checkpoint's.
        keep_unread_crops: Keep the features' crop embedder where neither the model nor ``method`` reads crops (as
            `track_eval` does: its observations come from the feature cache, which holds them); False: leave it out,
            so that tracking does not compute them.
    """
    loaded = load_describer(checkpoint, method, device=device, bf16=bf16, window=window, features=features, graph=graph)
    backend, crops = make_features(loaded.features)
    if (
        not keep_unread_crops
        and crops is not None
        and method not in CROP_KEYS
        and not takes_crops(loaded.module.frame_model)
    ):
        # Its features carry crop embeddings (for the crop floors) that this model never reads: on a frame of 7
        # objects their CNN passes cost about as much as the frame's feature maps (benchmarks/cnn.py).
        log.info("checkpoint=%s takes no crop embedding: objects are described without one", checkpoint)
        crops = None
    return TrackingModel(loaded.describer, backend, instantiate(loaded.graph), crops)


def takes_crops(frame_model: nn.Module) -> bool:
    """Whether a frame model reads each frame's crop embedding (an encoder whose residual takes it: ``d_crop > 0``)."""
    return any(getattr(m, "d_crop", 0) for m in frame_model.modules())


def check_crops(method: str, crops: CropEmbedder | None, features: str) -> None:
    """A crop method's embeddings come with the features (``crop_masked`` only with ``crops.masked=true``).

    Raises:
        ValueError: They do not (the message names the features and how to get them).
    """
    if method in CROP_KEYS and (crops is None or method not in crops.keys):
        how = (
            "features=semantic_masked (crops.masked=true)"
            if crops is not None
            else "features with crops (features=semantic)"
        )
        raise ValueError(f"method={method} needs {method} embeddings, which {features} do not give: {how}")


def untrained_model(features: Any, graph: Any = None, method: str = "floor", device: str = "cpu") -> TrackingModel:
    """The untrained methods' model: no frame model, the features config's backend and crop embedder, the graph
    config's builder (default: Delaunay, normalised, the training default).

    Raises:
        ValueError: No features config, or a crop method whose features have no crop embedder.
    """
    if not features:
        raise ValueError(f"method={method} without a checkpoint needs features=<a conf/features choice>")
    backend, crops = make_features(features)
    check_crops(method, crops, f"features={features.get('name')}")
    builder = instantiate(graph) if graph else ObjectGraphBuilder()
    return TrackingModel(StreamingDescriber(None, None, method, device=device), backend, builder, crops)


def tracking_model(cfg: DictConfig) -> TrackingModel | None:
    """The model of a tracker config (``conf/tracker/default.yaml``): the checkpoint's, the untrained one, or None
    for ``method=iou``.

    Raises:
        ValueError: A method that needs a checkpoint without one, or a crop method without crop embeddings.
    """
    if cfg.method == "iou":
        return None
    features = cfg.get("features")
    if cfg.checkpoint:
        model = load_model(
            cfg.checkpoint,
            cfg.method,
            cfg.window,
            cfg.device,
            cfg.bf16,
            features,
            cfg.get("graph"),
            keep_unread_crops=False,
        )
        check_crops(cfg.method, model.crops, f"checkpoint={cfg.checkpoint}'s features")
        return model
    if cfg.method in MODEL_METHODS:
        raise ValueError(f"method={cfg.method} needs checkpoint=<a trained checkpoint>")
    return untrained_model(features, cfg.get("graph"), cfg.method, cfg.device)


def trackers(
    model: TrackingModel | None, method: str, association: Association, min_keypoints: int = 3
) -> Callable[[], Tracker]:
    """Fresh trackers (one per video) of a model (None for ``method="iou"``), a method and association settings."""
    if model is None:
        return functools.partial(Tracker, None, None, None, method="iou", association=association)
    return functools.partial(
        Tracker,
        model.describer,
        model.backend,
        model.builder,
        method=method,
        association=association,
        min_keypoints=min_keypoints,
        crops=model.crops,
    )


def tracker_maker(cfg: DictConfig) -> Callable[[], Tracker]:
    """Fresh trackers (`trackers`) of a config's ``checkpoint`` (or ``features``), ``method``, ``association``,
    ``window``, ``min_keypoints``, ``device`` and ``bf16``; the checkpoint is read once, here.

    Raises:
        ValueError: As `tracking_model`.
    """
    return trackers(tracking_model(cfg), cfg.method, instantiate(cfg.association), cfg.min_keypoints)


def make_tracker(cfg: DictConfig) -> Tracker:
    """One tracker of a config (`tracker_maker`)."""
    return tracker_maker(cfg)()

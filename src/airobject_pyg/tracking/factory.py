"""The trained model of the tracking commands, built in one place: ``track``, ``memory`` and ``track_eval`` call
`load_model` (or `make_tracker`), so a setting such as ``bf16`` or ``device`` reaches the describer in all three.
"""

from __future__ import annotations

import functools
import os
from collections.abc import Callable
from dataclasses import dataclass

from hydra.utils import instantiate
from omegaconf import DictConfig, OmegaConf

from airobject_pyg.features.base import KeypointBackend
from airobject_pyg.graphs import ObjectGraphBuilder
from airobject_pyg.pipeline import load_checkpoint
from airobject_pyg.tracking.streaming import StreamingDescriber
from airobject_pyg.tracking.tracker import Tracker


@dataclass
class TrackingModel:
    """A checkpoint ready to track with: its describer and the backend and graph builder it was trained with."""

    describer: StreamingDescriber
    backend: KeypointBackend
    builder: ObjectGraphBuilder


def load_model(
    checkpoint: str | os.PathLike,
    method: str = "temporal",
    window: int = 16,
    device: str = "cpu",
    bf16: bool = False,
) -> TrackingModel:
    """Read a checkpoint (stage 2, or stage 1 for the single-frame methods) for tracking.

    The frame model is its fast inference copy (`AirCode.for_inference` where it has one); the networks are moved
    to ``device``.

    Args:
        checkpoint: The checkpoint file.
        method: The describer's method (`airobject_pyg.tracking.streaming.METHODS`).
        window: Frames kept per object by temporal encoders that cannot stream exactly.
        device: Where the networks run.
        bf16: Run the frame model under bf16 autocast (`StreamingDescriber`).

    Returns:
        The describer, keypoint backend and graph builder.
    """
    module, features, graph = load_checkpoint(OmegaConf.create({"checkpoint": str(checkpoint)}))
    module.eval().to(device)
    fast = getattr(module.frame_model, "for_inference", None)
    describer = StreamingDescriber(
        fast() if fast is not None else module.frame_model,
        getattr(module, "temporal", None),
        method,
        window,
        device,
        bf16,
    )
    return TrackingModel(describer, instantiate(features["backend"]), instantiate(graph))


def tracker_maker(cfg: DictConfig) -> Callable[[], Tracker]:
    """Fresh trackers (one per video) of a config's ``checkpoint``, ``method``, ``threshold``, ``iou_weight``,
    ``window``, ``min_keypoints``, ``device`` and ``bf16`` (``conf/tracker/default.yaml``); the checkpoint is read
    once, here (``method=iou`` reads none).

    Raises:
        ValueError: A method other than ``iou`` without a checkpoint.
    """
    if cfg.method == "iou":
        return functools.partial(Tracker, None, None, None, method="iou", threshold=cfg.threshold)
    if not cfg.checkpoint:
        raise ValueError(f"method={cfg.method} needs checkpoint=<a trained checkpoint>")
    model = load_model(cfg.checkpoint, cfg.method, cfg.window, cfg.device, cfg.bf16)
    return functools.partial(
        Tracker,
        model.describer,
        model.backend,
        model.builder,
        method=cfg.method,
        threshold=cfg.threshold,
        iou_weight=cfg.iou_weight,
        min_keypoints=cfg.min_keypoints,
    )


def make_tracker(cfg: DictConfig) -> Tracker:
    """One tracker of a config (`tracker_maker`)."""
    return tracker_maker(cfg)()

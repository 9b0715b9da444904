"""Feature extraction of a config's splits into the cache (what ``python -m airobject_pyg.extract`` runs; training
extracts the same way, through the DataModule's ``prepare_data``)."""

from __future__ import annotations

import logging

from hydra.utils import instantiate
from omegaconf import DictConfig

from ..features.cache import ExtractStats, FeatureCache, extract_share
from .data import make_features

log = logging.getLogger(__name__)


def extract_splits(cfg: DictConfig, progress: bool = True) -> dict[str, ExtractStats]:
    """Extract the features of every split a config asks for (what ``python -m airobject_pyg.extract`` runs).

    Args:
        cfg: A config with ``features.backend`` and ``features.dim`` (a ``conf/features`` choice), ``data.name`` and
            ``data.splits.<split>`` (instantiable `VideoDataset` s), ``paths.cache_dir`` and ``splits`` (the splits
            to extract; those that ``data`` lacks or sets to null are skipped), optionally ``bad_frames``
            (`FeatureCache`) and ``shard`` / ``num_shards`` (`extract_share`).
        progress: Show progress bars.

    Returns:
        Split -> what its extraction did.

    Raises:
        ValueError: ``features.dim`` differs from the backend's descriptor dimension.
    """
    shard, num_shards = extract_share(cfg.get("shard"), cfg.get("num_shards"))
    backend, crops = make_features(cfg.features)
    if int(cfg.features.dim) != backend.dim:
        raise ValueError(
            f"features.dim is {cfg.features.dim} but {type(backend).__name__} gives {backend.dim}-D descriptors"
        )
    results = {}
    for split in cfg.splits:
        if cfg.data.splits.get(split) is None:  # absent, or null (YouTube-VIS has no labelled val split)
            log.info("data %s has no %s split: skipped", cfg.data.name, split)
            continue
        dataset = instantiate(cfg.data.splits[split])
        cache = FeatureCache.for_dataset(
            cfg.paths.cache_dir, backend, cfg.data.name, dataset, bad_frames=cfg.get("bad_frames", "error"), crops=crops
        )
        results[split] = cache.extract(dataset, progress=progress, shard=shard, num_shards=num_shards)
    return results

"""Extract and cache keypoint features: ``python -m airobject_pyg.extract data=<name> data.root=<dir>``.

Runs the configured backend (``features=sift|orb_teblid|superpoint``) over every video of the configured splits and
caches one file per video under ``paths.cache_dir`` (see `airobject_pyg.features.cache`). A rerun skips what is
done; training (the DataModule's `prepare_data`) extracts into the same directories before it starts.
"""

from __future__ import annotations

import logging

import hydra
from omegaconf import DictConfig

from airobject_pyg.pipeline import extract_splits

log = logging.getLogger(__name__)


@hydra.main(config_path="conf", config_name="extract", version_base="1.3")
def main(cfg: DictConfig) -> None:
    """Extract the features of ``cfg.splits`` of ``cfg.data`` with ``cfg.features.backend``."""
    for split, stats in extract_splits(cfg, progress=cfg.progress).items():
        log.info("%s/%s: %s", cfg.data.name, split, stats)


if __name__ == "__main__":
    main()

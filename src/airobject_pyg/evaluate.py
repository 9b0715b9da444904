"""`python -m airobject_pyg.evaluate checkpoint=<ckpt> data=<name> data.root=<dir>`: a trained model on any dataset."""

from __future__ import annotations

import logging
from pathlib import Path

import hydra
from omegaconf import DictConfig

from .checks import check_evaluate_config
from .pipeline import evaluate_and_write, load_describer, make_datamodule, seed_and_log

log = logging.getLogger(__name__)


@hydra.main(config_path="conf", config_name="evaluate", version_base="1.3")
def main(cfg: DictConfig) -> dict:
    check_evaluate_config(cfg)
    seed_and_log(cfg)
    loaded = load_describer(
        cfg.checkpoint, device=cfg.device, bf16=cfg.bf16, features=cfg.get("features"), graph=cfg.get("graph")
    )
    datamodule = make_datamodule(cfg, features=loaded.features, graph=loaded.graph)
    run_dir = Path(cfg.paths.output_dir)
    return evaluate_and_write(cfg, datamodule, loaded.module, run_dir, split=cfg.split, describer=loaded.describer)


if __name__ == "__main__":
    main()

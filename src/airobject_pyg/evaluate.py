"""`python -m airobject_pyg.evaluate checkpoint=<ckpt> data=<name> data.root=<dir>`: a trained model on any dataset."""

from __future__ import annotations

import logging
from pathlib import Path

import hydra
import torch
from omegaconf import DictConfig

from .checks import check_evaluate_config
from .pipeline import evaluate_and_write, load_checkpoint, make_datamodule, seed_and_log

log = logging.getLogger(__name__)


@hydra.main(config_path="conf", config_name="evaluate", version_base="1.3")
def main(cfg: DictConfig) -> dict:
    check_evaluate_config(cfg)
    seed_and_log(cfg)
    module, features, graph = load_checkpoint(cfg)
    module.to(torch.device(cfg.device))
    module.describer.bf16 = bool(cfg.bf16)
    datamodule = make_datamodule(cfg, features=features, graph=graph)
    return evaluate_and_write(cfg, datamodule, module, Path(cfg.paths.output_dir))


if __name__ == "__main__":
    main()

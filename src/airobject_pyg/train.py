"""`python -m airobject_pyg.train [experiment=<name>]`: data -> keypoints -> [pre-training] -> stage 1 -> stage 2 ->
test results."""

from __future__ import annotations

import logging
from pathlib import Path

import hydra
from omegaconf import DictConfig

from .pipeline import evaluate_and_write, fit_stage0, fit_stage1, fit_stage2, make_datamodule, seed_and_log

log = logging.getLogger(__name__)


@hydra.main(config_path="conf", config_name="train", version_base="1.3")
def main(cfg: DictConfig) -> dict:
    seed_and_log(cfg)
    run_dir = Path(cfg.paths.output_dir)
    datamodule = make_datamodule(cfg)  # Trainer.fit calls its prepare_data: data generation and extraction
    pretrained = fit_stage0(cfg, run_dir)
    stage1 = fit_stage1(cfg, datamodule, run_dir, start_from=pretrained)
    stage2 = fit_stage2(cfg, datamodule, stage1, run_dir) if cfg.model.get("temporal") else None
    results = evaluate_and_write(cfg, datamodule, stage2 or stage1, run_dir)
    log.info("run directory: %s", run_dir)
    return results


if __name__ == "__main__":
    main()

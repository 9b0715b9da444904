"""`python -m airobject_pyg.train [experiment=<name>]`: data -> keypoints -> [pre-training] -> stage 1 -> stage 2 ->
test results."""

from __future__ import annotations

import logging
from pathlib import Path

import hydra
from omegaconf import DictConfig

from .checks import check_train_config
from .pipeline import evaluate_and_write, fit_stage0, fit_stage1, fit_stage2, make_datamodule, seed_and_log

log = logging.getLogger(__name__)


@hydra.main(config_path="conf", config_name="train", version_base="1.3")
def main(cfg: DictConfig) -> dict:
    check_train_config(cfg)  # every value and checkpoint, before minutes of data preparation and training
    seed_and_log(cfg)
    run_dir = Path(cfg.paths.output_dir)
    datamodule = make_datamodule(cfg)  # Trainer.fit calls its prepare_data: data generation and extraction
    if cfg.model.get("temporal") and cfg.stage2.resume:
        log.info("stages 0 and 1 skipped: stage 2 resumes from %s, which holds the frame model", cfg.stage2.resume)
        stage1 = None
    else:
        stage1 = fit_stage1(cfg, datamodule, run_dir, start_from=fit_stage0(cfg, run_dir))
    stage2 = fit_stage2(cfg, datamodule, stage1, run_dir) if cfg.model.get("temporal") else None
    results = evaluate_and_write(cfg, datamodule, stage2 or stage1, run_dir)
    log.info("run directory: %s", run_dir)
    return results


if __name__ == "__main__":
    main()

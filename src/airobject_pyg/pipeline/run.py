"""A whole training run, as ``python -m airobject_pyg.train`` does it: the checks, the seed, the data, stages 0-1-2
and the test split's results (`train_and_evaluate`); the ablation sweep (`airobject_pyg.pipeline.ablation`) runs
it once per variant and seed."""

from __future__ import annotations

import logging
from pathlib import Path

from omegaconf import DictConfig

from ..checks import check_train_config
from .data import make_datamodule
from .evaluation import evaluate_and_write
from .stages import fit_stage0, fit_stage1, fit_stage2
from .trainer import seed_and_log

log = logging.getLogger(__name__)


def train_and_evaluate(cfg: DictConfig) -> dict:
    """Check the config (every value and checkpoint, before minutes of data preparation), then data -> keypoints ->
    [pre-training] -> stage 1 -> stage 2 -> ``results.json`` of the test split in ``cfg.paths.output_dir``.

    Returns:
        The test split's results (method name -> `pr_summary`).
    """
    check_train_config(cfg)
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

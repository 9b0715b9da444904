"""Evaluation of a trained module: every method it describes, on a split, by the protocol (docs/METHOD.md 3), and the
run directory's ``results.json`` and ``pr_curve.png``."""

from __future__ import annotations

import logging
from pathlib import Path

import lightning as L
from lightning.pytorch.utilities import rank_zero_only
from omegaconf import DictConfig, OmegaConf

from ..config import resolved
from ..eval.plots import plot_pr_curves, write_results
from ..inference import Describer, local_matching
from ..lightning.datamodule import VideoObjectDataModule

log = logging.getLogger(__name__)


def evaluate(
    cfg: DictConfig,
    datamodule: VideoObjectDataModule,
    module: L.LightningModule,
    split: str = "test",
    describer: Describer | None = None,
) -> dict:
    """Every method of a trained module on a split, per evaluation sequence length (docs/METHOD.md 3), described by
    ``describer`` (`load_describer`'s; None: the module's own, `Describer.for_inference`)."""
    module.eval()
    describer = describer if describer is not None else module.describer.for_inference()
    device = next(module.parameters()).device
    seq_lens = cfg.eval.seq_len if OmegaConf.is_list(cfg.eval.seq_len) else [cfg.eval.seq_len]
    results: dict[str, dict] = {}
    for seq_len in seq_lens:
        loader = datamodule.eval_dataloader(split, seq_len)
        for name, descs in describer.run(loader, device).items():
            key = name if len(seq_lens) == 1 else f"{name}[s_l={seq_len if seq_len else 'half'}]"
            results[key] = descs.score(cfg.eval.negatives)
            log.info("%s: PR-AUC %.2f%%", key, 100 * results[key]["pr_auc"])
    if cfg.eval.get("local_matching"):
        results["local_matching"] = local_matching(datamodule.eval_dataloader(split, None), cfg.eval.negatives)
        log.info("local_matching: PR-AUC %.2f%%", 100 * results["local_matching"]["pr_auc"])
    return results


def evaluate_and_write(
    cfg: DictConfig,
    datamodule: VideoObjectDataModule,
    module: L.LightningModule,
    run_dir: Path,
    split: str = "test",
    describer: Describer | None = None,
) -> dict:
    """Evaluate (`evaluate`) and write ``results.json`` and ``pr_curve.png`` into the run directory (process 0 only:
    under DDP every process evaluates, and gets the same numbers)."""
    results = evaluate(cfg, datamodule, module, split, describer)
    if rank_zero_only.rank != 0:
        return results
    meta = {
        "dataset": cfg.data.name,
        # A split's role, not its name: a "test" split that chose epochs (or settings) is labelled "val".
        "split": (cfg.data.get("roles") or {}).get(split, split),
        "negatives": cfg.eval.negatives,
        "seq_len": resolved(cfg.eval.seq_len),
    }
    run_dir.mkdir(parents=True, exist_ok=True)
    write_results(results, run_dir / "results.json", meta=meta)
    plot_pr_curves(results, run_dir / "pr_curve.png", title=f"{cfg.data.name} ({cfg.eval.negatives})")
    log.info("wrote %s and %s", run_dir / "results.json", run_dir / "pr_curve.png")
    return results

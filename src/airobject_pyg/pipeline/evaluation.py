"""Evaluation of a trained module: every method it describes, on a split, by the protocol (docs/METHOD.md 3), and the
run directory's ``results.json`` and ``pr_curve.png``."""

from __future__ import annotations

import logging
from collections.abc import Sequence
from pathlib import Path

import lightning as L
import torch
from lightning.pytorch.utilities import rank_zero_only
from omegaconf import DictConfig, OmegaConf
from torch import Tensor

from ..config import resolved
from ..data.splits import VideoUnion
from ..eval.plots import plot_pr_curves, write_results
from ..eval.protocol import evaluation_positions
from ..inference import Describer, local_matching
from ..lightning.datamodule import VideoObjectDataModule
from ..lightning.frame_cache import cached_describer

log = logging.getLogger(__name__)


def evaluate_negatives(
    cfg: DictConfig,
    datamodule: VideoObjectDataModule,
    module: L.LightningModule,
    negatives: Sequence[str],
    split: str = "test",
    describer: Describer | None = None,
) -> dict[str, dict]:
    """Every method of a trained module on a split, per evaluation sequence length (``cfg.eval.seq_len``), scored
    with each of ``negatives`` (docs/METHOD.md 3): one pass of the describer serves them all, and one pass of the
    frame model every length (`cached_describer`, unless the temporal encoder reads every node). ``describer``:
    `load_describer`'s (None: the module's own, `Describer.for_inference`).

    With ``cfg.eval.by_part`` and a split read as a `VideoUnion`, each part of it is also scored alone (its items
    only, negatives from it only), as ``<method> @<part>`` (`VideoUnion.part_labels`): which part of a mixed
    validation set orders the methods how.

    Returns:
        Negatives -> method name (``<name>[s_l=<length>|half]`` when ``cfg.eval.seq_len`` is a list, even of one
        length) -> summary.
    """
    module.eval()
    describer = describer if describer is not None else module.describer.for_inference()
    device = next(module.parameters()).device
    # One frame-model pass over the split serves every sequence length (kept on disk for the next evaluation).
    describer = cached_describer(describer, datamodule.load_tracks(split), datamodule.frame_cache_dir, device)
    listed = OmegaConf.is_list(cfg.eval.seq_len)  # a list, even of one length, names its results by length
    seq_lens = cfg.eval.seq_len if listed else [cfg.eval.seq_len]
    parts = part_videos(datamodule, split) if cfg.eval.get("by_part") else {}
    results: dict[str, dict[str, dict]] = {mode: {} for mode in negatives}
    for seq_len in seq_lens:
        loader = datamodule.eval_dataloader(split, seq_len)
        for name, descs in describer.run(loader, device).items():
            key = f"{name}[s_l={seq_len if seq_len else 'half'}]" if listed else name
            scored = {key: descs, **{f"{key} @{part}": descs.of_videos(videos) for part, videos in parts.items()}}
            for mode in negatives:
                for method, rows in scored.items():
                    results[mode][method] = rows.score(mode)
                    label = method if len(negatives) == 1 else f"{method} ({mode})"
                    log.info("%s: PR-AUC %.2f%%", label, 100 * results[mode][method]["pr_auc"])
    if cfg.eval.get("local_matching"):
        loader = datamodule.eval_dataloader(split, None)
        for mode in negatives:
            results[mode]["local_matching"] = local_matching(loader, mode)
            log.info("local_matching (%s): PR-AUC %.2f%%", mode, 100 * results[mode]["local_matching"]["pr_auc"])
    return results


def part_videos(datamodule: VideoObjectDataModule, split: str) -> dict[str, Tensor]:
    """The video labels of each part of a split read as a `VideoUnion` (``{}`` for any other reader); a part none of
    whose objects is evaluated (too few valid frames) is left out, and logged."""
    dataset = datamodule.dataset(split)
    if not isinstance(dataset, VideoUnion):
        log.warning("eval.by_part: split %r is one dataset (%s), no parts", split, type(dataset).__name__)
        return {}
    labels = dataset.part_labels()
    videos: dict[str, set[int]] = {label: set() for label in labels}
    for track in datamodule.load_tracks(split):
        if evaluation_positions(len(track.frames)):
            videos[labels[dataset.part_of(track.video_name)]].add(track.video)
    for label in [label for label, found in videos.items() if not found]:
        log.warning("eval.by_part: part %s has no evaluated object; left out", label)
    return {label: torch.tensor(sorted(found)) for label, found in videos.items() if found}


def evaluate(
    cfg: DictConfig,
    datamodule: VideoObjectDataModule,
    module: L.LightningModule,
    split: str = "test",
    describer: Describer | None = None,
) -> dict:
    """Every method of a trained module on a split, per evaluation sequence length, with ``cfg.eval.negatives``
    (`evaluate_negatives`)."""
    return evaluate_negatives(cfg, datamodule, module, [cfg.eval.negatives], split, describer)[cfg.eval.negatives]


def write_evaluation(
    cfg: DictConfig,
    results: dict,
    run_dir: Path,
    negatives: str,
    split: str = "test",
    meta: dict | None = None,
    plot: bool = True,
) -> Path:
    """``results.json`` (its ``_meta``: the dataset, the split's role, the negatives, the sequence lengths, and
    ``meta``) and, with ``plot``, ``pr_curve.png`` of one evaluation in ``run_dir``; returns the results file."""
    run_meta = {
        "dataset": cfg.data.name,
        # A split's role, not its name: a "test" split that chose epochs (or settings) is labelled "val".
        "split": (cfg.data.get("roles") or {}).get(split, split),
        "negatives": negatives,
        "seq_len": resolved(cfg.eval.seq_len),
        **(meta or {}),
    }
    run_dir.mkdir(parents=True, exist_ok=True)
    path = write_results(results, run_dir / "results.json", meta=run_meta)
    if plot:
        plot_pr_curves(results, run_dir / "pr_curve.png", title=f"{cfg.data.name} ({negatives})")
    log.info("wrote %s%s", path, f" and {run_dir / 'pr_curve.png'}" if plot else "")
    return path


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
    if rank_zero_only.rank == 0:
        write_evaluation(cfg, results, run_dir, cfg.eval.negatives, split)
    return results

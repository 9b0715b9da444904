"""The steps the entry points chain, one concern a module:

- `data`: a config's keypoint backend, crop embedder and DataModule (`make_features`, `make_datamodule`);
- `trainer`: a run's seed (`seed_and_log`) and the Trainer of one stage (`make_trainer`: callbacks, logger, the
  stage's checkpoint folder);
- `stages`: fitting stages 0, 1 and 2 (`fit_stage0`, `fit_stage1`, `fit_stage2`, through `fit_stage`);
- `evaluation`: every method of a trained module on a split, with one or several negatives, and the results files
  (`evaluate`, `evaluate_negatives`, `write_evaluation`, `evaluate_and_write`);
- `run`: a whole training run, as ``train`` does it (`train_and_evaluate`);
- `checkpoints`: a trained checkpoint and the features and graph configs to evaluate it with (`load_checkpoint`),
  its describer for a method, bf16 and device applied (`load_describer`: evaluation and tracking alike), and the
  checkpoint a finished run kept for a stage (`kept_checkpoint`);
- `extraction`: a config's splits into the feature cache (`extract_splits`);
- `ablation`: the ablation sweep, training and evaluation runs per variant and seed (`run_sweep`).
"""

from ..config import resolved
from .ablation import run_sweep
from .checkpoints import LoadedDescriber, kept_checkpoint, load_checkpoint, load_describer
from .data import make_datamodule, make_features
from .evaluation import evaluate, evaluate_and_write, evaluate_negatives, write_evaluation
from .extraction import extract_splits
from .run import train_and_evaluate
from .stages import fit_stage, fit_stage0, fit_stage1, fit_stage2, frame_start_is_candidate
from .trainer import make_trainer, seed_and_log

__all__ = [
    "LoadedDescriber",
    "evaluate",
    "evaluate_and_write",
    "evaluate_negatives",
    "extract_splits",
    "fit_stage",
    "fit_stage0",
    "fit_stage1",
    "fit_stage2",
    "frame_start_is_candidate",
    "kept_checkpoint",
    "load_checkpoint",
    "load_describer",
    "make_datamodule",
    "make_features",
    "make_trainer",
    "resolved",
    "run_sweep",
    "seed_and_log",
    "train_and_evaluate",
    "write_evaluation",
]

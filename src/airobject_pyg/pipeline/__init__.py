"""The steps the entry points chain, one concern a module:

- `data`: a config's keypoint backend, crop embedder and DataModule (`make_features`, `make_datamodule`);
- `trainer`: a run's seed (`seed_and_log`) and the Trainer of one stage (`make_trainer`: callbacks, logger, the
  stage's checkpoint folder);
- `stages`: fitting stages 0, 1 and 2 (`fit_stage0`, `fit_stage1`, `fit_stage2`, through `fit_stage`);
- `evaluation`: every method of a trained module on a split, and the results files (`evaluate`,
  `evaluate_and_write`);
- `checkpoints`: a trained checkpoint and the features and graph configs to evaluate it with (`load_checkpoint`),
  and its describer for a method, bf16 and device applied (`load_describer`: evaluation and tracking alike);
- `extraction`: a config's splits into the feature cache (`extract_splits`).
"""

from ..config import resolved
from .checkpoints import LoadedDescriber, load_checkpoint, load_describer
from .data import make_datamodule, make_features
from .evaluation import evaluate, evaluate_and_write
from .extraction import extract_splits
from .stages import fit_stage, fit_stage0, fit_stage1, fit_stage2, frame_start_is_candidate
from .trainer import make_trainer, seed_and_log

__all__ = [
    "LoadedDescriber",
    "evaluate",
    "evaluate_and_write",
    "extract_splits",
    "fit_stage",
    "fit_stage0",
    "fit_stage1",
    "fit_stage2",
    "frame_start_is_candidate",
    "load_checkpoint",
    "load_describer",
    "make_datamodule",
    "make_features",
    "make_trainer",
    "resolved",
    "seed_and_log",
]

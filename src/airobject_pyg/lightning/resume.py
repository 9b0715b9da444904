"""What makes an interrupted run resumable: checkpoints written atomically, metrics logs that a resume appends to.

Lightning writes a checkpoint by truncating the destination and streaming into it, so a disk that fills (or a
process killed) mid-write leaves a truncated ``last.ckpt`` under a valid name; and its `CSVLogger` deletes the
earlier ``metrics.csv`` when a resumed run logs into the same directory.
"""

from __future__ import annotations

import csv
import os
from pathlib import Path
from typing import Any

import torch
from lightning.fabric.loggers.csv_logs import _ExperimentWriter
from lightning.fabric.loggers.logger import rank_zero_experiment
from lightning.fabric.plugins.io.torch_io import TorchCheckpointIO
from lightning.pytorch.loggers import CSVLogger
from lightning.pytorch.loggers.csv_logs import ExperimentWriter

from ..io import atomic_write


class AtomicCheckpointIO(TorchCheckpointIO):
    """`TorchCheckpointIO` whose files appear whole or not at all (`airobject_pyg.io.atomic_write`)."""

    def save_checkpoint(self, checkpoint: dict[str, Any], path: Any, storage_options: Any | None = None) -> None:
        if storage_options is not None:
            raise TypeError(f"{type(self).__name__} takes no storage_options")
        atomic_write(path, lambda handle: torch.save(checkpoint, handle))


class _AppendingWriter(ExperimentWriter):
    """Keeps an existing ``metrics.csv``: its header's columns are known, new rows go after the old ones."""

    def _check_log_dir_exists(self) -> None:
        path = Path(self.metrics_file_path)
        if path.is_file() and path.stat().st_size:
            with path.open(newline="") as handle:
                self.metrics_keys = sorted(next(csv.reader(handle), []))


class AppendingCSVLogger(CSVLogger):
    """Lightning's `CSVLogger`, except that a run resumed into the same directory appends to ``metrics.csv``
    instead of deleting it (Lightning warns "Previous log files ... will be deleted" and does so)."""

    @property
    @rank_zero_experiment
    def experiment(self) -> _ExperimentWriter:
        if self._experiment is None:
            os.makedirs(self.root_dir, exist_ok=True)
            self._experiment = _AppendingWriter(log_dir=self.log_dir)
        return self._experiment

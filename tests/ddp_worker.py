"""Run by tests/test_parallel.py: stage 1 of the real config on 2 CPU processes (``trainer=ddp``, gloo).

``python ddp_worker.py <out dir> <home dir>``. Lightning's DDP launcher runs this script again for rank 1. Each
rank writes ``rank<r>.json``: the frames of every training batch it saw, its final weights' checksum and the
validation PR-AUC; rank 0 also saves its final weights.
"""

from __future__ import annotations

import hashlib
import json
import sys
from pathlib import Path

import lightning as L
import torch
from conftest import SMALL_MODEL, compose_config
from hydra.utils import instantiate

from airobject_pyg.pipeline import make_datamodule, make_trainer

OVERRIDES = [
    "experiment=baseline_2d",
    "data=synthetic_tiny",
    *SMALL_MODEL,
    "trainer=ddp",
    "trainer.accelerator=cpu",
    "trainer.devices=2",
    "trainer.sync_batchnorm=false",  # SyncBatchNorm needs CUDA
    "trainer.precision=32-true",
    "+trainer.limit_train_batches=3",
    "~callbacks.progress_bar",
    "trainer.enable_progress_bar=false",
    "~logger",
]


class Recorder(L.Callback):
    def __init__(self) -> None:
        self.batches: list[list[int]] = []

    def on_train_batch_start(self, trainer, module, batch, batch_idx) -> None:
        self.batches.append(sorted(batch.frame_key.tolist()))


def main(out: Path, home: Path) -> None:
    cfg = compose_config("train", OVERRIDES, out, home)
    L.seed_everything(0)
    datamodule = make_datamodule(cfg)
    module = instantiate(cfg.stage1.module)
    trainer = make_trainer(cfg, "stage1", 2, True, out)
    recorder = Recorder()
    trainer.callbacks.append(recorder)
    trainer.fit(module, datamodule=datamodule)
    pr_auc = trainer.validate(module, datamodule=datamodule, verbose=False)[0]["val/pr_auc"]
    weights = torch.cat([p.detach().flatten() for p in module.parameters()])
    rank = trainer.global_rank
    checksum = hashlib.sha1(weights.numpy().tobytes()).hexdigest()
    record = {"batches": recorder.batches, "checksum": checksum, "pr_auc": float(pr_auc)}
    (out / f"rank{rank}.json").write_text(json.dumps(record))
    if rank == 0:
        torch.save(module.frame_model.state_dict(), out / "weights.pt")


if __name__ == "__main__":
    main(Path(sys.argv[1]), Path(sys.argv[2]))

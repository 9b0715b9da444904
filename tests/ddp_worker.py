"""Run by tests/test_parallel.py: stage 1 of the real config on 2 CPU processes (``trainer=ddp``, gloo).

``python ddp_worker.py <out dir> <home dir> <experiment>`` (`EXPERIMENTS`). Lightning's DDP launcher runs this script
again for rank 1. Each rank writes ``rank<r>.json``: the frames of every training batch it saw, the checksums of its
weights when training starts (after `FrameModule.on_fit_start`) and at the end, and the validation PR-AUC; rank 0
also saves its final weights.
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

EXPERIMENTS = {
    "baseline_2d": ["experiment=baseline_2d", *SMALL_MODEL],
    # NetVLAD starts from k-means on training descriptors (FrameModule.on_fit_start): the same start on both ranks.
    "baseline_netvlad": ["experiment=baseline_netvlad", "model.frame_model.netvlad.num_clusters=4"],
}
TRAINER = [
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


def overrides(experiment: str) -> list[str]:
    """The experiment's config on the tiny synthetic data, without the trainer's DDP settings."""
    return [*EXPERIMENTS[experiment], "data=synthetic_tiny"]


def checksum(module: L.LightningModule) -> str:
    return hashlib.sha1(torch.cat([p.detach().flatten() for p in module.parameters()]).numpy().tobytes()).hexdigest()


class Recorder(L.Callback):
    def __init__(self) -> None:
        self.batches: list[list[int]] = []
        self.start = ""

    def on_train_start(self, trainer, module) -> None:
        self.start = checksum(module)

    def on_train_batch_start(self, trainer, module, batch, batch_idx) -> None:
        self.batches.append(sorted(batch.frame_key.tolist()))


def main(out: Path, home: Path, experiment: str) -> None:
    cfg = compose_config("train", [*overrides(experiment), *TRAINER], out, home)
    L.seed_everything(0)
    datamodule = make_datamodule(cfg)
    module = instantiate(cfg.stage1.module)
    trainer = make_trainer(cfg, "stage1", 2, True, out)
    recorder = Recorder()
    trainer.callbacks.append(recorder)
    trainer.fit(module, datamodule=datamodule)
    pr_auc = float(trainer.validate(module, datamodule=datamodule, verbose=False)[0]["val/pr_auc"])
    rank = trainer.global_rank
    record = {"batches": recorder.batches, "start": recorder.start, "checksum": checksum(module), "pr_auc": pr_auc}
    (out / f"rank{rank}.json").write_text(json.dumps(record))
    if rank == 0:
        torch.save(module.frame_model.state_dict(), out / "weights.pt")


if __name__ == "__main__":
    main(Path(sys.argv[1]), Path(sys.argv[2]), sys.argv[3])

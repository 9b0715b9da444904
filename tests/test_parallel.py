"""Data parallelism that parallelises: disjoint shares per process, one validation number, resumable order, sharded
extraction."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import lightning as L
import pytest
import torch
from conftest import compose_config
from hydra.utils import instantiate
from test_reliability_data import davis_layout
from torch.utils.data import DataLoader

from airobject_pyg.data.davis import DavisDataset
from airobject_pyg.data.tracks import VideoBatchSampler
from airobject_pyg.eval.protocol import ProtocolMetric, evaluate_descriptors
from airobject_pyg.features import FeatureCache
from airobject_pyg.features.cache import extract_share
from airobject_pyg.features.opencv import SIFT
from airobject_pyg.pipeline import make_datamodule

TESTS = Path(__file__).parent


@pytest.mark.parametrize("experiment", ["baseline_2d", "baseline_netvlad"])
def test_two_ddp_processes_train_disjoint_batches_to_the_same_weights(experiment, tmp_path, tiny_home):
    out = tmp_path / "ddp"
    out.mkdir()
    env = {**os.environ, "PYTHONPATH": str(TESTS), "OMP_NUM_THREADS": "1"}
    done = subprocess.run(
        [sys.executable, str(TESTS / "ddp_worker.py"), str(out), str(tiny_home), experiment],
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert done.returncode == 0, done.stderr[-4000:]
    ranks = [json.loads((out / f"rank{r}.json").read_text()) for r in (0, 1)]
    assert len(ranks[0]["batches"]) == len(ranks[1]["batches"]) == 6  # 2 epochs x limit_train_batches=3
    for epoch in range(2):
        seen = [{k for b in r["batches"][3 * epoch : 3 * epoch + 3] for k in b} for r in ranks]
        assert seen[0] and seen[1] and not seen[0] & seen[1], f"epoch {epoch}: the ranks share frames"
    assert ranks[0]["batches"][:3] != ranks[0]["batches"][3:]  # a new order each epoch
    assert ranks[0]["start"] == ranks[1]["start"]  # one start (NetVLAD: rank 0's k-means, broadcast)
    assert ranks[0]["checksum"] == ranks[1]["checksum"]  # gradients averaged: one model on both
    assert ranks[0]["pr_auc"] == ranks[1]["pr_auc"]

    # One process validating rank 0's final weights gets the number the two processes logged together.
    sys.path.insert(0, str(TESTS))
    from ddp_worker import overrides

    cfg = compose_config("train", overrides(experiment), tmp_path / "one", tiny_home)
    module = instantiate(cfg.stage1.module)
    module.frame_model.load_state_dict(torch.load(out / "weights.pt"))
    trainer = L.Trainer(logger=False, enable_progress_bar=False, enable_checkpointing=False)
    one = trainer.validate(module, datamodule=make_datamodule(cfg), verbose=False)[0]["val/pr_auc"]
    assert one == pytest.approx(ranks[0]["pr_auc"], abs=1e-6)


def test_sampler_shares_are_disjoint_and_equal():
    videos = [i // 7 for i in range(70)]
    full = VideoBatchSampler(videos, batch_size=4, seed=5, videos_per_batch=2)
    shares = [
        VideoBatchSampler(videos, batch_size=4, seed=5, videos_per_batch=2, num_replicas=3, rank=r) for r in range(3)
    ]
    everything = list(full)
    parts = [list(s) for s in shares]
    assert len({len(p) for p in parts}) == 1 and len(parts[0]) == len(everything) // 3
    assert sorted(b for p in parts for b in map(tuple, p)) == sorted(map(tuple, everything[: 3 * len(parts[0])]))
    with pytest.raises(ValueError, match="rank must be in"):
        VideoBatchSampler(videos, batch_size=4, num_replicas=2, rank=2)


class RecordBatches(L.LightningModule):
    def __init__(self) -> None:
        super().__init__()
        self.w = torch.nn.Parameter(torch.ones(1))
        self.seen: dict[int, list[list[int]]] = {}

    def training_step(self, batch, batch_idx):
        self.seen.setdefault(self.current_epoch, []).append(batch.tolist())
        return (self.w * batch.float()).sum()

    def configure_optimizers(self):
        return torch.optim.SGD(self.parameters(), lr=0.0)


def _loader() -> DataLoader:
    videos = [i // 5 for i in range(40)]
    return DataLoader(list(range(40)), batch_sampler=VideoBatchSampler(videos, batch_size=4, seed=3))


def _trainer(tmp_path: Path, epochs: int) -> L.Trainer:
    return L.Trainer(
        max_epochs=epochs,
        logger=False,
        enable_progress_bar=False,
        enable_checkpointing=False,
        default_root_dir=tmp_path,
    )


def test_a_resumed_run_continues_the_batch_order(tmp_path):
    whole = RecordBatches()
    _trainer(tmp_path, 3).fit(whole, _loader())
    assert whole.seen[1] != whole.seen[0]
    first = RecordBatches()
    trainer = _trainer(tmp_path, 1)
    trainer.fit(first, _loader())
    trainer.save_checkpoint(tmp_path / "epoch1.ckpt")
    resumed = RecordBatches()
    _trainer(tmp_path, 3).fit(resumed, _loader(), ckpt_path=tmp_path / "epoch1.ckpt")  # a new process's sampler
    assert first.seen[0] == whole.seen[0]
    assert resumed.seen == {1: whole.seen[1], 2: whole.seen[2]}


def test_extraction_shards_fill_one_cache_without_overlap(tmp_path, monkeypatch):
    root = davis_layout(tmp_path / "davis", videos=("v0", "v1", "v2", "v3", "v4"), frames=2)
    dataset = DavisDataset(root)
    done = []
    for shard in range(2):
        cache = FeatureCache.for_dataset(tmp_path / "cache", SIFT(), "davis", dataset)
        stats = cache.extract(dataset, progress=False, shard=shard, num_shards=2)
        done.append({p.stem for p in cache.directory.glob("*.npz")} - set().union(*done))
        assert stats.videos == len(done[-1]) and stats.cached == 0
    assert done == [{"v0", "v2", "v4"}, {"v1", "v3"}]
    assert extract_share() == (0, 1)
    monkeypatch.setenv("WORLD_SIZE", "4")
    monkeypatch.setenv("RANK", "3")
    assert extract_share() == (3, 4) and extract_share(1, 2) == (1, 2)
    with pytest.raises(ValueError, match="shard must be in"):
        extract_share(2, 2)


def test_protocol_metric_gathers_to_the_one_call_number():
    gen = torch.Generator().manual_seed(0)
    desc = torch.nn.functional.normalize(torch.randn(60, 8, generator=gen), dim=1)
    obj, video = torch.randint(0, 6, (60,), generator=gen), torch.randint(0, 3, (60,), generator=gen)
    side = torch.arange(60) % 2
    whole = evaluate_descriptors(
        desc[side == 0],
        obj[side == 0],
        video[side == 0],
        desc[side == 1],
        obj[side == 1],
        video[side == 1],
        "cross_video",
    )
    metric = ProtocolMetric("cross_video")
    for part in torch.arange(60).split(7):  # batches that cut across queries and their references
        metric.update(desc[part], obj[part], video[part], side[part])
    assert metric.compute() == whole
    with pytest.raises(ValueError, match="no items"):
        ProtocolMetric().compute()

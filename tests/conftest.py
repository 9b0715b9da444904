"""Shared fixtures: composed configs of the package's Hydra apps, the real data beside the repository."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
import torch.nn.functional as F
from hydra import compose, initialize_config_dir
from omegaconf import DictConfig

from airobject_pyg import train
from airobject_pyg.config import CONFIG_DIR as CONF_DIR  # and the resolvers the configs use
from airobject_pyg.nn.temporal import FrameStats
from airobject_pyg.tracking import FrameObservation

SHARED_DATA = Path(__file__).resolve().parents[2] / "shared" / "data"

# A model small enough for many fast runs on 2 cores; the paper's dimensions are the config defaults.
SMALL_MODEL = ["model.encoder.d_o=64", "model.encoder.hidden=32"]
# The real recipe's semantic features, small: the smallest network (EfficientNet-Lite0), its stride-8 map only (40
# channels), no SIFT part; the crop embedding keeps its 1280 dims, so the floor residual needs d_o >= 40 + 1280.
SMALL_SEMANTIC = [
    "features.backend.cnn.variant=efficientnet-lite0",
    "features.crops.cnn.variant=efficientnet-lite0",
    "features.crops.size=64",
    "features.backend.strides=[8]",
    "features.backend.local=false",
    "features.dim=40",
    "model.encoder.d_o=1344",
    "model.encoder.hidden=32",
]


def shared_data() -> Path:
    """The real DAVIS samples (../shared/data), or a skip that says why."""
    if not (SHARED_DATA / "davis2017_multi").is_dir():
        pytest.skip(f"real data not found at {SHARED_DATA} (../shared/data beside the repository)")
    return SHARED_DATA


def compose_config(name: str, overrides: list[str], run_dir: Path, home: Path) -> DictConfig:
    """Compose ``conf/<name>.yaml`` as the command line would; data and caches under ``home``, outputs in
    ``run_dir``."""
    paths = [
        f"paths.root_dir={home}",
        f"paths.output_dir={run_dir}",
        f"paths.shared_data={SHARED_DATA}",
        "print_config=false",
    ]
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        return compose(config_name=name, overrides=paths + overrides)


@pytest.fixture(scope="session")
def tiny_home(tmp_path_factory) -> Path:
    """One data and feature cache for the session: the tiny synthetic set is generated and extracted once."""
    return tmp_path_factory.mktemp("airobject_home")


@pytest.fixture(scope="session")
def checkpoint(tmp_path_factory, tiny_home) -> Path:
    """A tiny AirObject (TCN) stage-2 checkpoint, trained once for the tracking tests (its stage-1 checkpoint is
    ``checkpoints/stage1/last.ckpt`` of the same run)."""
    run = tmp_path_factory.mktemp("track_ckpt")
    overrides = ["experiment=ablation_tcn", "data=synthetic_tiny", *SMALL_MODEL, "stage1.max_epochs=1"]
    train.main(compose_config("train", [*overrides, "stage2.max_epochs=1"], run, tiny_home))
    return run / "checkpoints" / "stage2" / "last.ckpt"


class UnitDescriber:
    """A stand-in describer for tracker tests: an object's descriptor is its last observed vector."""

    window = 1
    method = "single_frame"

    def usable(self, obs):
        return obs is not None and obs.descriptor is not None

    def add(self, state, obs):
        state.last_descriptor = obs.descriptor
        state.frames += 1

    def describe(self, states):
        return torch.stack([s.last_descriptor for s in states])


def unit_observation(vector) -> FrameObservation:
    """A tracker observation whose only content is one unit descriptor (for `UnitDescriber`)."""
    descriptor = F.normalize(torch.tensor(vector).float(), dim=0)
    return FrameObservation(None, FrameStats(None, torch.ones(1, dtype=torch.long), descriptor[None]))

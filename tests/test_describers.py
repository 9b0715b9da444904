"""One way from a checkpoint to a describer (`airobject_pyg.pipeline.load_describer`): every entry point builds its
describer through it, and the ``bf16`` and ``device`` settings reach the networks."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from conftest import compose_config
from test_encoder import delaunay_graph
from test_reliability_data import davis_layout

from airobject_pyg import evaluate, memory, pipeline, track, track_eval
from airobject_pyg.inference import DESCRIPTOR_METHODS, METHODS, Describer
from airobject_pyg.pipeline import load_describer
from airobject_pyg.sequence import collate, make_sequence
from airobject_pyg.tracking import StreamingDescriber, factory


class Built(Exception):
    """Raised by the spy once the entry point has its describer: the rest of the run is not needed here."""


def networks(describer) -> list[torch.nn.Module]:
    return [m for m in (describer.frame_model, describer.temporal) if m is not None]


@pytest.mark.parametrize("method", [None, "temporal", "single_frame", "mean_of_frames"])
def test_load_describer_moves_the_networks_and_sets_bf16(checkpoint, method):
    """``device`` moves every network of the describer (the meta device: no memory, no CUDA needed), ``bf16`` is
    the describer's mode; the frame model is the fast inference copy."""
    loaded = load_describer(checkpoint, method, device="meta", bf16=True)
    expected = Describer if method is None else StreamingDescriber
    assert type(loaded.describer) is expected and loaded.describer.bf16 is True
    assert type(loaded.describer.frame_model.encoder).__name__ == "InferenceGraphEncoder"  # the fast copy
    params = [p for net in networks(loaded.describer) for p in net.parameters()]
    assert params and all(p.device.type == "meta" for p in params)
    assert loaded.features["dim"] and loaded.graph
    with pytest.raises(ValueError, match="method must be None"):
        load_describer(checkpoint, "iou")


def test_the_method_registry_is_the_one_every_reader_uses():
    from airobject_pyg import checks
    from airobject_pyg.tracking import streaming, tracker

    assert (*DESCRIPTOR_METHODS, "iou") == METHODS
    assert checks.METHODS is METHODS and tracker.METHODS is METHODS
    assert streaming.DESCRIPTOR_METHODS is DESCRIPTOR_METHODS and factory.MODEL_METHODS is track_eval.MODEL_METHODS


def entry_point_config(name: str, checkpoint, tmp_path, home, setting: str):
    """The entry point ``name``'s config on the tiny checkpoint with ``setting`` (``bf16=true`` or ``device=cpu``)."""
    if name == "evaluate":
        return compose_config("evaluate", [f"checkpoint={checkpoint}", "data=synthetic_tiny", setting], tmp_path, home)
    root = davis_layout(tmp_path / "davis", videos=("v",), frames=3, objects=2)
    video, masks = root / "JPEGImages" / "v", root / "Annotations" / "v"
    common = [f"checkpoint={checkpoint}", setting]
    if name == "track":
        return compose_config("track", [f"video={video}", f"masks={masks}", *common], tmp_path / "run", home)
    if name == "memory":
        build = ["command=build", f"video={video}", f"masks={masks}", f"memory={tmp_path / 'm.npz'}"]
        return compose_config("memory", [*build, *common], tmp_path / "run", home)
    sets = [
        "~val.mots",
        "~val.davis16",
        "~test.davis",
        f"+val.v={{_target_:airobject_pyg.data.davis.DavisDataset,root:'{root}'}}",
    ]
    return compose_config("track_eval", [*sets, "methods=[temporal]", *common], tmp_path / "run", home)


@pytest.mark.parametrize("setting", ["bf16=true", "device=cpu"])
@pytest.mark.parametrize("name", ["evaluate", "track", "memory", "track_eval"])
def test_every_entry_point_builds_its_describer_through_load_describer(
    name, setting, checkpoint, tmp_path, tiny_home, monkeypatch
):
    """Each entry point calls `load_describer` with its config's ``bf16`` and ``device``; the describer it gets runs
    the frame model under bf16 autocast exactly when ``bf16=true``, on the config's device."""
    calls = []

    def spy(*args, **kwargs):
        loaded = load_describer(*args, **kwargs)
        calls.append((kwargs, loaded.describer, loaded.features["dim"]))
        raise Built

    monkeypatch.setattr(pipeline, "load_describer", spy)
    monkeypatch.setattr(evaluate, "load_describer", spy)
    monkeypatch.setattr(factory, "load_describer", spy)
    cfg = entry_point_config(name, checkpoint, tmp_path, tiny_home, setting)
    with pytest.raises(Built):
        {"evaluate": evaluate, "track": track, "memory": memory, "track_eval": track_eval}[name].main(cfg)
    ((kwargs, describer, d_p),) = calls
    bf16 = setting == "bf16=true"
    assert kwargs["bf16"] is bf16 and kwargs["device"] == "cpu" and describer.bf16 is bf16
    assert all(p.device == torch.device(cfg.device) for net in networks(describer) for p in net.parameters())
    seen = []
    hook = describer.frame_model.register_forward_pre_hook(
        lambda module, args: seen.append((torch.is_autocast_enabled("cpu"), args[0].x.device))
    )
    graphs = [delaunay_graph(np.random.default_rng(0), 12, d_p=d_p)]
    if isinstance(describer, StreamingDescriber):
        describer.observe(graphs)
    else:
        batch = collate([make_sequence(graphs, obj=0, video=0)])
        batch.side = torch.zeros(1, dtype=torch.long)
        describer(batch)
    hook.remove()
    assert seen == [(bf16, torch.device(cfg.device))]

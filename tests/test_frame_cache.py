"""Stage 2 from cached stage-1 features equals stage 2 through the frozen encoder: outputs, loss and gradients; so do
the evaluation descriptors read from a frame cache, at every sequence length; the cache on disk is keyed by content.
The encoders that read every node read a node cache: exactly equal in float32, to float16 rounding as stored."""

from __future__ import annotations

import csv

import pytest
import torch
from conftest import SMALL_MODEL, compose_config
from hydra.utils import instantiate
from torch_geometric.data import Data
from torch_geometric.utils import scatter

from airobject_pyg.lightning import frame_cache
from airobject_pyg.lightning.frame_cache import (
    FrameFeatureCache,
    NodeFeatureCache,
    cached_describer,
    frame_outputs,
    module_digest,
    tracks_digest,
)
from airobject_pyg.lightning.modules import SequenceModule
from airobject_pyg.nn.losses import matching_loss
from airobject_pyg.nn.node_features import NodeFeatures
from airobject_pyg.nn.temporal import SLP, TCN, ConcatSLPSeqNet, FrameSeqNet, MeanOfFrames
from airobject_pyg.pipeline import fit_stage2, make_datamodule, resolved
from airobject_pyg.pipeline.evaluation import evaluate_negatives
from airobject_pyg.sequence import collate, frame_to_sequence, make_sequence


@pytest.mark.parametrize("temporal", ["tcn", "tcn_of_frames", "slp", "mean_of_frames", "seqnet", "concat_slp_seqnet"])
def test_cached_stage2_equals_uncached_stage2_on_real_batches(temporal, tmp_path, tiny_home):
    # seqnet: the SeqNet baseline's model, NetVLAD frames (no node features) and SeqNet over their descriptors.
    model = {
        "seqnet": ["model=seqnet"],
        "tcn_of_frames": ["model=airobject_real", *SMALL_MODEL],
    }.get(temporal, [f"model/temporal={temporal}", *SMALL_MODEL])
    overrides = ["data=synthetic_tiny", *model]
    cfg = compose_config("train", overrides, tmp_path, tiny_home)
    dm = make_datamodule(cfg)
    dm.prepare_data()
    dm = dm.sampling("sequences")
    torch.manual_seed(0)
    module = instantiate(cfg.stage2.module, cached_features=True)
    module.train()  # the temporal encoder trains; the frame model stays in eval mode
    module.frame_cache = FrameFeatureCache.build(module.frame_model, dm.load_tracks("train"), batch_size=7)
    for batch in list(dm.train_dataloader())[:3]:
        # The cache rows of the batch's frames are the frozen frame model's outputs on those frames.
        out = module.frame_model(batch)
        frames = int(batch.num_frames.sum())
        rows = module.frame_cache.sums[batch.frame_key]
        if out.nodes is None:
            assert rows.shape == (frames, 0)
        else:
            torch.testing.assert_close(
                rows, scatter(out.nodes.x_s, batch.frame, dim=0, dim_size=frames), atol=1e-5, rtol=1e-4
            )
        assert torch.equal(module.frame_cache.counts[batch.frame_key], torch.bincount(batch.frame, minlength=frames))
        torch.testing.assert_close(
            module.frame_cache.descriptors[batch.frame_key], out.descriptors, atol=1e-6, rtol=1e-5
        )
        # And so are the descriptors and the loss of the step.
        cached, direct = module.cached_forward(batch), module(batch)
        torch.testing.assert_close(cached, direct, atol=1e-6, rtol=1e-5)
        kwargs = {"margin": 0.2, "hardest_negative": True, "groups": batch.video}
        torch.testing.assert_close(
            matching_loss(cached, batch.obj, **kwargs), matching_loss(direct, batch.obj, **kwargs), atol=1e-5, rtol=1e-4
        )


def seqnet_over_frames(d_o: int) -> FrameSeqNet:
    """SeqNet over ``d_o``-wide frame descriptors (NetVLAD of 3 clusters of ``d_o / 3``-wide keypoints)."""
    return FrameSeqNet(d_p=d_o // 3, num_clusters=3, out_dim=10)


def tcn_of_frames(d_o: int) -> TCN:
    return TCN(d_o, normalize_frames=True)


def slp_and_seqnet(d_o: int) -> ConcatSLPSeqNet:
    return ConcatSLPSeqNet(d_o, seqnet_dim=10)


@pytest.mark.parametrize("encoder", [TCN, tcn_of_frames, SLP, MeanOfFrames, seqnet_over_frames, slp_and_seqnet])
def test_from_frame_sums_equals_forward_with_its_gradients(encoder):
    # Random, well-spread node features (an untrained encoder's are nearly parallel, which hides little).
    g = torch.Generator().manual_seed(0)
    graphs = [
        [Data(x=torch.zeros(n, 4), pos=torch.zeros(n, 2), edge_index=torch.zeros(2, 0, dtype=torch.long)) for n in ns]
        for ns in ([3, 5, 2], [4], [6, 1, 2, 3])
    ]
    batch = collate([make_sequence(frames, obj=i, video=0) for i, frames in enumerate(graphs)])
    d_o = 12
    x_s = torch.rand(batch.num_nodes, d_o, generator=g)
    feats = NodeFeatures(x_s=x_s, x_l=torch.rand(batch.num_nodes, d_o, generator=g))
    frames = int(batch.num_frames.sum())
    frame_desc = torch.nn.functional.normalize(torch.randn(frames, d_o, generator=g), dim=1)
    torch.manual_seed(1)
    model = encoder(d_o)
    labels = torch.tensor([0, 1, 0])
    sums = scatter(x_s, batch.frame, dim=0, dim_size=frames)
    counts = torch.bincount(batch.frame, minlength=frames)
    outputs, grads = [], []
    for desc in (
        model(feats, batch, frame_desc),
        model.from_frame_sums(sums, counts, frame_desc, frame_to_sequence(batch), batch.num_graphs),
    ):
        outputs.append(desc)
        params = list(model.parameters())
        loss = matching_loss(desc, labels, margin=0.2, reduction="sum", hardest_negative=False)
        grads.append(torch.autograd.grad(loss, params) if params else ())
    torch.testing.assert_close(outputs[0], outputs[1])
    assert (outputs[0] @ outputs[0].T).min() < 0.99
    for a, b in zip(*grads):
        assert a.abs().max() > 0
        torch.testing.assert_close(a, b)


NODE_READERS = ["attention_tcn", "gat", "unique_features"]
"""The temporal encoders that read every node (no per-frame statistics): they read a `NodeFeatureCache`."""

# float16 storage of the node features: descriptors within this of the frame model's (unit rows).
FP16 = {"atol": 5e-3, "rtol": 0.0}
EXACT = {"atol": 1e-6, "rtol": 1e-5}


@pytest.mark.parametrize("temporal", NODE_READERS)
@pytest.mark.parametrize("dtype", [torch.float32, torch.float16])
def test_stage2_of_an_encoder_that_reads_every_node_from_its_node_cache(
    temporal, dtype, tmp_path, tiny_home, monkeypatch
):
    monkeypatch.setattr(frame_cache, "NODE_DTYPE", dtype)
    cfg = compose_config(
        "train", ["data=synthetic_tiny", f"model/temporal={temporal}", *SMALL_MODEL], tmp_path, tiny_home
    )
    dm = make_datamodule(cfg)
    dm.prepare_data()
    dm = dm.sampling("sequences")
    torch.manual_seed(0)
    module = instantiate(cfg.stage2.module, cached_features=True)
    module.train()
    module.frame_cache = frame_outputs(module.frame_model, module.temporal, dm.load_tracks("train"), None)
    assert isinstance(module.frame_cache, NodeFeatureCache)
    assert (module.frame_cache.x_l is not None) == (temporal != "attention_tcn")  # x_l only where it is read
    assert module.frame_cache.x_s.dtype == dtype
    tolerance = EXACT if dtype == torch.float32 else FP16
    for batch in list(dm.train_dataloader())[:3]:
        out = module.frame_model(batch)
        nodes, descriptors = module.frame_cache.outputs(batch.frame_key)
        # The batch's nodes, frame by frame in its order, each frame's in its graph's order.
        torch.testing.assert_close(nodes.x_s, out.nodes.x_s, **tolerance)
        if temporal != "attention_tcn":
            torch.testing.assert_close(nodes.x_l, out.nodes.x_l, **tolerance)
        torch.testing.assert_close(descriptors, out.descriptors, **EXACT)
        cached, direct = module.cached_forward(batch), module(batch)
        torch.testing.assert_close(cached, direct, **tolerance)
        # The same gradients of the temporal encoder's weights (float32 rows: equal; float16: close).
        grads = []
        for desc in (module.cached_forward(batch), module(batch)):
            loss = matching_loss(desc, batch.obj, margin=0.2, reduction="sum", hardest_negative=False)
            params = [p for p in module.temporal.parameters() if p.requires_grad]
            grads.append(torch.autograd.grad(loss, params, allow_unused=True))
        for a, b in zip(*grads):
            if a is not None or b is not None:
                torch.testing.assert_close(
                    a, b, atol=10 * tolerance["atol"], rtol=0.05 if dtype == torch.float16 else 1e-4
                )


def test_node_cache_rows_are_a_known_gather():
    """Frames of 2, 0 and 3 nodes; rows [2, 0, 2]: the nodes of frame 2, then 0, then 2 again."""
    x_s = torch.arange(10.0).reshape(5, 2)
    cache = NodeFeatureCache(x_s, None, torch.tensor([0, 2, 2, 5]), torch.eye(3))
    nodes, descriptors = cache.outputs(torch.tensor([2, 0, 2]))
    assert nodes.x_s.tolist() == [[4, 5], [6, 7], [8, 9], [0, 1], [2, 3], [4, 5], [6, 7], [8, 9]]
    assert nodes.x_l is None and descriptors.tolist() == [[0, 0, 1], [1, 0, 0], [0, 0, 1]]
    assert cache.outputs(torch.tensor([1]))[0].x_s.shape == (0, 2) and len(cache) == 3


def test_the_cache_needs_a_frozen_frame_model(tmp_path, tiny_home):
    cfg = compose_config("train", ["data=synthetic_tiny", *SMALL_MODEL], tmp_path, tiny_home)
    dm = make_datamodule(cfg)
    dm.prepare_data()
    module = SequenceModule(frame_model=resolved(cfg.model.frame_model), temporal=resolved(cfg.model.temporal))
    with pytest.raises(ValueError, match="eval mode"):
        FrameFeatureCache.build(module.frame_model.train(), dm.load_tracks("train"))


def describers(cfg, tracks, cache_dir):
    """A stage-2 module's describer over its frame model, and the same describer over a frame cache of ``tracks``."""
    torch.manual_seed(0)
    module = instantiate(cfg.stage2.module).eval()
    return module.describer, cached_describer(module.describer, tracks, cache_dir)


@pytest.mark.parametrize(
    "model",
    [
        SMALL_MODEL,
        ["model/temporal=slp", *SMALL_MODEL],
        ["model=seqnet"],
        ["model/temporal=concat_slp_seqnet", *SMALL_MODEL],
        *[[f"model/temporal={t}", *SMALL_MODEL] for t in NODE_READERS],
    ],
)
def test_the_cached_describer_equals_the_frame_model_at_every_sequence_length(model, tmp_path, tiny_home):
    reads_nodes = any(f"model/temporal={t}" in model for t in NODE_READERS)
    tolerance = FP16 if reads_nodes else {"atol": 1e-5, "rtol": 1e-4}
    cfg = compose_config("train", ["data=synthetic_tiny", *model], tmp_path, tiny_home)
    dm = make_datamodule(cfg)
    dm.prepare_data()
    direct, cached = describers(cfg, dm.load_tracks("val"), tmp_path / "frames")
    assert cached.frame_cache is not None and direct.frame_cache is None
    assert isinstance(cached.frame_cache, NodeFeatureCache) == reads_nodes
    for seq_len in (1, 2, None):
        expected = direct.run(dm.eval_dataloader("val", seq_len))
        found = cached.run(dm.eval_dataloader("val", seq_len))
        assert set(found) == set(expected) and len(expected) >= 3  # frame, floor, temporal (and mean)
        for name, d in expected.items():
            torch.testing.assert_close(found[name].desc, d.desc, **tolerance, msg=f"{name} at {seq_len}")
            for key in ("obj", "video", "side"):
                assert torch.equal(getattr(found[name], key), getattr(d, key))


def test_an_encoder_that_reads_every_node_refuses_per_frame_statistics(tmp_path, tiny_home):
    cfg = compose_config(
        "train", ["data=synthetic_tiny", *SMALL_MODEL, "model/temporal=attention_tcn"], tmp_path, tiny_home
    )
    dm = make_datamodule(cfg)
    dm.prepare_data()
    direct, cached = describers(cfg, dm.load_tracks("val"), tmp_path / "frames")
    assert isinstance(cached.frame_cache, NodeFeatureCache) and [p.name for p in tmp_path.glob("frames/*")] == [
        f"{module_digest(direct.frame_model)}-{tracks_digest(dm.load_tracks('val'))}-fp32-nodes-v1.pt"
    ]
    with pytest.raises(ValueError, match="reads every node: its describer needs a NodeFeatureCache"):
        direct.with_frame_cache(FrameFeatureCache(torch.zeros(1, 0), torch.ones(1), torch.zeros(1, 4)))


def test_frame_outputs_kept_on_disk_are_read_back_and_keyed_by_weights_and_tracks(
    tmp_path, tiny_home, monkeypatch, caplog
):
    cfg = compose_config("train", ["data=synthetic_tiny", *SMALL_MODEL], tmp_path, tiny_home)
    dm = make_datamodule(cfg)
    dm.prepare_data()
    tracks = dm.load_tracks("val")
    module = instantiate(cfg.stage2.module).eval()
    folder = tmp_path / "frames"
    built = FrameFeatureCache.load_or_build(module.frame_model, tracks, folder)
    (kept,) = folder.glob("*.pt")
    # Read back, not computed: the model is not run.
    with monkeypatch.context() as patch:
        patch.setattr(FrameFeatureCache, "build", classmethod(lambda *a, **k: pytest.fail("built again")))
        again = FrameFeatureCache.load_or_build(module.frame_model, tracks, folder)
    for key in ("sums", "counts", "descriptors"):
        assert torch.equal(getattr(again, key), getattr(built, key))
    # One node file serves both kinds of node readers, whichever asks first: here one without locations.
    only_x_s = NodeFeatureCache.load_or_build(module.frame_model, tracks, folder)
    with monkeypatch.context() as patch:
        patch.setattr(NodeFeatureCache, "build", classmethod(lambda *a, **k: pytest.fail("built again")))
        nodes = NodeFeatureCache.load_or_build(module.frame_model, tracks, folder, locations=True)
        nodes_again = NodeFeatureCache.load_or_build(module.frame_model, tracks, folder, locations=True)
    assert len(list(folder.glob("*-nodes-*.pt"))) == 1
    for key in ("x_s", "x_l", "offsets", "descriptors"):
        assert torch.equal(getattr(nodes_again, key), getattr(nodes, key))
    assert only_x_s.x_l is None and torch.equal(only_x_s.x_s, nodes.x_s)
    direct = NodeFeatureCache.build(module.frame_model, tracks)
    assert torch.equal(direct.x_l, nodes.x_l) and torch.equal(direct.offsets, nodes.offsets)
    # A node file kept without x_l (an earlier version kept it only for the encoders that read it) is built again
    # for an encoder that reads x_l, not read as a cache without locations.
    (node_file,) = folder.glob("*-nodes-*.pt")
    old = node_file.with_suffix(".old")  # written aside, then moved: the caches above map the file's pages
    torch.save({**torch.load(node_file, weights_only=True), "x_l": None}, old)
    old.replace(node_file)
    with caplog.at_level("WARNING"):
        rebuilt = NodeFeatureCache.load_or_build(module.frame_model, tracks, folder, locations=True)
    assert "holds no x_l" in caplog.text and torch.equal(rebuilt.x_l, nodes.x_l)
    caplog.clear()
    node_file.unlink()
    # Other weights, or other frames, are another key.
    weights = {k: v.clone() for k, v in module.frame_model.state_dict().items()}
    with torch.no_grad():
        next(module.frame_model.parameters()).add_(0.1)
    FrameFeatureCache.load_or_build(module.frame_model, tracks, folder)
    assert len(list(folder.glob("*.pt"))) == 2
    x = tracks[0].graphs[0].x
    tracks[0].graphs[0].x = x + 1.0
    assert tracks_digest(tracks) not in kept.name
    FrameFeatureCache.load_or_build(module.frame_model, tracks, folder)
    assert len(list(folder.glob("*.pt"))) == 3
    # A truncated file is built again (with a warning), not read as numbers.
    kept.write_bytes(kept.read_bytes()[:100])
    tracks[0].graphs[0].x = x
    module.frame_model.load_state_dict(weights)
    assert module_digest(module.frame_model) in kept.name
    with caplog.at_level("WARNING"):
        rebuilt = FrameFeatureCache.load_or_build(module.frame_model, tracks, folder)
    assert "cannot be read" in caplog.text
    torch.testing.assert_close(rebuilt.descriptors, built.descriptors)


def test_stage2_runs_the_frame_model_once_per_split_over_its_validation_passes(tmp_path, tiny_home, monkeypatch):
    cfg = compose_config(
        "train",
        ["data=synthetic_tiny", *SMALL_MODEL, "stage1.max_epochs=1", "stage2.max_epochs=2", "stage2.module.lr=1e-3"],
        tmp_path,
        tiny_home,
    )
    dm = make_datamodule(cfg)
    dm.prepare_data()
    calls = []
    original = FrameFeatureCache.build.__func__

    def counted(cls, frame_model, tracks, *args, **kwargs):
        calls.append(sum(len(t.graphs) for t in tracks))
        return original(cls, frame_model, tracks, *args, **kwargs)

    monkeypatch.setattr(FrameFeatureCache, "build", classmethod(counted))
    stage1 = instantiate(cfg.stage1.module)
    cfg.stage2.module.cached_features = True
    module = fit_stage2(cfg, dm, stage1, tmp_path)
    frames = {split: sum(len(t.graphs) for t in dm.load_tracks(split)) for split in ("train", "val")}
    assert sorted(calls) == sorted(frames.values())  # once for training, once for 3 validation passes
    # The epoch kept (the best logged validation score) scores the same through the frame model.
    with (tmp_path / "logs" / "stage2" / "metrics.csv").open() as handle:
        logged = [float(r["val/pr_auc"]) for r in csv.DictReader(handle) if r.get("val/pr_auc")]
    assert len(logged) == 2
    direct = module.eval().describer.run(dm.eval_dataloader("val"))
    assert direct[module.main_method].score(module.negatives)["pr_auc"] == pytest.approx(max(logged), abs=1e-5)
    # The evaluation runs the fused inference copy of the frame model, whose key is its source's: it reads the
    # validation outputs stage 2 kept instead of running the frame model again.
    assert module_digest(module.frame_model.for_inference()) == module_digest(module.frame_model)
    cfg.eval.seq_len = None
    scores = evaluate_negatives(cfg, dm, module, [module.negatives], split="val")
    assert sorted(calls) == sorted(frames.values())
    found = scores[module.negatives][module.main_method]["pr_auc"]
    assert found == pytest.approx(max(logged), abs=1e-5)


def test_validation_with_another_datamodule_reads_that_datamodules_frames(tmp_path, tiny_home):
    cfg = compose_config("train", ["data=synthetic_tiny", *SMALL_MODEL], tmp_path, tiny_home)
    module = instantiate(cfg.stage2.module, cached_features=True).eval()
    first, other = make_datamodule(cfg), make_datamodule(cfg)
    first.prepare_data()
    for dm in (first, other):
        module.trainer = type("T", (), {"datamodule": dm})()  # the hook reads trainer.datamodule only
        describer = module.validation_describer()
        assert describer.frame_cache is not None and module._val_describer[0] is dm.load_tracks("val")
    assert module.validation_describer() is describer  # the same datamodule: built once

"""Stage 2 from cached stage-1 features equals stage 2 through the frozen encoder: outputs, loss and gradients."""

from __future__ import annotations

import pytest
import torch
from conftest import SMALL_MODEL, compose_config
from hydra.utils import instantiate
from torch_geometric.data import Data
from torch_geometric.utils import scatter

from airobject_pyg.lightning.frame_cache import FrameFeatureCache
from airobject_pyg.lightning.modules import SequenceModule
from airobject_pyg.nn.losses import matching_loss
from airobject_pyg.nn.node_features import NodeFeatures
from airobject_pyg.nn.temporal import SLP, TCN, ConcatSLPSeqNet, FrameSeqNet, MeanOfFrames
from airobject_pyg.pipeline import make_datamodule, resolved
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


def test_encoders_that_cannot_pool_per_frame_refuse_the_cache(tmp_path, tiny_home):
    cfg = compose_config(
        "train", ["data=synthetic_tiny", "model/temporal=attention_tcn", *SMALL_MODEL], tmp_path, tiny_home
    )
    with pytest.raises(ValueError, match="cached_features needs a temporal encoder"):
        SequenceModule(
            frame_model=resolved(cfg.model.frame_model), temporal=resolved(cfg.model.temporal), cached_features=True
        )


def test_the_cache_needs_a_frozen_frame_model(tmp_path, tiny_home):
    cfg = compose_config("train", ["data=synthetic_tiny", *SMALL_MODEL], tmp_path, tiny_home)
    dm = make_datamodule(cfg)
    dm.prepare_data()
    module = SequenceModule(frame_model=resolved(cfg.model.frame_model), temporal=resolved(cfg.model.temporal))
    with pytest.raises(ValueError, match="eval mode"):
        FrameFeatureCache.build(module.frame_model.train(), dm.load_tracks("train"))

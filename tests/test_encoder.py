"""GraphEncoder: batching, node order, determinism, bf16, the graph-layer configs and the plugin promise."""

from __future__ import annotations

from functools import partial
from pathlib import Path

import numpy as np
import pytest
import torch
import torch.nn.functional as F
from hydra import compose, initialize_config_dir
from hydra.utils import instantiate
from scipy.spatial import Delaunay
from torch import Tensor, nn
from torch_geometric.data import Data
from torch_geometric.nn import GATConv, GATv2Conv, MessagePassing
from torch_geometric.utils import scatter, to_undirected

import airobject_pyg
from airobject_pyg.nn.encoder import GraphAttentionLayer, GraphEncoder, NodeEncoder, inference_autocast
from airobject_pyg.nn.inference_encoder import FusedGATMerge, InferenceGraphEncoder
from airobject_pyg.sequence import collate, make_sequence, total_frames

CONF = Path(airobject_pyg.__file__).resolve().parent / "conf"
D_P = 8
SMALL = {"d_m": 16, "d_o": 32, "hidden": 16}


def delaunay_graph(rng: np.random.Generator, n: int, d_p: int = D_P) -> Data:
    """A frame graph: ``n`` random points in [-1, 1]^2, unit descriptors, scipy Delaunay edges."""
    pos = rng.uniform(-1, 1, (n, 2)).astype(np.float32)
    desc = rng.normal(size=(n, d_p)).astype(np.float32)
    desc /= np.linalg.norm(desc, axis=1, keepdims=True)
    simplices = torch.from_numpy(Delaunay(pos).simplices).long()
    edges = torch.cat([simplices[:, [0, 1]], simplices[:, [1, 2]], simplices[:, [2, 0]]]).t()
    return Data(x=torch.from_numpy(desc), pos=torch.from_numpy(pos), edge_index=to_undirected(edges, num_nodes=n))


def make_sequences(seed: int = 0, frames=(1, 3, 2), sizes=(5, 30)) -> list:
    rng = np.random.default_rng(seed)
    return [
        make_sequence([delaunay_graph(rng, int(rng.integers(*sizes))) for _ in range(f)], obj=i, video=0)
        for i, f in enumerate(frames)
    ]


def small_encoder(seed: int = 0, **kwargs) -> GraphEncoder:
    torch.manual_seed(seed)
    return GraphEncoder(D_P, **{**SMALL, **kwargs})


def warm_up(model: GraphEncoder, seed: int = 1) -> GraphEncoder:
    """A few training-mode passes so that BatchNorm's running statistics are not the identity."""
    model.train()
    with torch.no_grad():
        for s in range(3):
            model(collate(make_sequences(seed + s)))
    return model.eval()


class MyConv(MessagePassing):
    """A user's own graph layer: mean of the neighbours' projections plus a root projection."""

    def __init__(self, in_channels: int, out_channels: int) -> None:
        super().__init__(aggr="mean")
        self.lin = nn.Linear(in_channels, out_channels)
        self.root = nn.Linear(in_channels, out_channels)

    def reset_parameters(self) -> None:
        self.lin.reset_parameters()
        self.root.reset_parameters()

    def forward(self, x: Tensor, edge_index: Tensor) -> Tensor:
        return self.propagate(edge_index, x=self.lin(x)) + self.root(x)


def compose_encoder(*overrides: str, d_p: int = D_P):
    with initialize_config_dir(str(CONF), version_base="1.3"):
        return compose(overrides=["+model/encoder=default", f"+features.dim={d_p}", *overrides])


def test_output_shapes_and_types():
    batch = collate(make_sequences())
    out = small_encoder()(batch)
    assert out.x_s.shape == out.x_l.shape == (batch.num_nodes, SMALL["d_o"])
    assert out.x_s.dtype == out.x_l.dtype == torch.float32
    assert (out.x_l >= 0).all()


def test_node_encoder_concatenates_descriptor_and_unit_position_code():
    torch.manual_seed(0)
    enc = NodeEncoder(D_P, 16).eval()
    desc, pos = torch.randn(7, D_P), torch.rand(7, 2) * 2 - 1
    x = enc(desc, pos)
    assert x.shape == (7, D_P + 16) and enc.out_channels == D_P + 16
    torch.testing.assert_close(x[:, :D_P], desc / desc.norm(dim=-1, keepdim=True))
    torch.testing.assert_close(x[:, D_P:].norm(dim=-1), torch.ones(7))
    raw = NodeEncoder(D_P, 16, normalize_descriptors=False).eval()(desc, pos)
    assert torch.equal(raw[:, :D_P], desc)


def test_default_layer_is_four_head_gat():
    layer = GraphAttentionLayer(24, hidden=16)
    assert isinstance(layer.conv, GATConv)
    assert (layer.conv.heads, layer.conv.concat, layer.conv.negative_slope) == (4, True, 0.2)
    assert layer.conv_channels == 64 and layer.merge.in_features == 64 and layer.merge.out_features == 16


def test_batched_equals_each_sequence_alone():
    sequences = make_sequences(frames=(1, 4, 2, 3))
    model = warm_up(small_encoder())
    with torch.no_grad():
        batched = model(collate(sequences))
        alone = [model(collate([s])) for s in sequences]
    torch.testing.assert_close(batched.x_s, torch.cat([a.x_s for a in alone]), atol=1e-5, rtol=0)
    torch.testing.assert_close(batched.x_l, torch.cat([a.x_l for a in alone]), atol=1e-5, rtol=0)


def test_node_order_within_a_frame_is_equivariant():
    rng = np.random.default_rng(3)
    graph = delaunay_graph(rng, 25)
    perm = torch.from_numpy(rng.permutation(25))
    inverse = torch.argsort(perm)
    permuted = Data(x=graph.x[perm], pos=graph.pos[perm], edge_index=inverse[graph.edge_index])
    model = warm_up(small_encoder())
    with torch.no_grad():
        out, out_p = model(graph), model(permuted)
    torch.testing.assert_close(out_p.x_s, out.x_s[perm], atol=1e-5, rtol=0)
    torch.testing.assert_close(out_p.x_s.sum(0), out.x_s.sum(0), atol=1e-4, rtol=1e-5)


def test_same_seed_same_output_and_reset_parameters():
    batch = collate(make_sequences())
    a, b = small_encoder(seed=5).eval(), small_encoder(seed=5).eval()
    with torch.no_grad():
        torch.testing.assert_close(a(batch).x_s, b(batch).x_s, atol=0, rtol=0)
        before = a(batch).x_s
        torch.manual_seed(6)
        a.reset_parameters()
        assert not torch.allclose(a(batch).x_s, before)


def test_wrong_descriptor_width_fails_clearly():
    batch = collate(make_sequences())
    model = GraphEncoder(D_P + 1, **SMALL)
    with pytest.raises(ValueError, match=r"d_p=9.*shape \(\d+, 8\).*features.dim"):
        model(batch)


def test_bad_positions_and_edges_fail_clearly():
    model = small_encoder()
    with pytest.raises(ValueError, match="batch.pos"):
        model(Data(x=torch.randn(4, D_P), pos=torch.randn(4, 3), edge_index=torch.zeros(2, 0, dtype=torch.long)))
    with pytest.raises(ValueError, match="batch.edge_index"):
        model(Data(x=torch.randn(4, D_P), pos=torch.randn(4, 2), edge_index=torch.zeros(3, 2, dtype=torch.long)))


def test_layer_that_does_not_return_a_matrix_is_rejected():
    class PairConv(MyConv):
        def forward(self, x, edge_index):
            return super().forward(x, edge_index), edge_index

    with pytest.raises(TypeError, match="PairConv.*\\[N, C_out\\]"):
        GraphAttentionLayer(24, PairConv, hidden=16)


def test_bf16_autocast_outputs_float32_close_to_fp32():
    batch = collate(make_sequences())
    model = warm_up(small_encoder())
    with torch.no_grad():
        ref = model(batch)
        with inference_autocast(True, "cpu"):
            low = model(batch)
        with inference_autocast(False, "cpu"):
            off = model(batch)
    assert low.x_s.dtype == torch.float32
    torch.testing.assert_close(off.x_s, ref.x_s, atol=0, rtol=0)
    pooled = [scatter(o.x_s, batch.batch, dim=0, dim_size=batch.num_graphs) for o in (ref, low)]
    cos = F.cosine_similarity(*pooled, dim=-1)
    assert cos.min() > 0.999


@pytest.mark.parametrize("conv", ["gat", "gatv2", "transformer"])
def test_every_conv_config_composes_instantiates_and_runs(conv):
    cfg = compose_encoder(f"model/encoder/conv={conv}", "model.encoder.d_o=32", "model.encoder.hidden=16")
    model = instantiate(cfg.model.encoder)
    assert isinstance(model, GraphEncoder) and model.d_p == D_P
    assert type(model.layers[0].conv).__name__ == cfg.model.encoder.conv._target_.rsplit(".", 1)[1]
    batch = collate(make_sequences())
    out = model.eval()(batch)
    assert out.x_s.shape == (batch.num_nodes, 32) and torch.isfinite(out.x_s).all()


def test_default_config_has_paper_dimensions():
    cfg = compose_encoder(d_p=256)
    enc = cfg.model.encoder
    assert (enc.d_p, enc.d_m, enc.d_o, enc.hidden, enc.num_layers) == (256, 16, 2048, 512, 2)
    assert enc.conv._target_ == "torch_geometric.nn.GATConv" and enc.conv.heads == 4


def test_own_message_passing_layer_plugs_in_through_a_config_override_alone():
    target = f"{MyConv.__module__}.{MyConv.__qualname__}"
    cfg = compose_encoder(
        "model/encoder/conv=gat",
        "model.encoder.d_o=32",
        "model.encoder.hidden=16",
        f"model.encoder.conv._target_={target}",
        "~model.encoder.conv.heads",
        "~model.encoder.conv.concat",
        "~model.encoder.conv.negative_slope",
        "~model.encoder.conv.add_self_loops",
    )
    model = instantiate(cfg.model.encoder)
    assert all(isinstance(layer.conv, MyConv) for layer in model.layers)
    assert model.layers[0].conv_channels == 16
    batch = collate(make_sequences())
    out = model.eval()(batch)
    assert out.x_s.shape == (batch.num_nodes, 32) and torch.isfinite(out.x_s).all()


def test_one_forward_covers_frames_of_every_length():
    sequences = make_sequences(frames=(1, 1, 5), sizes=(3, 6))
    batch = collate(sequences)
    assert total_frames(batch) == 7
    out = small_encoder().eval()(batch)
    assert out.x_s.shape[0] == batch.num_nodes


@pytest.mark.parametrize(
    "conv",
    [
        None,
        partial(GATConv, heads=3, concat=False, negative_slope=0.1),
        partial(GATConv, heads=2, add_self_loops=False, bias=False),
        partial(GATv2Conv, heads=2),
        MyConv,
    ],
    ids=["gat", "gat-mean-heads", "gat-no-self-loops", "gatv2", "own-layer"],
)
def test_inference_copy_equals_eval_encoder(conv):
    model = warm_up(small_encoder(**({} if conv is None else {"conv": conv})))
    fast = InferenceGraphEncoder(model)
    fused = isinstance(model.layers[0].conv, GATConv)
    assert all(isinstance(m, FusedGATMerge) == fused for m in fast.merges)
    assert not any(p.requires_grad for p in fast.parameters()) and not fast.training
    batch = collate(make_sequences(frames=(1, 4, 2, 3)))
    with torch.no_grad():
        ref, out = model(batch), fast(batch)
        with inference_autocast(True, "cpu"):
            low = fast(batch)
    torch.testing.assert_close(out.x_s, ref.x_s, atol=1e-6, rtol=1e-5)
    torch.testing.assert_close(out.x_l, ref.x_l, atol=1e-6, rtol=1e-5)
    assert low.x_s.dtype == torch.float32
    pooled = [scatter(o.x_s, batch.batch, dim=0, dim_size=batch.num_graphs) for o in (ref, low)]
    assert F.cosine_similarity(*pooled, dim=-1).min() > 0.999


def randomise(model: nn.Module, seed: int = 0) -> nn.Module:
    """Every parameter and BatchNorm statistic drawn at random (affine scales and shifts far from 1/0, non-zero
    biases, running variances in [0.2, 3]): nothing the fused copy folds is at a value that hides a mistake."""
    gen = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for module in model.modules():
            for name, p in module.named_parameters(recurse=False):
                p.copy_(torch.randn(p.shape, generator=gen) * (0.5 if name != "weight" else p.std().clamp(min=0.1)))
            if isinstance(module, nn.BatchNorm1d):
                module.weight.copy_(torch.rand(module.num_features, generator=gen) * 2 + 0.3)
                module.bias.copy_(torch.randn(module.num_features, generator=gen))
                module.running_mean.copy_(torch.randn(module.num_features, generator=gen))
                module.running_var.copy_(torch.rand(module.num_features, generator=gen) * 2.8 + 0.2)
    return model.eval()


def with_self_loops(batch, every: int = 3):
    """The batch with a self-loop on every ``every``-th node (Delaunay graphs have none)."""
    nodes = torch.arange(0, batch.num_nodes, every)
    batch = batch.clone()
    batch.edge_index = torch.cat([batch.edge_index, torch.stack([nodes, nodes])], dim=1)
    return batch


@pytest.mark.parametrize("self_loops_in_graph", [False, True], ids=["graph-without-loops", "graph-with-loops"])
@pytest.mark.parametrize(
    "conv",
    [
        partial(GATConv, heads=4, concat=True, negative_slope=0.2, add_self_loops=True),
        partial(GATConv, heads=2, concat=True, add_self_loops=False),
        partial(GATConv, heads=3, concat=False, negative_slope=0.1, add_self_loops=False),
    ],
    ids=["gat", "gat-no-added-loops", "gat-mean-no-added-loops"],
)
def test_inference_copy_folds_random_batchnorm_and_biases(conv, self_loops_in_graph):
    model = randomise(small_encoder(conv=conv), seed=1)
    assert all(float(layer.conv.bias.detach().abs().min()) > 0 for layer in model.layers)
    fast = InferenceGraphEncoder(model)
    assert all(isinstance(m, FusedGATMerge) for m in fast.merges)
    batch = collate(make_sequences(frames=(1, 4, 2, 3)))
    if self_loops_in_graph:
        batch = with_self_loops(batch)
    with torch.no_grad():
        ref, out = model(batch), fast(batch)
    assert ref.x_s.abs().max() > 1e-3  # not all switched off by the random ReLUs
    torch.testing.assert_close(out.x_s, ref.x_s, atol=1e-5, rtol=1e-4)
    torch.testing.assert_close(out.x_l, ref.x_l, atol=1e-5, rtol=1e-4)


def test_inference_copy_is_a_snapshot_and_checks_the_descriptor_width():
    model = warm_up(small_encoder())
    fast = InferenceGraphEncoder(model)
    batch = collate(make_sequences())
    with torch.no_grad():
        before = fast(batch).x_s
        model.reset_parameters()
        torch.testing.assert_close(fast(batch).x_s, before, atol=0, rtol=0)
    with pytest.raises(ValueError, match=r"d_p=8.*shape \(4, 9\)"):
        fast(Data(x=torch.randn(4, 9), pos=torch.randn(4, 2), edge_index=torch.zeros(2, 0, dtype=torch.long)))


def test_inference_copy_handles_isolated_nodes_and_empty_edges():
    model = warm_up(small_encoder())
    graph = Data(x=torch.randn(3, D_P), pos=torch.rand(3, 2), edge_index=torch.zeros(2, 0, dtype=torch.long))
    with torch.no_grad():
        torch.testing.assert_close(InferenceGraphEncoder(model)(graph).x_s, model(graph).x_s, atol=1e-6, rtol=1e-5)

"""Temporal encoders: batching, slow references, invariances, hand-made known answers, configs, gradients."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import pytest
import torch
import torch.nn.functional as F
from hydra import compose, initialize_config_dir
from hydra.utils import instantiate
from hypothesis import given, settings
from hypothesis import strategies as st
from torch import Tensor, nn
from torch_geometric.data import Batch, Data
from torch_geometric.utils import to_undirected

import airobject_pyg
from airobject_pyg.nn.node_features import NodeFeatures
from airobject_pyg.nn.temporal import (
    SLP,
    TCN,
    AttentionTCN,
    ConcatSLPSeqNet,
    FrameSeqNet,
    FrameStats,
    MeanDescriptor,
    MeanOfFrames,
    PooledEncoder,
    TemporalGAT,
    UniqueFeaturesTCN,
    frame_stats,
    temporal_knn_edges,
)
from airobject_pyg.sequence import collate, frame_to_sequence, make_sequence

D_O = 12
D_P = 5
CONF = Path(airobject_pyg.__file__).resolve().parent / "conf"

ENCODERS = {
    "tcn": lambda: TCN(D_O),
    "attention_tcn": lambda: AttentionTCN(D_O, heads=2, attn_dim=8),
    "attention_tcn_full_width": lambda: AttentionTCN(D_O, heads=3, attn_dim=None),
    "slp": lambda: SLP(D_O),
    "gat": lambda: TemporalGAT(D_O, k=2),
    # Its `up` map starts at zero (the layer adds nothing, tested below): drawn here, so the tests see the layer.
    "gat_bottleneck": lambda: drawn_up(TemporalGAT(D_O, k=3, width=8)),
    "concat_slp_seqnet": lambda: ConcatSLPSeqNet(D_O, seqnet_dim=10),
    "unique_features": lambda: UniqueFeaturesTCN(D_O),
    "mean_of_frames": lambda: MeanOfFrames(D_O),
}
SIZES = [[3, 1, 4], [2], [5, 2, 2, 1], [1]]


def drawn_up(encoder: TemporalGAT) -> TemporalGAT:
    """A temporal GAT whose bottleneck's ``up`` map is drawn, as after training (it starts at zero)."""
    with torch.no_grad():
        encoder.up.weight.normal_(std=0.5)
        encoder.up.bias.normal_(std=0.1)
    return encoder


@dataclass
class FrameSample:
    """One frame of one object: its graph and the node features an encoder would have produced for it."""

    graph: Data
    x_s: Tensor
    x_l: Tensor
    desc: Tensor


def ring(n: int) -> Tensor:
    """Undirected ring over ``n`` nodes (no edge for one node)."""
    if n < 2:
        return torch.empty(2, 0, dtype=torch.long)
    src = torch.arange(n)
    return to_undirected(torch.stack([src, (src + 1) % n]))


def make_samples(sizes: list[list[int]], seed: int = 0) -> list[list[FrameSample]]:
    """Random frames (sizes[b][t] nodes) with non-negative features, like ReLU outputs, in float64."""
    gen = torch.Generator().manual_seed(seed)
    out = []
    for seq in sizes:
        frames = []
        for n in seq:
            graph = Data(x=torch.randn(n, D_P, generator=gen), pos=torch.rand(n, 2, generator=gen), edge_index=ring(n))
            x_s = torch.rand(n, D_O, generator=gen, dtype=torch.float64)
            x_l = torch.rand(n, D_O, generator=gen, dtype=torch.float64)
            desc = F.normalize(torch.randn(D_O, generator=gen, dtype=torch.float64), dim=0)
            frames.append(FrameSample(graph, x_s, x_l, desc))
        out.append(frames)
    return out


def assemble(samples: list[list[FrameSample]]) -> tuple[Batch, NodeFeatures, Tensor]:
    """Batch, node features and frame descriptors of a list of sequences."""
    batch = collate([make_sequence([f.graph for f in seq], obj=b, video=0) for b, seq in enumerate(samples)])
    frames = [f for seq in samples for f in seq]
    feats = NodeFeatures(torch.cat([f.x_s for f in frames]), torch.cat([f.x_l for f in frames]))
    return batch, feats, torch.stack([f.desc for f in frames])


def permute_nodes(sample: FrameSample, gen: torch.Generator) -> FrameSample:
    """The same frame with its nodes in a random order."""
    n = sample.x_s.size(0)
    perm = torch.randperm(n, generator=gen)
    inverse = torch.empty_like(perm)
    inverse[perm] = torch.arange(n)
    g = sample.graph
    graph = Data(x=g.x[perm], pos=g.pos[perm], edge_index=inverse[g.edge_index])
    return FrameSample(graph, sample.x_s[perm], sample.x_l[perm], sample.desc)


def build(name: str, seed: int = 0) -> nn.Module:
    torch.manual_seed(seed)
    return ENCODERS[name]().double().eval()


def run(encoder: nn.Module, samples: list[list[FrameSample]]) -> Tensor:
    batch, feats, desc = assemble(samples)
    with torch.no_grad():
        return encoder(feats, batch, desc if encoder.uses_frame_descriptors else None)


@pytest.mark.parametrize("name", ENCODERS)
def test_batched_equals_each_sequence_alone_and_is_unit(name):
    encoder = build(name)
    samples = make_samples(SIZES)
    batched = run(encoder, samples)
    assert batched.shape == (len(SIZES), encoder.out_dim)
    torch.testing.assert_close(batched.norm(dim=1), torch.ones(len(SIZES), dtype=torch.float64))
    for b, seq in enumerate(samples):
        torch.testing.assert_close(batched[b : b + 1], run(encoder, [seq]), atol=1e-5, rtol=0)


@pytest.mark.parametrize("name", ENCODERS)
def test_node_order_inside_a_frame_does_not_matter(name):
    encoder = build(name)
    samples = make_samples(SIZES, seed=1)
    gen = torch.Generator().manual_seed(2)
    shuffled = [[permute_nodes(f, gen) for f in seq] for seq in samples]
    torch.testing.assert_close(run(encoder, shuffled), run(encoder, samples), atol=1e-10, rtol=0)


@pytest.mark.parametrize("name", ENCODERS)
def test_frame_order_does_not_matter(name):
    """Every encoder here is order-free: kernel-1 SeqNet, set attention, kNN over other frames, means."""
    encoder = build(name)
    samples = make_samples(SIZES, seed=3)
    gen = torch.Generator().manual_seed(4)
    reordered = [[seq[i] for i in torch.randperm(len(seq), generator=gen)] for seq in samples]
    torch.testing.assert_close(run(encoder, reordered), run(encoder, samples), atol=1e-10, rtol=0)


@pytest.mark.parametrize("name", ENCODERS)
def test_same_seed_same_output(name):
    samples = make_samples(SIZES, seed=5)
    torch.testing.assert_close(run(build(name, seed=7), samples), run(build(name, seed=7), samples), atol=0, rtol=0)


@pytest.mark.parametrize("name", ENCODERS)
def test_gradients_reach_every_parameter(name):
    torch.manual_seed(0)
    encoder = ENCODERS[name]().double().train()
    batch, feats, desc = assemble(make_samples(SIZES, seed=6))
    desc.requires_grad_(True)
    out = encoder(feats, batch, desc if encoder.uses_frame_descriptors else None)
    (out * torch.randn_like(out)).sum().backward()
    if encoder.uses_frame_descriptors:
        assert desc.grad is not None and desc.grad.abs().sum() > 0
    params = dict(encoder.named_parameters())
    assert params or name == "mean_of_frames"
    for pname, p in params.items():
        assert p.grad is not None and p.grad.abs().sum() > 0, f"{name}: no gradient reaches {pname}"


@pytest.mark.parametrize("name", ENCODERS)
def test_reset_parameters_redraws_every_weight_matrix(name):
    """Biases may re-initialise to zero (attention, GATConv); every weight matrix must be drawn anew."""
    encoder = build(name)
    before = {n: p.detach().clone() for n, p in encoder.named_parameters() if p.dim() >= 2}
    encoder.reset_parameters()
    for n, p in encoder.named_parameters():
        if n in before:
            assert not torch.equal(before[n], p), f"{name}: reset_parameters left {n} unchanged"


def test_pooled_tcn_equals_per_node_conv1d_then_mean():
    tcn = build("tcn")
    conv = nn.Conv1d(D_O, D_O, kernel_size=1).double()
    tcn.conv.load_state_dict(conv.state_dict())
    samples = make_samples(SIZES, seed=8)
    batch, feats, _ = assemble(samples)
    with torch.no_grad():
        out = tcn(feats, batch)
        for b in range(len(SIZES)):
            nodes = feats.x_s[batch.batch == b].T.unsqueeze(0)
            ref = F.normalize(conv(nodes).mean(dim=2), dim=1)
            torch.testing.assert_close(out[b : b + 1], ref, atol=1e-12, rtol=0)


def test_slp_matches_a_per_frame_loop():
    slp = build("slp")
    samples = make_samples(SIZES, seed=9)
    out = run(slp, samples)
    with torch.no_grad():
        for b, seq in enumerate(samples):
            frames = torch.stack([torch.relu(slp.lin(f.x_s.sum(dim=0))) for f in seq])
            torch.testing.assert_close(out[b], F.normalize(frames.mean(dim=0), dim=0), atol=1e-12, rtol=0)


def test_mean_of_frames_is_the_renormalised_mean_and_has_no_parameters():
    encoder = MeanOfFrames(D_O)
    assert list(encoder.parameters()) == []
    samples = make_samples(SIZES, seed=10)
    out = run(encoder, samples)
    for b, seq in enumerate(samples):
        ref = F.normalize(torch.stack([f.desc for f in seq]).mean(dim=0), dim=0)
        torch.testing.assert_close(out[b], ref, atol=1e-12, rtol=0)


def test_concat_slp_seqnet_is_the_normalised_concatenation_of_its_references():
    encoder = build("concat_slp_seqnet")
    samples = make_samples(SIZES, seed=11)
    out = run(encoder, samples)
    conv = encoder.seqnet.conv
    with torch.no_grad():
        for b, seq in enumerate(samples):
            frames = torch.stack([torch.relu(encoder.slp.lin(f.x_s.sum(dim=0))) for f in seq])
            slp = F.normalize(frames.mean(dim=0), dim=0)
            seqnet = F.normalize(conv(torch.stack([f.desc for f in seq]).T.unsqueeze(0)).mean(dim=2)[0], dim=0)
            torch.testing.assert_close(out[b], torch.cat([slp, seqnet]) / 2**0.5, atol=1e-12, rtol=0)


def test_attention_tcn_matches_unpadded_attention_per_sequence():
    encoder = build("attention_tcn")
    samples = make_samples(SIZES, seed=12)
    out = run(encoder, samples)
    with torch.no_grad():
        for b, seq in enumerate(samples):
            x = torch.cat([f.x_s for f in seq]).unsqueeze(0)
            h = encoder.down(x)
            attended = encoder.attn(h, h, h, need_weights=False)[0]
            nodes = (x + encoder.up(attended))[0].T.unsqueeze(0)
            ref = F.normalize(encoder.tcn.conv(nodes).mean(dim=2), dim=1)
            torch.testing.assert_close(out[b : b + 1], ref, atol=1e-10, rtol=0)


def test_attention_tcn_rejects_a_width_the_heads_do_not_divide():
    with pytest.raises(ValueError, match="divisible by heads"):
        AttentionTCN(D_O, heads=3, attn_dim=8)


def unit_tcn(encoder: nn.Module) -> None:
    """Make the encoder's TCN the identity map, so its output is the normalised mean of what it pools."""
    with torch.no_grad():
        encoder.tcn.conv.weight.copy_(torch.eye(encoder.d_o, dtype=encoder.tcn.conv.weight.dtype).unsqueeze(2))
        encoder.tcn.conv.bias.zero_()


def test_unique_features_merge_on_a_hand_made_example():
    """Seq 0: nodes a, c (frames 0, 1) share location 0 and merge; b and d keep locations 2 and 1 to themselves."""
    encoder = UniqueFeaturesTCN(3).double()
    unit_tcn(encoder)
    x_l = torch.tensor(
        [[0.9, 0.1, 0.0], [0.0, 0.2, 0.8], [0.5, 0.4, 0.1], [0.1, 0.7, 0.2], [0.6, 0.3, 0.0]], dtype=torch.float64
    )
    x_s = torch.tensor(
        [[1.0, 0.0, 0.0], [0.0, 0.0, 2.0], [3.0, 0.0, 0.0], [0.0, 4.0, 0.0], [0.0, 1.0, 0.0]], dtype=torch.float64
    )
    batch = collate(
        [
            make_sequence([Data(x=torch.zeros(2, 1), pos=torch.zeros(2, 2), edge_index=ring(2))] * 2, obj=0, video=0),
            make_sequence([Data(x=torch.zeros(1, 1), pos=torch.zeros(1, 2), edge_index=ring(1))], obj=1, video=0),
        ]
    )
    out = encoder(NodeFeatures(x_s, x_l), batch)
    expected = torch.tensor([[1.0, 2.0, 1.0], [0.0, 6.0**0.5, 0.0]], dtype=torch.float64) / 6.0**0.5
    torch.testing.assert_close(out, expected, atol=1e-12, rtol=0)
    plain = TCN(3).double()
    plain.conv.load_state_dict(encoder.tcn.conv.state_dict())
    assert not torch.allclose(plain(NodeFeatures(x_s, x_l), batch)[0], out[0])


def knn_example() -> tuple[Tensor, Tensor, Tensor]:
    """Two sequences: nodes 0..4 over frames 0, 0, 1, 1, 2 and nodes 5, 6 over frames 3, 4."""
    x_l = torch.tensor([[1, 0], [0, 1], [1, 0.1], [0.1, 1], [1, 0.5], [1, 0], [0, 1]], dtype=torch.float64)
    sequence = torch.tensor([0, 0, 0, 0, 0, 1, 1])
    frame = torch.tensor([0, 0, 1, 1, 2, 3, 4])
    return x_l, sequence, frame


def edge_set(edge_index: Tensor) -> set[tuple[int, int]]:
    return {(int(s), int(t)) for s, t in edge_index.T}


@pytest.mark.parametrize(
    ("k", "expected"),
    [
        (1, {(2, 0), (3, 1), (0, 2), (1, 3), (2, 4), (6, 5), (5, 6)}),
        (2, {(2, 0), (4, 0), (3, 1), (4, 1), (0, 2), (4, 2), (1, 3), (4, 3), (2, 4), (0, 4), (6, 5), (5, 6)}),
    ],
)
def test_temporal_knn_edges_on_a_hand_made_example(k, expected):
    """Node 5 is x_l-identical to node 0 but in another sequence; node 0's frame-mate 1 is never picked."""
    x_l, sequence, frame = knn_example()
    edges = temporal_knn_edges(x_l, sequence, frame, k)
    assert edge_set(edges) == expected
    assert edges.size(1) == len(expected)
    torch.testing.assert_close(temporal_knn_edges(x_l, sequence, frame, k, max_elements=1), edges)


def test_temporal_knn_edges_match_brute_force_and_stay_in_the_sequence():
    samples = make_samples(SIZES, seed=13)
    batch, feats, _ = assemble(samples)
    edges = temporal_knn_edges(feats.x_l, batch.batch, batch.frame, 3)
    src, dst = edges
    assert bool((batch.batch[src] == batch.batch[dst]).all())
    assert bool((batch.frame[src] != batch.frame[dst]).all())
    z = F.normalize(feats.x_l, dim=1)
    expected = set()
    for i in range(batch.num_nodes):
        others = [
            j for j in range(batch.num_nodes) if batch.batch[j] == batch.batch[i] and batch.frame[j] != batch.frame[i]
        ]
        ranked = sorted(others, key=lambda j: -float(z[i] @ z[j]))
        expected |= {(j, i) for j in ranked[:3]}
    assert edge_set(edges) == expected
    torch.testing.assert_close(temporal_knn_edges(feats.x_l, batch.batch, batch.frame, 3, max_elements=7), edges)


class SumConv(torch.nn.Module):
    """A user's own layer: a Linear of the sum over incoming edges (for the ``conv`` factory promise)."""

    def __init__(self, in_channels: int, out_channels: int) -> None:
        super().__init__()
        self.lin = nn.Linear(in_channels, out_channels)

    def forward(self, x: Tensor, edge_index: Tensor) -> Tensor:
        out = torch.zeros_like(x).index_add_(0, edge_index[1], x[edge_index[0]])
        return self.lin(out)


def test_a_temporal_gat_with_a_bottleneck_starts_as_its_tcn_pool():
    """Known answer: with ``up`` at zero the layer adds nothing, at construction and after `reset_parameters`."""
    torch.manual_seed(0)
    encoder = TemporalGAT(D_O, k=3, width=8).double().eval()
    batch, feats, _ = assemble(make_samples(SIZES, seed=15))
    for _ in range(2):
        pool = encoder.tcn.pool(feats.x_s, batch.batch, len(SIZES))
        torch.testing.assert_close(run(encoder, make_samples(SIZES, seed=15)), pool, atol=1e-12, rtol=0)
        encoder.reset_parameters()
    torch.manual_seed(0)
    encoder = TemporalGAT(D_O, k=3, width=8).double().train()  # and the layer learns: `up` takes gradients first
    out = encoder(feats, batch)
    (out * torch.randn_like(out)).sum().backward()
    assert encoder.up.weight.grad.abs().sum() > 0


def test_temporal_gat_takes_a_layer_factory():
    encoder = TemporalGAT(D_O, k=2, conv=SumConv).double().eval()
    assert isinstance(encoder.conv, SumConv)
    samples = make_samples(SIZES, seed=14)
    out = run(encoder, samples)
    for b, seq in enumerate(samples):
        torch.testing.assert_close(out[b : b + 1], run(encoder, [seq]), atol=1e-10, rtol=0)


@pytest.mark.parametrize("name", ["tcn", "slp", "unique_features", "gat", "attention_tcn"])
def test_shape_errors_name_the_argument(name):
    encoder = build(name)
    batch, feats, _ = assemble(make_samples(SIZES))
    with pytest.raises(ValueError, match=r"feats\.x_s must be \[N="):
        encoder(NodeFeatures(feats.x_s[:, :-1], feats.x_l), batch)
    if encoder.uses_node_locations:  # the temporal GAT, unique features
        with pytest.raises(ValueError, match=r"feats\.x_l must be \[N="):
            encoder(NodeFeatures(feats.x_s, feats.x_l[1:]), batch)
    else:  # x_l is not read: a node cache keeps none for these
        torch.testing.assert_close(encoder(NodeFeatures(feats.x_s, None), batch), encoder(feats, batch))
    with pytest.raises(ValueError, match="batch has no 'batch'"):
        encoder(feats, make_sequence([Data(x=torch.zeros(2, 1), pos=torch.zeros(2, 2), edge_index=ring(2))], 0, 0))


@pytest.mark.parametrize("name", ["mean_of_frames", "concat_slp_seqnet"])
def test_frame_descriptor_encoders_demand_them(name):
    encoder = build(name)
    assert encoder.uses_frame_descriptors
    batch, feats, desc = assemble(make_samples(SIZES))
    with pytest.raises(ValueError, match="needs frame_descriptors"):
        encoder(feats, batch)
    with pytest.raises(ValueError, match=r"frame_descriptors must be \[F="):
        encoder(feats, batch, desc[1:])


CONFIGS = ["tcn", "tcn_frames", "attention_tcn", "slp", "gat", "concat_slp_seqnet", "unique_features", "mean_of_frames"]


@pytest.mark.parametrize("name", CONFIGS)
def test_every_temporal_config_composes_instantiates_and_runs(name):
    assert sorted(p.stem for p in (CONF / "model" / "temporal").glob("*.yaml")) == sorted(CONFIGS)
    with initialize_config_dir(config_dir=str(CONF), version_base=None):
        cfg = compose(overrides=[f"+model/temporal={name}", f"+model.encoder.d_o={D_O}"])
    encoder = instantiate(cfg.model.temporal).double().eval()
    assert encoder.d_o == D_O
    samples = make_samples(SIZES, seed=15)
    out = run(encoder, samples)
    assert out.shape == (len(SIZES), encoder.out_dim)
    torch.testing.assert_close(out.norm(dim=1), torch.ones(len(SIZES), dtype=torch.float64))


SHAPES = st.lists(st.lists(st.integers(1, 7), min_size=1, max_size=5), min_size=1, max_size=4)


@settings(max_examples=25, deadline=None)
@given(sizes=SHAPES, k=st.integers(1, 5), seed=st.integers(0, 2**16))
def test_knn_edges_stay_in_the_sequence_and_off_the_frame_for_any_shape(sizes, k, seed):
    batch, feats, _ = assemble(make_samples(sizes, seed=seed))
    src, dst = temporal_knn_edges(feats.x_l, batch.batch, batch.frame, k)
    assert bool((batch.batch[src] == batch.batch[dst]).all()) and bool((batch.frame[src] != batch.frame[dst]).all())
    other = (batch.batch[:, None] == batch.batch[None, :]) & (batch.frame[:, None] != batch.frame[None, :])
    expected = other.sum(dim=1).clamp(max=k)
    assert torch.equal(torch.bincount(dst, minlength=batch.num_nodes), expected)


@settings(max_examples=15, deadline=None)
@given(sizes=SHAPES, name=st.sampled_from(sorted(ENCODERS)), seed=st.integers(0, 2**16))
def test_batched_equals_alone_for_any_shape(sizes, name, seed):
    encoder = build(name)
    samples = make_samples(sizes, seed=seed)
    batched = run(encoder, samples)
    for b, seq in enumerate(samples):
        torch.testing.assert_close(batched[b : b + 1], run(encoder, [seq]), atol=1e-5, rtol=0)


# Every encoder that pools per frame first, the untrained floor included: one definition of its pooling for batches,
# cached stage 2 and streaming (`PooledEncoder`).
POOLED = {
    "tcn": lambda: TCN(D_O),
    "tcn_normalize_frames": lambda: TCN(D_O, normalize_frames=True),
    "slp": lambda: SLP(D_O),
    "mean_of_frames": lambda: MeanOfFrames(D_O),
    "seqnet": lambda: FrameSeqNet(d_p=D_O // 3, num_clusters=3, out_dim=10),
    "floor": lambda: MeanDescriptor(D_P),
}


def pooled(name: str) -> PooledEncoder:
    torch.manual_seed(0)
    encoder = POOLED[name]().double().eval()
    with torch.no_grad():  # a TCN's bias starts at 0; one that is not keeps the test honest
        for p in encoder.parameters():
            p.add_(0.1 * torch.randn_like(p))
    return encoder


def one_frame_stats(frame: FrameSample) -> FrameStats:
    """A frame's statistics computed from it alone, as the feature cache and a tracker compute them."""
    batch = collate([make_sequence([frame.graph], obj=0, video=0)])
    feats = NodeFeatures(frame.x_s, frame.x_l)
    return frame_stats(batch, feats, frame.desc[None], keypoints=True)


def test_the_pooled_encoders_are_those_that_cache_and_stream():
    for name in POOLED:
        assert isinstance(POOLED[name](), PooledEncoder) and POOLED[name]().supports_frame_sums
    for name in ENCODERS:
        encoder = ENCODERS[name]()
        assert encoder.streams == isinstance(encoder, PooledEncoder) == (name in POOLED)


@pytest.mark.parametrize("name", POOLED)
def test_batch_cached_and_streaming_descriptors_are_equal(name):
    encoder = pooled(name)
    samples = make_samples(SIZES, seed=16)
    with torch.no_grad():
        batched = run(encoder, samples)
        batch, _, _ = assemble(samples)
        rows = FrameStats.cat([one_frame_stats(f) for seq in samples for f in seq])
        cached = encoder.from_frame_stats(rows, frame_to_sequence(batch), len(SIZES))
        atol = 1e-12 if batched.dtype == torch.float64 else 1e-6  # the floor reads the float32 keypoints
        torch.testing.assert_close(cached, batched, atol=atol, rtol=0)
        for seq in samples:  # each object's state, folded frame by frame; its descriptor after every frame
            state = encoder.init_state(1, dtype=batched.dtype)
            for t, frame in enumerate(seq):
                state = encoder.update(state, one_frame_stats(frame))
                torch.testing.assert_close(encoder.readout(state), run(encoder, [seq[: t + 1]]), atol=atol, rtol=0)
    torch.testing.assert_close(batched.norm(dim=1), torch.ones(len(SIZES), dtype=batched.dtype))


def frame_of_objects(frames: list[FrameSample]) -> FrameStats:
    """One frame's statistics of several objects from one batch of their graphs, as a tracker observes a frame."""
    batch = collate([make_sequence([f.graph], obj=k, video=0) for k, f in enumerate(frames)])
    feats = NodeFeatures(torch.cat([f.x_s for f in frames]), torch.cat([f.x_l for f in frames]))
    return frame_stats(batch, feats, torch.stack([f.desc for f in frames]), keypoints=True)


@pytest.mark.parametrize("name", POOLED)
def test_the_objects_of_a_frame_update_together_or_one_by_one(name):
    """A frame with several objects: one pass over their graphs; their states in one ``[K, S + 1]`` tensor, updated
    at once or each from its own row."""
    encoder = pooled(name)
    samples = make_samples([[3, 2], [1, 4], [2, 2]], seed=17)
    with torch.no_grad():
        expected = run(encoder, samples)
        together = encoder.init_state(len(samples), dtype=expected.dtype)
        alone = [encoder.init_state(1, dtype=expected.dtype) for _ in samples]
        for t in range(2):
            frame = frame_of_objects([seq[t] for seq in samples])
            together = encoder.update(together, frame)
            alone = [encoder.update(state, frame[k]) for k, state in enumerate(alone)]
        torch.testing.assert_close(encoder.readout(together), expected, atol=1e-6, rtol=0)
        torch.testing.assert_close(encoder.readout(torch.cat(alone)), expected, atol=1e-6, rtol=0)
        with pytest.raises(ValueError, match=r"state must be \[K=3, S \+ 1="):
            encoder.update(together[:1], frame)
        # Terms given (a tracker's, computed once per observation) give the same states; terms of other rows do not fit.
        torch.testing.assert_close(
            encoder.update(together, frame, encoder.terms(frame)), together + encoder.terms(frame)
        )
        with pytest.raises(ValueError, match=r"terms \[1, "):
            encoder.update(together, frame, encoder.terms(frame[0]))
    assert len(frame[-1]) == 1 and torch.equal(frame[-1].counts, frame[2].counts)


def test_a_seqnet_with_a_longer_filter_caches_but_does_not_stream():
    encoder = FrameSeqNet(d_p=D_O // 3, num_clusters=3, out_dim=10, kernel=2).double().eval()
    samples = make_samples([[2, 3], [1, 1, 2]], seed=18)
    batch, _, _ = assemble(samples)
    rows = FrameStats.cat([one_frame_stats(f) for seq in samples for f in seq])
    with torch.no_grad():
        torch.testing.assert_close(
            encoder.from_frame_stats(rows, frame_to_sequence(batch), 2), run(encoder, samples), atol=1e-12, rtol=0
        )
    assert not encoder.streams
    with pytest.raises(ValueError, match="does not stream"):
        encoder.init_state(1)


def test_the_floor_is_the_mean_of_the_unit_keypoint_descriptors():
    samples = make_samples(SIZES, seed=19)
    out = run(MeanDescriptor(D_P), samples)
    for b, seq in enumerate(samples):
        x = torch.cat([f.graph.x for f in seq])
        torch.testing.assert_close(out[b], F.normalize(F.normalize(x, dim=1).mean(dim=0), dim=0))
    with pytest.raises(ValueError, match=r"batch.x must be \[N="):
        run(MeanDescriptor(D_P + 1), samples)


@pytest.mark.parametrize("name", ["attention_tcn", "attention_tcn_full_width"])
def test_attention_equals_padded_multihead_attention(name):
    # Reference: nn.MultiheadAttention over the sequences padded to one length, the padding masked out of the keys
    # (the layer's own batched form, whose [B, heads, N, N] scores the fused per-sequence form never holds).
    from torch_geometric.utils import to_dense_batch

    encoder = build(name)
    batch, feats, _ = assemble(make_samples([[3, 5], [4], [6, 1, 2]], seed=3))
    with torch.no_grad():
        h = encoder.down(feats.x_s)
        dense, mask = to_dense_batch(h, batch.batch, batch_size=batch.num_graphs)
        padded, _ = encoder.attn(dense, dense, dense, key_padding_mask=~mask, need_weights=False)
        x = feats.x_s + encoder.up(padded[mask])
        expected = encoder.tcn.pool(x, batch.batch, batch.num_graphs)
        found = encoder(feats, batch)
    assert padded[mask].abs().max() > 0
    torch.testing.assert_close(found, expected)

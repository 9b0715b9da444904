"""NetVLAD, SeqNet and local matching: slow references, hand-made known answers, batching, configs, gradients."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
import torch.nn.functional as F
from hydra import compose, initialize_config_dir
from hydra.utils import instantiate
from torch import Tensor
from torch_geometric.data import Batch, Data
from torch_geometric.utils import to_undirected

import airobject_pyg
from airobject_pyg.nn.baselines import NetVLAD, SeqNet, kmeans, local_matching_scores
from airobject_pyg.nn.frame_models import NetVLADFrames
from airobject_pyg.nn.temporal import FrameSeqNet, TemporalEncoder
from airobject_pyg.sequence import collate, make_sequence

D_P = 6
K = 4
SIZES = [[3, 1, 5], [2], [4, 2, 2, 1], [1]]
CONF = Path(airobject_pyg.__file__).resolve().parent / "conf"


def ring(n: int) -> Tensor:
    if n < 2:
        return torch.empty(2, 0, dtype=torch.long)
    src = torch.arange(n)
    return to_undirected(torch.stack([src, (src + 1) % n]))


def make_frames(sizes: list[list[int]], seed: int = 0) -> list[list[Data]]:
    gen = torch.Generator().manual_seed(seed)
    return [
        [
            Data(x=torch.randn(n, D_P, generator=gen, dtype=torch.float64), pos=torch.rand(n, 2), edge_index=ring(n))
            for n in seq
        ]
        for seq in sizes
    ]


def to_batch(frames: list[list[Data]]) -> Batch:
    return collate([make_sequence(seq, obj=b, video=0) for b, seq in enumerate(frames)])


def netvlad_reference(model: NetVLAD, x: Tensor) -> Tensor:
    """NetVLAD of one frame written out: explicit residuals to every centroid, weighted, summed."""
    if model.normalize_input:
        x = F.normalize(x, dim=1)
    soft = torch.softmax(x @ model.assign.weight.T + model.assign.bias, dim=1)
    vlad = torch.stack([(soft[:, k : k + 1] * (x - model.centroids[k])).sum(dim=0) for k in range(model.num_clusters)])
    return F.normalize(F.normalize(vlad, dim=1).flatten(), dim=0)


@pytest.mark.parametrize("normalize_input", [True, False])
def test_netvlad_matches_a_per_frame_reference(normalize_input):
    torch.manual_seed(0)
    model = NetVLAD(D_P, num_clusters=K, alpha=3.0, normalize_input=normalize_input).double()
    frames = make_frames(SIZES)
    batch = to_batch(frames)
    with torch.no_grad():
        out = model(batch.x, batch)
        ref = torch.stack([netvlad_reference(model, g.x) for seq in frames for g in seq])
    assert out.shape == (sum(len(s) for s in SIZES), K * D_P) and model.out_dim == K * D_P
    torch.testing.assert_close(out, ref, atol=1e-12, rtol=0)
    torch.testing.assert_close(out.norm(dim=1), torch.ones(out.size(0), dtype=torch.float64))


def test_netvlad_ignores_node_order_and_batching():
    torch.manual_seed(1)
    model = NetVLAD(D_P, num_clusters=K, alpha=2.0).double()
    frames = make_frames(SIZES, seed=1)
    gen = torch.Generator().manual_seed(2)
    shuffled = [
        [Data(x=g.x[torch.randperm(g.num_nodes, generator=gen)], pos=g.pos, edge_index=g.edge_index) for g in seq]
        for seq in frames
    ]
    with torch.no_grad():
        out = model(to_batch(frames).x, to_batch(frames))
        torch.testing.assert_close(model(to_batch(shuffled).x, to_batch(shuffled)), out, atol=1e-12, rtol=0)
        alone = torch.cat([model(to_batch([seq]).x, to_batch([seq])) for seq in frames])
    torch.testing.assert_close(alone, out, atol=1e-12, rtol=0)


def test_netvlad_initial_assignment_is_the_softmax_of_scaled_distances():
    model = NetVLAD(D_P, num_clusters=K, alpha=5.0).double()
    model.reset_parameters()
    x = F.normalize(torch.randn(7, D_P, dtype=torch.float64), dim=1)
    logits = model.assign(x)
    expected = torch.softmax(-5.0 * torch.cdist(x, model.centroids).pow(2), dim=1)
    torch.testing.assert_close(torch.softmax(logits, dim=1), expected, atol=1e-10, rtol=0)


def test_kmeans_finds_separated_blobs_and_is_deterministic():
    gen = torch.Generator().manual_seed(3)
    centres = torch.tensor([[0.0, 0.0], [10.0, 0.0], [0.0, 10.0]])
    labels = torch.arange(3).repeat_interleave(40)
    points = centres[labels] + 0.1 * torch.randn(120, 2, generator=gen)
    found = kmeans(points, 3, seed=0)
    means = torch.stack([points[labels == i].mean(dim=0) for i in range(3)])
    order = torch.cdist(means, found).argmin(dim=1)
    assert sorted(order.tolist()) == [0, 1, 2]
    torch.testing.assert_close(found[order], means, atol=1e-5, rtol=0)
    torch.testing.assert_close(kmeans(points, 3, seed=0), found, atol=0, rtol=0)
    with pytest.raises(ValueError, match="k <= M"):
        kmeans(points[:2], 3)


def test_init_from_sets_centroids_by_kmeans_of_the_normalised_sample():
    model = NetVLAD(D_P, num_clusters=K, alpha=10.0).double()
    sample = torch.randn(50, D_P, dtype=torch.float64)
    assert model.init_from(sample, seed=4) is model
    centroids = kmeans(F.normalize(sample, dim=1), K, seed=4)
    torch.testing.assert_close(model.centroids.detach(), centroids, atol=1e-12, rtol=0)
    torch.testing.assert_close(model.assign.weight.detach(), 20.0 * centroids, atol=1e-12, rtol=0)
    torch.testing.assert_close(model.assign.bias.detach(), -10.0 * centroids.pow(2).sum(dim=1), atol=1e-12, rtol=0)
    with pytest.raises(ValueError, match=r"descriptors must be \[M, 6\]"):
        model.init_from(torch.randn(50, D_P + 1))


def test_netvlad_shape_errors():
    model = NetVLAD(D_P, num_clusters=K)
    batch = to_batch(make_frames(SIZES))
    with pytest.raises(ValueError, match=r"x must be \[N, 6\]"):
        model(batch.x[:, :-1].float(), batch)
    unsorted = batch.clone()
    unsorted.frame = batch.frame.flip(0)
    with pytest.raises(ValueError, match="must be sorted"):
        model(batch.x.float(), unsorted)


def seqnet_reference(model: SeqNet, x: Tensor, num_frames: list[int]) -> Tensor:
    """SeqNet sequence by sequence with the module's own Conv1d, as in the SeqNet paper's code."""
    out, start = [], 0
    for t in num_frames:
        seq = x[start : start + t].T.unsqueeze(0)
        out.append(F.normalize(model.conv(seq).mean(dim=2), dim=1)[0])
        start += t
    return torch.stack(out)


@pytest.mark.parametrize("kernel", [1, 2, 3])
def test_seqnet_matches_a_per_sequence_conv1d(kernel):
    torch.manual_seed(kernel)
    model = SeqNet(D_P, 9, kernel=kernel).double()
    num_frames = [3, 5, 4, 3]
    x = torch.randn(sum(num_frames), D_P, dtype=torch.float64)
    with torch.no_grad():
        out = model(x, torch.tensor(num_frames))
        ref = seqnet_reference(model, x, num_frames)
    torch.testing.assert_close(out, ref, atol=1e-12, rtol=0)
    torch.testing.assert_close(out.norm(dim=1), torch.ones(len(num_frames), dtype=torch.float64))


def test_seqnet_with_a_longer_filter_depends_on_frame_order():
    torch.manual_seed(0)
    model = SeqNet(D_P, 9, kernel=2).double()
    x = torch.randn(4, D_P, dtype=torch.float64)
    with torch.no_grad():
        assert not torch.allclose(model(x, torch.tensor([4])), model(x[[2, 0, 3, 1]], torch.tensor([4])))


def test_seqnet_errors():
    model = SeqNet(D_P, 9, kernel=3)
    with pytest.raises(ValueError, match="at least kernel=3 frames, the shortest has 2"):
        model(torch.randn(5, D_P), torch.tensor([3, 2]))
    with pytest.raises(ValueError, match=r"x must be \[F=6"):
        model(torch.randn(5, D_P), torch.tensor([3, 3]))


def test_the_seqnet_baseline_batches_and_trains():
    """The SeqNet baseline as it runs: NetVLAD frame descriptors (stage 1), `FrameSeqNet` over them (stage 2)."""
    torch.manual_seed(5)
    frames_model = NetVLADFrames(NetVLAD(D_P, num_clusters=K, alpha=2.0)).double()
    seqnet = FrameSeqNet(D_P, num_clusters=K, out_dim=7).double()
    assert isinstance(seqnet, TemporalEncoder) and seqnet.uses_frame_descriptors and seqnet.d_o == K * D_P
    frames = make_frames(SIZES, seed=6)
    batch = to_batch(frames)
    out = seqnet(None, batch, frames_model(batch).descriptors)
    assert out.shape == (len(SIZES), 7) and seqnet.out_dim == 7
    with torch.no_grad():
        for b, seq in enumerate(frames):
            one = to_batch([seq])
            torch.testing.assert_close(out[b : b + 1].detach(), seqnet(None, one, frames_model(one).descriptors))
    (out * torch.randn_like(out)).sum().backward()
    for name, p in [*frames_model.named_parameters(), *seqnet.named_parameters()]:
        assert p.grad is not None and p.grad.abs().sum() > 0, f"no gradient reaches {name}"
    weight = seqnet.seqnet.conv.weight.detach().clone()
    seqnet.reset_parameters()
    assert not torch.equal(weight, seqnet.seqnet.conv.weight)
    with pytest.raises(ValueError, match="FrameSeqNet: needs frame_descriptors"):
        seqnet(None, batch, None)


def e(*values: float) -> Tensor:
    return torch.tensor(values, dtype=torch.float64)


def test_local_matching_on_a_hand_made_case():
    """Query {e0, e1, e2} vs refs: {e0, 0.6 e1 + 0.8 e2, e3} -> q0-r0, q2-r1 mutual (q1's nearest r1 prefers q2),
    r2 is orthogonal to all and its tie goes to q0, who prefers r0: 2 of min(3, 3). Vs {e1}: 1 of min(3, 1)."""
    query = [torch.eye(4, dtype=torch.float64)[:3]]
    refs = [
        torch.stack([e(1, 0, 0, 0), e(0, 0.6, 0.8, 0), e(0, 0, 0, 1)]),
        e(0, 1, 0, 0).unsqueeze(0),
        torch.empty(0, 4, dtype=torch.float64),
    ]
    torch.testing.assert_close(local_matching_scores(query, refs), e(2 / 3, 1.0, 0.0).unsqueeze(0))


def test_local_matching_ratio_test():
    """q = e0; r0, r1 at distances 0.2905 and 0.3350 from it: ratio 0.867 fails at 0.8 and passes at 0.9."""
    query = [e(1, 0, 0).unsqueeze(0)]
    ref = [torch.stack([F.normalize(e(1, 0.3, 0), dim=0), F.normalize(e(1, 0, 0.35), dim=0)])]
    assert float(local_matching_scores(query, ref)) == 1.0
    assert float(local_matching_scores(query, ref, ratio=0.8)) == 0.0
    assert float(local_matching_scores(query, ref, ratio=0.9)) == 1.0
    assert float(local_matching_scores(query, [ref[0][:1]], ratio=0.5)) == 1.0


def matching_reference(q: np.ndarray, r: np.ndarray, ratio: float | None) -> float:
    """Mutual nearest neighbours by a plain loop over query descriptors."""
    if len(q) == 0 or len(r) == 0:
        return 0.0
    q = q / np.linalg.norm(q, axis=1, keepdims=True)
    r = r / np.linalg.norm(r, axis=1, keepdims=True)
    sim = q @ r.T
    matches = 0
    for i in range(len(q)):
        j = int(np.argmax(sim[i]))
        if int(np.argmax(sim[:, j])) != i:
            continue
        if ratio is not None and len(r) > 1:
            d = np.sqrt(np.clip(2 - 2 * np.sort(sim[i])[::-1][:2], 0, None))
            if not d[0] < ratio * d[1]:
                continue
        matches += 1
    return matches / min(len(q), len(r))


@pytest.mark.parametrize("ratio", [None, 0.9])
def test_local_matching_matches_a_loop_reference(ratio):
    gen = torch.Generator().manual_seed(7)
    query = [torch.randn(n, 5, generator=gen, dtype=torch.float64) for n in [4, 0, 1, 9, 3]]
    refs = [torch.randn(n, 5, generator=gen, dtype=torch.float64) for n in [6, 1, 0, 8]]
    refs[3][:3] = query[3][:3] + 0.01 * torch.randn(3, 5, generator=gen, dtype=torch.float64)
    ref = torch.tensor(
        [[matching_reference(q.numpy(), r.numpy(), ratio) for r in refs] for q in query], dtype=torch.float64
    )
    out = local_matching_scores(query, refs, ratio=ratio)
    torch.testing.assert_close(out, ref, atol=1e-12, rtol=0)
    assert out[3, 3] >= 3 / 8
    torch.testing.assert_close(local_matching_scores(query, refs, ratio=ratio, max_elements=1), out)


def test_local_matching_errors_and_empty_lists():
    assert local_matching_scores([], [torch.randn(3, 4)]).shape == (0, 1)
    with pytest.raises(ValueError, match=r"ref_descs\[1\] must be \[n, 4\], got \[2, 5\]"):
        local_matching_scores([torch.randn(3, 4)], [torch.randn(3, 4), torch.randn(2, 5)])
    with pytest.raises(ValueError, match="ratio must be in"):
        local_matching_scores([torch.randn(3, 4)], [torch.randn(3, 4)], ratio=1.5)


def test_the_baseline_model_configs_compose_instantiate_and_run():
    assert sorted(p.stem for p in (CONF / "model" / "baseline").glob("*.yaml")) == ["netvlad"]
    with initialize_config_dir(config_dir=str(CONF), version_base=None):
        netvlad = compose(overrides=["+model/baseline=netvlad", f"+features.dim={D_P}"])
        seqnet = compose(config_name="train", overrides=["model=seqnet", f"features.dim={D_P}"])
    model = instantiate(netvlad.model.baseline).double().eval()
    batch = to_batch(make_frames(SIZES, seed=8))
    with torch.no_grad():
        out = model(batch.x, batch)
    rows = sum(len(s) for s in SIZES)
    assert out.shape == (rows, model.out_dim) and model.out_dim == 32 * D_P
    torch.testing.assert_close(out.norm(dim=1), torch.ones(rows, dtype=torch.float64))
    frames_model = instantiate(seqnet.model.frame_model).double().eval()
    temporal = instantiate(seqnet.model.temporal).double().eval()
    with torch.no_grad():
        out = temporal(None, batch, frames_model(batch).descriptors)
    assert isinstance(temporal, FrameSeqNet) and out.shape == (len(SIZES), 4096)
    torch.testing.assert_close(out.norm(dim=1), torch.ones(len(SIZES), dtype=torch.float64))

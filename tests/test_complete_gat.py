"""Graph attention over complete graphs, densely per component: the same function and parameters as GATConv."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest
import torch
from torch_geometric.nn import GATConv
from torch_geometric.utils import add_self_loops

from airobject_pyg.graphs import complete_edges
from airobject_pyg.nn.complete_gat import CompleteGATConv, complete_blocks

SIZES = [5, 1, 3, 7, 2]
BENCHMARKS = Path(__file__).resolve().parents[1] / "benchmarks"


def batch_of_complete_graphs(sizes: list[int]) -> torch.Tensor:
    """The edges of complete graphs laid out one after the other, as a PyG batch of them."""
    offsets = torch.tensor([0, *sizes]).cumsum(0)
    return torch.cat([complete_edges(n) + int(lo) for n, lo in zip(sizes, offsets)], dim=1)


def test_complete_blocks_finds_the_ranges_and_refuses_anything_else():
    edges = batch_of_complete_graphs(SIZES)
    assert complete_blocks(edges, 18).tolist() == [0, 5, 6, 9, 16, 18]
    with_loops, _ = add_self_loops(edges, num_nodes=18)
    assert complete_blocks(with_loops, 18).tolist() == [0, 5, 6, 9, 16, 18]
    assert complete_blocks(edges.flip(1), 18).tolist() == [0, 5, 6, 9, 16, 18]  # any edge order
    assert complete_blocks(torch.empty(2, 0, dtype=torch.long), 3).tolist() == [0, 1, 2, 3]  # isolated nodes
    assert complete_blocks(torch.empty(2, 0, dtype=torch.long), 0).tolist() == [0]
    assert complete_blocks(edges[:, 1:], 18) is None  # a missing edge
    assert complete_blocks(torch.cat([edges[:, 1:], edges[:, 2:3]], dim=1), 18) is None  # one repeated, one missing
    crossing = edges.clone()
    crossing[1, 0] = 7  # 0 -> 7 instead of 0 -> 1
    assert complete_blocks(crossing, 18) is None
    ring = torch.tensor([[0, 1, 2, 3], [1, 2, 3, 0]])
    assert complete_blocks(ring, 4) is None


def pair(seed: int = 0, **kwargs) -> tuple[GATConv, CompleteGATConv]:
    torch.manual_seed(seed)
    reference = GATConv(6, 4, **kwargs).double()
    dense = CompleteGATConv(6, 4, **kwargs).double()
    dense.load_state_dict(reference.state_dict(), strict=True)  # the same parameters, by name
    return reference, dense


@pytest.mark.parametrize("kwargs", [{"heads": 3}, {"heads": 2, "concat": False}, {"heads": 2, "residual": True}])
def test_complete_graphs_give_gatconvs_outputs_and_gradients(kwargs):
    reference, dense = pair(**kwargs)
    with torch.no_grad():  # non-zero bias and attention vectors keep the comparison honest
        for p in (*reference.parameters(), *dense.parameters()):
            p.copy_(torch.randn_like(p, generator=torch.Generator().manual_seed(p.numel())))
    edges = batch_of_complete_graphs(SIZES)
    x = torch.randn(18, 6, dtype=torch.float64, requires_grad=True)
    outs, grads = [], []
    for conv in (reference, dense):
        out = conv(x, edges)
        (out * torch.arange(out.numel(), dtype=out.dtype).view_as(out)).sum().backward()
        outs.append(out)
        grads.append([x.grad.clone(), *(p.grad.clone() for p in conv.parameters())])
        x.grad = None
    torch.testing.assert_close(outs[1], outs[0], atol=1e-12, rtol=0)
    for got, expected in zip(grads[1], grads[0]):
        torch.testing.assert_close(got, expected, atol=1e-10, rtol=0)


def test_other_graphs_go_through_gatconv_unchanged():
    reference, dense = pair(seed=1, heads=2)
    x = torch.randn(4, 6, dtype=torch.float64)
    ring = torch.tensor([[0, 1, 2, 3], [1, 2, 3, 0]])
    assert torch.equal(dense(x, ring), reference(x, ring))
    no_loops_ref, no_loops = pair(seed=2, heads=2, add_self_loops=False)
    edges, five = batch_of_complete_graphs([3, 2]), torch.randn(5, 6, dtype=torch.float64)
    assert torch.equal(no_loops(five, edges), no_loops_ref(five, edges))
    assert dense(x[:0], torch.empty(2, 0, dtype=torch.long)).shape == (0, 8)


def test_the_topology_benchmark_times_the_sweep_s_two_frame_models(capsys):
    """`benchmarks/topology.py` builds the recipe's frame model and the complete_graph variant's, and prints both."""
    spec = importlib.util.spec_from_file_location("bench_topology", BENCHMARKS / "topology.py")
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    medians = bench.main(["--batches", "1", "--batch-size", "2"])
    out = capsys.readouterr().out
    assert "complete / delaunay:" in out and "1 batches of 2 objects" in out
    assert medians["complete"]["edges"] >= medians["delaunay"]["edges"] > 0
    assert all(m["eval"] > 0 and m["train"] > 0 for m in medians.values())

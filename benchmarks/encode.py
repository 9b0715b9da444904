"""Encode benchmark (issue 2, Performance): AirObject descriptors of 32 objects x 4 frames x 30-200 keypoints.

Run it from the repository root, on an otherwise idle machine (see `keep_freed_memory` for the allocator setting):

    python benchmarks/encode.py

The input is `make_objects()` of ``../shared/tools/dense_reference.py`` (the authors' per-object structure, timed in
the same run for the side-by-side ratio); when that file is absent the same input is generated here. The graphs
are built outside the timed region: by `airobject_pyg.graphs.ObjectGraphBuilder` (Delaunay of the points) when that
module is present, else from the reference's own adjacency matrices.

Timed: the whole descriptor on one `Batch` of all objects, i.e. the encoder (paper dimensions, eval mode; both the
`GraphEncoder` module itself and its `InferenceGraphEncoder` copy, the inference path) and the pooled TCN
(mean of ``x_s`` per sequence, one Linear(D_o, D_o), L2), in float32 and under bf16 autocast.
Printed: objects/s (median of the repeats), the model FLOPs per object (counted from the layer shapes and the
node/edge counts, cross-checked against `torch.utils.flop_counter.FlopCounterMode`), the achieved GFLOP/s, a plain
`torch.matmul` GFLOP/s in fp32 and bf16, the bf16-vs-fp32 descriptor cosine, the dense reference's objects/s and
the ratios to the targets (>= 5x the reference, >= half the fp32 matmul rate).
"""

from __future__ import annotations

import argparse
import ctypes
import importlib.util
import platform
import statistics
import sys
import time
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from scipy.spatial import Delaunay
from torch import Tensor, nn
from torch.utils.flop_counter import FlopCounterMode
from torch_geometric.data import Batch, Data
from torch_geometric.utils import scatter

from airobject_pyg.nn.encoder import GraphEncoder, inference_autocast
from airobject_pyg.nn.inference_encoder import FusedGATMerge, InferenceGraphEncoder
from airobject_pyg.sequence import collate, make_sequence

REFERENCE = Path(__file__).resolve().parents[2] / "shared" / "tools" / "dense_reference.py"


M_TRIM_THRESHOLD, M_MMAP_THRESHOLD = -1, -3  # glibc's mallopt parameters (malloc.h)


def keep_freed_memory() -> str:
    """Make glibc's malloc keep and reuse freed memory instead of returning every large block to the kernel.

    By default each large tensor is a fresh ``mmap``, so every forward pass pays page faults and the kernel's page
    zeroing for ~100 MB activations (it shows as system time). PyTorch's CPU performance guide recommends a caching
    allocator (jemalloc, tcmalloc) for the same reason; raising glibc's thresholds is the dependency-free way.
    It applies to the whole process, the dense reference included.

    Returns:
        What was done, for the report.
    """
    if platform.system() != "Linux" or platform.libc_ver()[0] != "glibc":
        return "default allocator (not glibc)"
    libc = ctypes.CDLL("libc.so.6")
    if libc.mallopt(M_MMAP_THRESHOLD, 1 << 30) and libc.mallopt(M_TRIM_THRESHOLD, 2**31 - 1):
        return "glibc malloc keeps freed memory (mallopt mmap/trim thresholds raised; --default-malloc to compare)"
    return "default allocator (mallopt refused the thresholds)"


def load_reference():
    """The dense reference module, or None when ``../shared/tools/dense_reference.py`` is absent."""
    if not REFERENCE.is_file():
        return None
    spec = importlib.util.spec_from_file_location("dense_reference", REFERENCE)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _adjacency(p: np.ndarray) -> Tensor:
    tri = Delaunay(p, qhull_options="QJ")
    ptr, ind = tri.vertex_neighbor_vertices
    adj = np.zeros((len(p), len(p)), np.float32)
    for i in range(len(p)):
        adj[i, ind[ptr[i] : ptr[i + 1]]] = 1
    return torch.from_numpy(adj)


def make_objects_here(n_obj: int = 32, n_frames: int = 4, seed: int = 0, d_p: int = 256) -> list:
    """The same input as the reference's `make_objects` (same generator, same draws)."""
    rng = np.random.default_rng(seed)
    objs = []
    for _ in range(n_obj):
        seq = []
        for _ in range(n_frames):
            n = int(rng.integers(30, 200))
            p = rng.uniform(-1, 1, (n, 2)).astype(np.float32)
            d = rng.normal(size=(n, d_p)).astype(np.float32)
            d /= np.linalg.norm(d, axis=1, keepdims=True)
            seq.append((torch.from_numpy(p), torch.from_numpy(d), _adjacency(p)))
        objs.append(seq)
    return objs


def build_batch(objs: list) -> tuple[Batch, str]:
    """One `Batch` of all objects, each a sequence of its frames' graphs."""
    try:
        from airobject_pyg.graphs import ObjectGraphBuilder
    except ImportError:
        builder, source = None, "the reference's adjacency matrices"
    else:
        builder, source = ObjectGraphBuilder(normalize=False), "airobject_pyg.graphs.ObjectGraphBuilder (Delaunay)"
    sequences = []
    for i, seq in enumerate(objs):
        frames = []
        for p, d, adj in seq:
            if builder is None:
                frames.append(Data(x=d, pos=p, edge_index=adj.nonzero().t().contiguous()))
            else:
                frames.append(builder.from_points(p.numpy(), d.numpy(), (-1.0, -1.0, 1.0, 1.0)))
        sequences.append(make_sequence(frames, obj=i, video=0))
    return collate(sequences), source


class PooledTCN(nn.Module):
    """The TCN in its pooled form (docs/METHOD.md 1.6): mean of ``x_s`` per sequence, one Linear, L2."""

    def __init__(self, d_o: int) -> None:
        super().__init__()
        self.linear = nn.Linear(d_o, d_o)

    def forward(self, x_s: Tensor, seq: Tensor, num_seq: int) -> Tensor:
        pooled = scatter(x_s, seq, dim=0, dim_size=num_seq, reduce="mean")
        return F.normalize(self.linear(pooled).float(), dim=-1)


class Descriptor(nn.Module):
    """Encoder + pooled TCN: one AirObject descriptor per sequence of the batch."""

    def __init__(self, encoder: nn.Module, tcn: PooledTCN) -> None:
        super().__init__()
        self.encoder, self.tcn = encoder, tcn

    def forward(self, batch: Batch) -> Tensor:
        return self.tcn(self.encoder(batch).x_s, batch.batch, batch.num_graphs)


def analytic_flops(enc: GraphEncoder, batch: Batch, fused: bool) -> dict[str, int]:
    """FLOPs of one forward pass of encoder + pooled TCN with GATConv layers, counted from the shapes.

    A Linear of ``a -> b`` costs ``2ab`` per row. `GraphEncoder` (``fused=False``): GATConv adds per node ``4HC``
    (the two attention dot products) and per edge, self-loops included, ``2HC`` for the weighted message sum plus
    ``4H`` for the scores and the softmax. Its `InferenceGraphEncoder` (``fused=True``) runs a ``d -> 2H`` product
    for the attention logits, a sparse product of ``2Hd`` per edge, one ``Hd -> hidden`` product and no merge.
    ReLU, BatchNorm and ``x_l * x_c`` are counted as one FLOP per output element (BatchNorm is folded away in the
    inference copy).
    """
    n, b = batch.num_nodes, batch.num_graphs
    e = batch.edge_index.shape[1] + n
    d_n, d_o, d_m = enc.d_n, enc.d_o, enc.d_m
    linear = 2 * (2 * 4 + 4 * 8 + 8 * d_m) * n
    message = elementwise = 0
    for layer in enc.layers:
        hc, h, heads = layer.conv_channels, layer.hidden, layer.conv.heads
        mlp = (d_n + h) * (d_n + h) + (d_n + h) * d_n
        if fused:
            linear += 2 * n * (d_n * 2 * heads + heads * d_n * h + mlp)
            message += 2 * heads * d_n * e + 4 * heads * e
            elementwise += n * (h + (d_n + h) + d_n)
        else:
            linear += 2 * n * (d_n * hc + hc * h + mlp)
            message += 4 * hc * n + 2 * hc * e + 4 * heads * e
            elementwise += n * (h + 2 * (d_n + h) + 2 * d_n)
    linear += 2 * n * d_n * d_n + 2 * 2 * n * (d_n * d_n + d_n * d_o) + 2 * b * d_o * d_o
    elementwise += n * (d_n + 2 * d_n + 3 * d_o) + n * d_o
    return {"linear": linear, "message": message, "elementwise": elementwise}


def counted_flops(model: Descriptor, batch: Batch) -> int:
    """Dense-product FLOPs as `FlopCounterMode` counts them.

    `FlopCounterMode` counts a sparse ``[H * N, N] @ [N, d]`` product (the inference copy's message passing) as if
    the matrix were dense; those dense-equivalent FLOPs are taken out, so the count is the dense products alone.
    """
    with torch.no_grad(), FlopCounterMode(display=False) as counter:
        model(batch)
    n = batch.num_nodes
    sparse_as_dense = sum(
        2 * merge.heads * n * n * merge.att.shape[1]
        for merge in getattr(model.encoder, "merges", [])
        if isinstance(merge, FusedGATMerge)
    )
    return counter.get_total_flops() - sparse_as_dense


def median_seconds(fn, repeats: int) -> tuple[float, float]:
    """Median and best wall time of ``fn()`` over ``repeats`` runs after one warm-up."""
    fn()
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times), min(times)


def matmul_gflops(dtype: torch.dtype, size: int, repeats: int) -> float:
    a = torch.randn(size, size).to(dtype)
    b = torch.randn(size, size).to(dtype)
    median, _ = median_seconds(lambda: torch.matmul(a, b), repeats)
    return 2 * size**3 / median / 1e9


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--skip-reference", action="store_true", help="do not time the dense reference")
    parser.add_argument("--default-malloc", action="store_true", help="leave glibc's malloc thresholds as they are")
    args = parser.parse_args()
    allocator = "default allocator (--default-malloc)" if args.default_malloc else keep_freed_memory()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)

    reference = load_reference()
    objs = reference.make_objects() if reference is not None else make_objects_here()
    batch, source = build_batch(objs)
    num_obj = batch.num_graphs
    print(
        f"input: {num_obj} objects, {batch.num_nodes} nodes, {batch.edge_index.shape[1]} directed edges; "
        f"graphs from {source}; {args.threads} threads; {allocator}"
    )

    encoder = GraphEncoder(batch.x.shape[1]).eval()
    tcn = PooledTCN(encoder.d_o).eval()
    variants = {
        "GraphEncoder": Descriptor(encoder, tcn),
        "InferenceGraphEncoder": Descriptor(InferenceGraphEncoder(encoder), tcn),
    }
    mm32 = matmul_gflops(torch.float32, 4096, 5)
    mm16 = matmul_gflops(torch.bfloat16, 4096, 5)
    print(f"torch.matmul 4096^2: fp32 {mm32:.1f} GFLOP/s, bf16 {mm16:.1f} GFLOP/s (median of 5)")

    best = {}
    for name, model in variants.items():
        fused = name != "GraphEncoder"

        def run(bf16: bool, model: nn.Module = model) -> Tensor:
            with torch.inference_mode(), inference_autocast(bf16, "cpu"):
                return model(batch)

        fp32_med, fp32_best = median_seconds(lambda: run(False), args.repeats)
        bf16_med, bf16_best = median_seconds(lambda: run(True), args.repeats)
        cos = (run(False) * run(True)).sum(-1)
        flops = analytic_flops(encoder, batch, fused)
        total = sum(flops.values())
        counted = counted_flops(model, batch)
        best[name] = (num_obj / fp32_best, num_obj / bf16_best)
        print(f"== {name} + pooled TCN")
        print(
            f"encode: {num_obj / fp32_med:.1f} objects/s (fp32, median of {args.repeats}; best "
            f"{num_obj / fp32_best:.1f})"
        )
        print(
            f"flops/object: {total / num_obj / 1e9:.3f} GFLOP (dense products {flops['linear'] / num_obj / 1e9:.3f}, "
            f"message passing {flops['message'] / num_obj / 1e9:.3f}, "
            f"element-wise {flops['elementwise'] / num_obj / 1e9:.3f}); FlopCounterMode (dense products) "
            f"{counted / num_obj / 1e9:.3f} GFLOP (analytic / counted = {flops['linear'] / counted:.4f})"
        )
        print(
            f"achieved: {total / fp32_med / 1e9:.1f} GFLOP/s fp32 = {total / fp32_med / 1e9 / mm32:.2f} of the fp32 "
            f"matmul rate (target >= 0.5)"
        )
        print(
            f"encode bf16 autocast: {num_obj / bf16_med:.1f} objects/s (best {num_obj / bf16_best:.1f}), "
            f"{total / bf16_med / 1e9:.1f} GFLOP/s = {total / bf16_med / 1e9 / mm16:.2f} of the bf16 matmul rate"
        )
        print(f"bf16 vs fp32 descriptor cosine: min {cos.min().item():.6f} over {num_obj} objects (target >= 0.999)")

    if reference is None or args.skip_reference:
        print("dense reference: not timed" + ("" if reference is not None else f" ({REFERENCE} not found)"))
        return
    dense = reference.objects_per_second(reference.DenseAirObject().eval(), objs)
    print(f"dense reference: {dense:.1f} objects/s (its own timer, best of 3)")
    for name, (fp32, bf16) in best.items():
        print(
            f"ratio to dense, {name}: fp32 {fp32 / dense:.1f}x, bf16 {bf16 / dense:.1f}x (best vs best; target >= 5x)"
        )


if __name__ == "__main__":
    sys.exit(main())

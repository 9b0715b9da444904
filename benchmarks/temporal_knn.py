"""The temporal GAT's cross-frame neighbours (`temporal_knn_edges`) against the padded form it replaced.

    python benchmarks/temporal_knn.py [--batches 5] [--sequences 22] [--frames 4] [--dim 2048]

Each batch holds ``--sequences`` sequences of ``--frames`` frames, every frame's keypoint count drawn from a
log-normal like the real recipe's training objects (`benchmarks/topology.py`), random ``x_l``. Both forms run on the
same batch in turn: `temporal_knn_edges` (each sequence's similarity alone) and the form it replaced, here as
`padded_knn_edges` (every sequence padded to the batch's largest, one batched product). Printed:
the nodes of the batch, the milliseconds of each (median over the batches) and their ratio; the edges are checked
equal as sets.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np
import torch
import torch.nn.functional as F
from torch_geometric.utils import to_dense_batch

from airobject_pyg.nn.temporal.gat import temporal_knn_edges

MEDIAN_KEYPOINTS, LOG_SPREAD = 62, 0.8  # benchmarks/topology.py


def padded_knn_edges(x_l, sequence, frame, k):
    """The padded form (one ``bmm`` over every sequence padded to the largest), for the side-by-side timing."""
    size = int(sequence.max()) + 1
    dense, mask = to_dense_batch(F.normalize(x_l, dim=1), sequence, batch_size=size)
    dense_frame, _ = to_dense_batch(frame, sequence, fill_value=-1, batch_size=size)
    offset = torch.cumsum(mask.sum(dim=1), 0) - mask.sum(dim=1)
    sim = torch.bmm(dense, dense.transpose(1, 2))
    allowed = mask[:, :, None] & mask[:, None, :] & (dense_frame[:, :, None] != dense_frame[:, None, :])
    value, neighbour = sim.masked_fill(~allowed, float("-inf")).topk(min(k, dense.size(1)), dim=2)
    keep = torch.isfinite(value)
    node = torch.arange(dense.size(1))
    return torch.stack(
        [
            (offset[:, None, None] + neighbour)[keep],
            (offset[:, None, None] + node[None, :, None]).expand_as(neighbour)[keep],
        ]
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--batches", type=int, default=5)
    parser.add_argument("--sequences", type=int, default=22)
    parser.add_argument("--frames", type=int, default=4)
    parser.add_argument("--dim", type=int, default=2048)
    parser.add_argument("--k", type=int, default=4)
    args = parser.parse_args()
    rng = np.random.default_rng(0)
    times = {"per sequence": [], "padded": []}
    nodes = []
    for _ in range(args.batches):
        counts = np.clip(rng.lognormal(np.log(MEDIAN_KEYPOINTS), LOG_SPREAD, args.sequences * args.frames), 3, 2048)
        counts = torch.from_numpy(counts.astype(int))
        frame = torch.repeat_interleave(torch.arange(counts.numel()), counts)
        sequence = torch.repeat_interleave(torch.arange(args.sequences), counts.view(-1, args.frames).sum(1))
        x_l = torch.randn(int(counts.sum()), args.dim)
        nodes.append(x_l.size(0))
        found = {}
        for name, fn in (("per sequence", temporal_knn_edges), ("padded", padded_knn_edges)):
            start = time.perf_counter()
            found[name] = fn(x_l, sequence, frame, args.k)
            times[name].append(1000 * (time.perf_counter() - start))
        edge_sets = [set(map(tuple, e.T.tolist())) for e in found.values()]
        assert edge_sets[0] == edge_sets[1], "the two forms disagree"
    print(
        f"{args.batches} batches of {args.sequences} sequences x {args.frames} frames, "
        f"median {statistics.median(nodes)} nodes, x_l {args.dim} wide, k={args.k} (threads: {torch.get_num_threads()})"
    )
    for name, values in times.items():
        print(f"  {name:>12}: {statistics.median(values):9.1f} ms a batch (median)")
    print(
        f"  padded / per sequence: {statistics.median(times['padded']) / statistics.median(times['per sequence']):.1f}x"
    )


if __name__ == "__main__":
    main()

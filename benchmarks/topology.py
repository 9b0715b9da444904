"""The frame model's cost on Delaunay against complete object graphs (the topology ablation, paper Table 2).

    python benchmarks/topology.py [--cache <folder of feature-cache .npz files>] [--batches 8] [--batch-size 32]

Both models are the sweep's own: `conf/ablate.yaml`'s ``recipe`` (the real recipe) and, for the complete graph, its
``complete_graph`` variant's overrides (``graph=complete``, the dense `CompleteGATConv`). Each batch holds objects
whose keypoint counts are drawn from ``--cache`` (every object-frame of those files, 3 keypoints or more), or,
without it, from a log-normal with the median (62) and spread of the real recipe's training objects; positions and
descriptors are random (the cost depends on the counts only). Each batch is timed on both graphs in turn, side by
side: building its graphs, the eval forward pass (``no_grad``, as the frame cache and validation run it) and a
training step (forward and backward). Printed: edges and milliseconds per frame (median over the batches) and the
complete graph's ratio to Delaunay.
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import numpy as np
import torch
from hydra.utils import instantiate

from airobject_pyg.pipeline.ablation import compose_app
from airobject_pyg.sequence import collate, make_sequence

MEDIAN_KEYPOINTS, LOG_SPREAD = 62, 0.8  # the real recipe's training objects (real_mix, semantic backend)


def keypoint_counts(cache: Path | None, rng: np.random.Generator) -> np.ndarray:
    """Keypoints per object-frame: those of the cache's files, or a log-normal like the real recipe's objects."""
    if cache is None:
        return np.clip(rng.lognormal(np.log(MEDIAN_KEYPOINTS), LOG_SPREAD, 100_000), 3, 2048).astype(int)
    files = sorted(cache.glob("*.npz"))
    if not files:
        raise SystemExit(f"--cache {cache}: no .npz feature files there")
    counts = np.concatenate([np.diff(np.load(f)["offset"]) for f in files])
    return counts[counts >= 3]


def models() -> dict[str, tuple]:
    """Per topology: (train config, frame model), from conf/ablate.yaml's recipe and complete_graph variant."""
    ablate = compose_app("ablate", [])
    complete = ablate.variants.complete_graph.overrides
    overrides = {"delaunay": list(ablate.recipe), "complete": [*ablate.recipe, *complete]}
    out = {}
    for name, extra in overrides.items():
        cfg = compose_app("train", extra)
        out[name] = (cfg, instantiate(cfg.model.frame_model))
    return out


def batch_of(cfg, counts: np.ndarray, rng: np.random.Generator):
    """One batch of single-frame objects with these keypoint counts, on ``cfg``'s graph."""
    builder, dim, d_crop = instantiate(cfg.graph), cfg.features.dim, cfg.model.encoder.get("d_crop", 0)
    sequences = []
    for n in counts:
        points = rng.uniform(0, 200, (n, 2))
        graph = builder.from_points(points, rng.standard_normal((n, dim)).astype(np.float32), (0.0, 0.0, 200.0, 200.0))
        if d_crop:
            graph.crop = torch.randn(1, d_crop)
        sequences.append(make_sequence([graph], obj=len(sequences), video=0))
    return collate(sequences)


def main(argv: list[str] | None = None) -> dict[str, dict[str, float]]:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--cache", type=Path, default=None)
    parser.add_argument("--batches", type=int, default=8)
    parser.add_argument("--batch-size", type=int, default=32)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    torch.manual_seed(args.seed)
    rng = np.random.default_rng(args.seed)
    counts = keypoint_counts(args.cache, rng)
    built = models()
    keys = ("edges", "build", "eval", "train")
    times: dict[str, dict[str, list[float]]] = {name: {key: [] for key in keys} for name in built}
    for _ in range(args.batches):
        sizes = rng.choice(counts, args.batch_size)
        for name, (cfg, model) in built.items():
            start = time.perf_counter()
            batch = batch_of(cfg, sizes, np.random.default_rng(int(sizes.sum())))
            built_at = time.perf_counter()
            model.eval()
            with torch.no_grad():
                model(batch)
            evaluated = time.perf_counter()
            model.train()
            model(batch).descriptors.sum().backward()
            model.zero_grad(set_to_none=True)
            trained = time.perf_counter()
            per_frame = 1e3 / args.batch_size
            times[name]["edges"].append(batch.edge_index.size(1) / args.batch_size)
            times[name]["build"].append((built_at - start) * per_frame)
            times[name]["eval"].append((evaluated - built_at) * per_frame)
            times[name]["train"].append((trained - evaluated) * per_frame)
    print(
        f"{args.batches} batches of {args.batch_size} objects, keypoints per object: median {int(np.median(counts))}, "
        f"95th percentile {int(np.percentile(counts, 95))}, max {int(counts.max())} "
        f"({'from ' + str(args.cache) if args.cache else 'log-normal like the real recipe'}); "
        f"{torch.get_num_threads()} threads"
    )
    medians = {name: {key: statistics.median(v) for key, v in t.items()} for name, t in times.items()}
    for name, m in medians.items():
        print(
            f"{name:>9}: {m['edges']:8.0f} edges/frame, build {m['build']:6.1f} ms/frame, eval forward "
            f"{m['eval']:6.1f} ms/frame, training step {m['train']:6.1f} ms/frame"
        )
    d, c = medians["delaunay"], medians["complete"]
    print(
        f"complete / delaunay: build {c['build'] / d['build']:.2f}x, eval forward {c['eval'] / d['eval']:.2f}x, "
        f"training step {c['train'] / d['train']:.2f}x"
    )
    return medians


if __name__ == "__main__":
    main()

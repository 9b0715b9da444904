"""Seconds per association setting that `track_eval` tries: one setting replayed over a val set's observations.

    python benchmarks/track_eval.py --checkpoint <stage-2 ckpt> [--method temporal] [--root ../shared/data/mots_0005]
        [--every 1] [--repeats 3]

``--root``: a MOTSChallenge folder (the default, `track_eval`'s val set) or a DAVIS-layout one (``Annotations/``).

`track_eval` computes each frame's observations once (`ObservationCache`) and replays them under every setting of
its search (43-49 per method and checkpoint), both protocols. An observation keeps its pooled encoder's terms (for the
recipe's TCN, its map of the frame) from its first use (`StreamingDescriber.terms`). Timed side by side, one
setting over both protocols of the set (median of ``--repeats``): "kept", as `track_eval` runs; "recomputed", the
terms computed at every use, as before they were kept (each observation mapped twice a replay: for its one-frame
query and for the track it joins). The scores of the two must be the same, and are checked.
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

from airobject_pyg.data.davis import DavisDataset
from airobject_pyg.data.mots import MotsDataset
from airobject_pyg.features.cache import FeatureCache
from airobject_pyg.tracking import Association
from airobject_pyg.tracking.evaluation import (
    PROTOCOLS,
    ObservationCache,
    evaluate_tracker,
    ground_truth,
    protocol_sequences,
)
from airobject_pyg.tracking.factory import load_model, trackers

DEFAULT_ROOT = Path(__file__).resolve().parents[2] / "shared" / "data" / "mots_0005"
DEFAULT_CACHE = Path.home() / ".cache" / "airobject_pyg" / "features"


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--checkpoint", required=True)
    parser.add_argument("--method", default="temporal")
    parser.add_argument("--root", type=Path, default=DEFAULT_ROOT, help="a MOTSChallenge or DAVIS-layout folder")
    parser.add_argument("--every", type=int, default=1, help="every n-th frame of a DAVIS-layout folder")
    parser.add_argument("--cache-dir", type=Path, default=DEFAULT_CACHE, help="the feature cache (track_eval's)")
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args(argv)

    davis = (args.root / "Annotations").is_dir()
    dataset = DavisDataset(args.root, every=args.every) if davis else MotsDataset(args.root)
    name = "davis" if davis else "mots"  # track_eval's names for the sets: its feature cache serves
    model = load_model(args.checkpoint, args.method)
    cache = ObservationCache(model.describer, model.builder)
    features = FeatureCache.for_dataset(args.cache_dir, model.backend, name, dataset, crops=model.crops)
    start = time.perf_counter()
    cache.add(features, dataset, source=name)
    seconds = time.perf_counter() - start
    print(f"observations of {len(cache)} frames: {seconds:.1f} s (once a run; features extracted first where missing)")
    truth = ground_truth(dataset, source=name)
    sequences = [protocol_sequences(truth, p) for p in PROTOCOLS]
    make = trackers(model, args.method, Association(), 3)

    describer = model.describer

    def replay(keep: bool) -> tuple[float, list]:
        if not keep:  # the code before: the terms computed at every use
            describer.terms = lambda encoder, obs: encoder.terms(obs.stats)
        try:
            start = time.perf_counter()
            scores = [evaluate_tracker(make, s, cache.get) for s in sequences]
            return time.perf_counter() - start, scores
        finally:
            vars(describer).pop("terms", None)

    replay(True)  # the first replay computes the terms that "kept" reuses
    times: dict[str, list[float]] = {"kept": [], "recomputed": []}
    scores = {}
    for _ in range(args.repeats):  # in turn, so that both see the same load
        for kind in times:
            seconds, scores[kind] = replay(kind == "kept")
            times[kind].append(seconds)
    if scores["kept"] != scores["recomputed"]:
        raise SystemExit(f"the scores differ: {scores}")
    kept, recomputed = (statistics.median(times[k]) for k in ("kept", "recomputed"))
    print(f"{args.method} on {args.root.name}, one setting, {' + '.join(PROTOCOLS)}, median of {args.repeats}:")
    print(f"  terms kept: {kept:.2f} s; recomputed: {recomputed:.2f} s; ratio {recomputed / kept:.1f}x")
    hota = ", ".join(f"{p} {s['HOTA']:.2f}" for p, s in zip(PROTOCOLS, scores["kept"]))
    print(f"  HOTA {hota} (the same both ways)")


if __name__ == "__main__":
    main()

"""Frames/second of the tracker, the cost of one streaming update against track length, and the cost of one
frame's association against the number of identities the tracker has seen.

    python benchmarks/track.py [--checkpoint <stage-2 ckpt>] [--root ../shared/data/davis2017_multi]
        [--video schoolgirls] [--repeats 3] [--bf16] [--frames N] [override=value ...]

"association at N identities" (no checkpoint needed): a tracker that has made N identities (one object after
another, each seen for 5 frames at its own place, then gone: lost, then in the memory) tracks a frame of 8 objects
in view, each continuing its track; `Tracker.assign` is timed (median of 200 frames), for the untrained floor
(640-D descriptors) and for IoU-only association, at N = 1, 100, 1,000. Its cost follows the objects in view and
the active tracks; what grows with N is one descriptor product with the stored descriptors and a vectorised box
test against the last boxes.

With a checkpoint: the tracker of `python -m airobject_pyg.track` (``conf/track.yaml``, its association settings,
and any ``key=value`` overrides given after the flags). "end to end": `Tracker.step` on every frame (keypoints,
graphs, crop embeddings for a checkpoint of a backend with crops, one batched encoder pass, the association),
the frames decoded (`Tracker.read`) before timing. "without extraction": the same with each frame's keypoints computed
before timing (graphs, encoder and assignment are timed). The median pass of ``--repeats`` is reported. Then one
object's update (`ObjectState.add` + the TCN descriptor) is timed after 1 .. 1000 frames, next to re-encoding all
its frames as the authors' tracker does: the streaming cost stays flat, re-encoding grows with the track.
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import numpy as np
import torch

from airobject_pyg.data.davis import DavisDataset
from airobject_pyg.data.tracks import frame_graph
from airobject_pyg.features.objects import embed_objects, object_points
from airobject_pyg.nn.temporal import FrameStats
from airobject_pyg.sequence import collate, make_sequence
from airobject_pyg.tracking import Association, FrameObservation, ObjectState, StreamingDescriber, Tracker
from airobject_pyg.tracking.factory import tracker_maker

DEFAULT_ROOT = Path(__file__).resolve().parents[2] / "shared" / "data" / "davis2017_multi"
CONF_DIR = Path(__file__).resolve().parents[1] / "src" / "airobject_pyg" / "conf"


class Precomputed:
    """A backend that returns keypoints computed before timing (looked up by the frame's identity)."""

    def __init__(self, backend, images):
        self.backend = backend
        self.table = {id(im): backend(im) for im in images}

    def __call__(self, image):
        return self.table[id(image)]

    def __getattr__(self, name):  # the backend's settings (``color``, ...)
        return getattr(self.backend, name)


def passes(tracker_factory, decoded, masks, repeats: int) -> float:
    """Frames per second of the median of ``repeats`` passes of fresh trackers over the decoded frames."""
    times = []
    for _ in range(repeats):
        tracker = tracker_factory()
        start = time.perf_counter()
        for (image, colour), frame_masks in zip(decoded, masks):
            tracker.step(image, frame_masks, colour)
        times.append(time.perf_counter() - start)
    return len(decoded) / statistics.median(times)


def association_cost(method: str, identities: int, size=(480, 640), in_view: int = 8, repeats: int = 200) -> float:
    """Seconds per `Tracker.assign` of a frame of ``in_view`` continuing objects, after ``identities`` identities
    (each object at its own place of a 40 x 25 grid of 16 x 19 px cells)."""
    rng = np.random.default_rng(0)
    in_view = min(in_view, identities)
    looks = torch.from_numpy(rng.normal(size=(identities, 640)).astype(np.float32))  # each object's descriptor

    def observation(k: int) -> FrameObservation:
        keypoints = looks[k] + 0.1 * torch.randn(640)
        return FrameObservation(None, FrameStats(None, torch.ones(1, dtype=torch.long), keypoints=keypoints[None]))

    def box(k: int, t: int) -> np.ndarray:
        mask = np.zeros(size, bool)
        y, x = 19 * (k // 40), 16 * (k % 40) + t % 3
        mask[y : y + 14, x : x + 12] = True
        return mask

    tracker = Tracker(StreamingDescriber(None, None, "floor"), None, None, method, Association(max_age=5))
    for k in range(identities - in_view):  # objects that came, stayed 5 frames, and left (lost, then memory)
        for t in range(5):
            tracker.assign([box(k, t)], [observation(k)])
    view = range(identities - in_view, identities)
    frames = [([box(k, t) for k in view], [observation(k) for k in view]) for t in range(10 + repeats)]
    times = []
    for frame, observed in frames:
        start = time.perf_counter()
        tracker.assign(frame, observed)
        times.append(time.perf_counter() - start)
    if tracker.stats.identities != identities:
        raise RuntimeError(f"{tracker.stats.identities} identities made, {identities} meant")
    return statistics.median(times[10:])


def first_graph(tracker: Tracker, image: np.ndarray, colour: np.ndarray | None, mask: np.ndarray):
    """One object's graph in a frame, as `Tracker.observe` builds it (crop embeddings attached where it has them)."""
    keypoints, descriptors = tracker.backend(image)
    by_index = {0: np.asarray(mask, dtype=bool)}
    points = object_points(keypoints, descriptors, by_index)
    if tracker.crops is not None:
        points = embed_objects(tracker.crops, image if colour is None else colour, points, by_index)
    return frame_graph(points[0], tracker.builder, tracker.min_keypoints)


def track_config(checkpoint: str, bf16: bool, overrides: list[str]):
    """``conf/track.yaml`` as `python -m airobject_pyg.track` composes it, with the checkpoint and ``overrides``."""
    from hydra import compose, initialize_config_dir

    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        return compose("track", [f"checkpoint={checkpoint}", f"bf16={str(bf16).lower()}", *overrides])


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--checkpoint")
    parser.add_argument("--root", type=Path, default=DEFAULT_ROOT)
    parser.add_argument("--video", default="schoolgirls")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--bf16", action="store_true", help="encoder under bf16 autocast")
    parser.add_argument("--frames", type=int, help="the video's first N frames only (default: all)")
    parser.add_argument("--lengths", type=int, nargs="+", default=[1, 10, 100, 1000], help="track lengths timed")
    parser.add_argument("--identities", type=int, nargs="+", default=[1, 100, 1000])
    parser.add_argument("overrides", nargs="*", help="key=value overrides of conf/track.yaml")
    args = parser.parse_args(argv)
    torch.set_grad_enabled(False)
    for method in ("floor", "iou"):
        costs = {n: association_cost(method, n) for n in args.identities}
        print(f"association ({method}): " + ", ".join(f"{1e3 * c:.2f} ms at {n} identities" for n, c in costs.items()))
    if args.checkpoint is None:
        return
    cfg = track_config(args.checkpoint, args.bf16, args.overrides)
    maker = tracker_maker(cfg)  # the checkpoint is read once
    video = DavisDataset(args.root).load(args.video)
    decoded = [maker().read(f.image_path) for f in video.frames[: args.frames]]
    masks = [list(f.masks.values()) for f in video.frames[: args.frames]]
    objects = np.mean([len(m) for m in masks])
    mode = "bf16" if args.bf16 else "fp32"
    print(f"video {args.video}: {len(decoded)} frames, {objects:.1f} objects per frame, {mode}, method={cfg.method}")
    fps = passes(maker, decoded, masks, args.repeats)
    print(f"track: {fps:.1f} frames/s (end to end: keypoints + graphs + encoder + assignment)")
    table = None

    def without_extraction():
        nonlocal table
        tracker = maker()
        table = table or Precomputed(tracker.backend, [image for image, _ in decoded])
        tracker.backend = table
        return tracker

    fps = passes(without_extraction, decoded, masks, args.repeats)
    print(f"track: {fps:.1f} frames/s (without keypoint extraction: graphs + encoder + assignment)")

    tracker = maker()
    describer = tracker.describer
    observation = describer.observe([first_graph(tracker, *decoded[0], masks[0][0])])[0]  # with its graph
    state, graphs = ObjectState(), []
    for length in range(1, max(args.lengths) + 1):
        describer.add(state, observation)
        graphs.append(observation.graph)
        if length in args.lengths:
            start = time.perf_counter()
            for _ in range(20):
                describer.add(state, observation)
                describer.describe([state])
            stream = (time.perf_counter() - start) / 20
            start = time.perf_counter()
            batch = collate([make_sequence(graphs, obj=0, video=0)])
            out = describer.frame_model(batch)
            describer.temporal(out.nodes, batch, out.descriptors)
            again = time.perf_counter() - start
            line = f"update at {length} frames: streaming {1e3 * stream:.2f} ms"
            print(f"{line}, re-encoding all frames {1e3 * again:.1f} ms")


if __name__ == "__main__":
    main()

"""Frames/second of the tracker, and the cost of one streaming update against track length.

    python benchmarks/track.py --checkpoint <stage-2 ckpt> [--root ../shared/data/davis2017_multi]
        [--video schoolgirls] [--repeats 3] [--bf16]

"end to end": `Tracker.step` on every frame (SIFT keypoints, graphs, one batched encoder pass, assignment), the
frames decoded before timing. "without extraction": the same with each frame's keypoints computed before timing
(graphs, encoder and assignment are timed). The median pass of ``--repeats`` is reported. Then one object's
update (`ObjectState.add` + the TCN descriptor) is timed after 1 .. 1000 frames, next to re-encoding all its frames
as the authors' tracker does: the streaming cost stays flat, re-encoding grows with the track.
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import cv2
import numpy as np
import torch
from omegaconf import OmegaConf

from airobject_pyg.data.davis import DavisDataset
from airobject_pyg.sequence import collate, make_sequence
from airobject_pyg.tracking import ObjectState
from airobject_pyg.tracking.factory import make_tracker

DEFAULT_ROOT = Path(__file__).resolve().parents[2] / "shared" / "data" / "davis2017_multi"


class Precomputed:
    """A backend that returns keypoints computed before timing (looked up by the frame's identity)."""

    def __init__(self, backend, images):
        self.table = {id(im): backend(im) for im in images}

    def __call__(self, image):
        return self.table[id(image)]


def passes(tracker_factory, images, masks, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        tracker = tracker_factory()
        start = time.perf_counter()
        for image, frame_masks in zip(images, masks):
            tracker.step(image, frame_masks)
        times.append(time.perf_counter() - start)
    return len(images) / statistics.median(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--checkpoint", required=True)
    parser.add_argument("--root", type=Path, default=DEFAULT_ROOT)
    parser.add_argument("--video", default="schoolgirls")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--bf16", action="store_true", help="encoder under bf16 autocast")
    args = parser.parse_args()
    torch.set_grad_enabled(False)
    cfg = OmegaConf.create(
        {"checkpoint": args.checkpoint, "method": "temporal", "threshold": 0.4, "iou_weight": 0.5, "window": 16}
        | {"min_keypoints": 3, "device": "cpu", "bf16": args.bf16}
    )
    video = DavisDataset(args.root).load(args.video)
    images = [cv2.imread(str(f.image_path), cv2.IMREAD_GRAYSCALE) for f in video.frames]
    masks = [list(f.masks.values()) for f in video.frames]
    objects = np.mean([len(m) for m in masks])
    mode = "bf16" if args.bf16 else "fp32"
    print(f"video {args.video}: {len(images)} frames, {objects:.1f} objects per frame, {mode}")
    fps = passes(lambda: make_tracker(cfg), images, masks, args.repeats)
    print(f"track: {fps:.1f} frames/s (end to end: keypoints + graphs + encoder + assignment)")
    table = None

    def without_extraction():
        nonlocal table
        tracker = make_tracker(cfg)
        table = table or Precomputed(tracker.backend, images)
        tracker.backend = table
        return tracker

    fps = passes(without_extraction, images, masks, args.repeats)
    print(f"track: {fps:.1f} frames/s (without keypoint extraction: graphs + encoder + assignment)")

    tracker = make_tracker(cfg)
    describer = tracker.describer
    observation = tracker.observe(images[0], masks[0][:1])[0]
    state, graphs = ObjectState(), []
    for length in range(1, 1001):
        state.add(observation, describer.window)
        graphs.append(observation.graph)
        if length in (1, 10, 100, 1000):
            start = time.perf_counter()
            for _ in range(20):
                state.add(observation, describer.window)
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
